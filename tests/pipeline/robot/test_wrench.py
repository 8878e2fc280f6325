"""Foot wrenches in the feet's frames (pipeline.robot.wrench) against Pinocchio's spatial-force algebra, an independent
reference: each force becomes a ``pin.Force`` about the world origin and is moved into the foot's frame by
``oMf.actInv``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import random_configuration

from pipeline import RobotSpec
from pipeline.robot.spec import FRAME_SUFFIX
from pipeline.robot.wrench import FootWrenches, wrench_frames

WRENCH_ATOL = 1e-9  # N and N m for forces of O(100 N) at lever arms of O(1 m): float64 rounding is ~1e-13


def reference(spec: RobotSpec, fw: FootWrenches, q: np.ndarray, forces: list[tuple[str, np.ndarray, np.ndarray]]
              ) -> np.ndarray:
    """``(n_feet, 6)`` from ``(foot, point p (3,), world wrench [f, m] (6,) at p)`` by Pinocchio's Force algebra."""
    pm = fw.model.model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, q)
    out = np.zeros((len(spec.feet), 6))
    for foot, p, w in forces:
        about_origin = pin.Force(w[:3], w[3:] + np.cross(p, w[:3]))  # world frame, about the world origin
        oMf = data.oMf[pm.getFrameId(wrench_frames(spec)[foot].name)]
        local = oMf.actInv(about_origin)
        out[list(spec.feet).index(foot)] += np.concatenate([local.linear, local.angular])
    return out


@pytest.mark.parametrize("robot", ["biped", "quadruped"])
def test_ground_truth_points_give_pinocchio_wrench(robot: str, biped_spec: RobotSpec,
                                                   quadruped_spec: RobotSpec) -> None:
    """Seeded random point forces at points near each foot's contact points (as a penalty ground reports them)
    sum to the foot's wrench in its frame, moment about the frame origin, as Pinocchio's Force algebra gives."""
    spec = biped_spec if robot == "biped" else quadruped_spec
    fw = FootWrenches(spec)
    rng = np.random.default_rng(7)
    names = [c.name for c in spec.contact_points]
    foot_of = {p: f for f, pts in spec.feet.items() for p in pts}
    for _ in range(5):
        q = random_configuration(fw.model, spec, rng)
        position = fw.model.contact_positions(q, names) + rng.normal(scale=0.01, size=(len(names), 3))
        force = rng.normal(scale=100.0, size=(len(names), 3))
        ours = fw.from_points(q, names, force, position)
        ref = reference(spec, fw, q, [(foot_of[n], position[i], np.concatenate([force[i], np.zeros(3)]))
                                      for i, n in enumerate(names)])
        np.testing.assert_allclose(ours, ref, atol=WRENCH_ATOL)


@pytest.mark.parametrize("mode", ["6d", "point"])
def test_contact_forces_give_pinocchio_wrench(mode: str, biped_spec: RobotSpec) -> None:
    """eq 17's lambda for the biped's 6-D foot frames (rows [f; m] at each frame, world axes) and for its sole
    corners (3 rows each): the per-foot wrench equals Pinocchio's; a foot not in the contact set gets zero."""
    fw = FootWrenches(biped_spec)
    rng = np.random.default_rng(11)
    for feet in (["l_foot", "r_foot"], ["r_foot"]):
        names = biped_spec.stance_contacts(feet, mode)
        q = random_configuration(fw.model, biped_spec, rng)
        rows = [fw.model.contacts[n].rows for n in names]
        lam = rng.normal(scale=80.0, size=sum(rows))
        ours = fw.from_contacts(q, names, lam)
        positions = fw.model.contact_positions(q, names)
        items, row = [], 0
        for n, k, p in zip(names, rows, positions, strict=True):
            w = np.zeros(6)
            w[:k] = lam[row : row + k]
            foot = n.removesuffix(FRAME_SUFFIX) if k == 6 else next(f for f, pts in biped_spec.feet.items() if n in pts)
            items.append((foot, p, w))
            row += k
        np.testing.assert_allclose(ours, reference(biped_spec, fw, q, items), atol=WRENCH_ATOL)
        if feet == ["r_foot"]:
            np.testing.assert_array_equal(ours[0], np.zeros(6))


def test_forces_in_frames_rotate_like_pinocchio(biped_spec: RobotSpec) -> None:
    """Per-foot world forces of a batch, rotated into each foot's frame, equal Pinocchio's ``oMf.actInv`` of a pure
    force at the frame origin (the moment then stays zero)."""
    fw = FootWrenches(biped_spec)
    rng = np.random.default_rng(5)
    q = np.array([random_configuration(fw.model, biped_spec, rng) for _ in range(4)])
    f = rng.normal(scale=50.0, size=(4, 2, 3))
    ours = fw.forces_in_frames(q, f)
    for k in range(4):
        _, o = fw.poses(q[k])
        items = [(foot, o[i], np.concatenate([f[k, i], np.zeros(3)])) for i, foot in enumerate(biped_spec.feet)]
        ref = reference(biped_spec, fw, q[k], items)
        np.testing.assert_allclose(ours[k], ref[:, :3], atol=WRENCH_ATOL)
        np.testing.assert_allclose(ref[:, 3:], 0.0, atol=WRENCH_ATOL)


def test_wrench_frames_of_the_bundled_robots(biped_spec: RobotSpec, quadruped_spec: RobotSpec) -> None:
    """Each foot's wrench frame is its spec foot frame (on the sole, offset from the link as the spec says)."""
    for spec in (biped_spec, quadruped_spec):
        frames = wrench_frames(spec)
        assert list(frames) == list(spec.feet)
        for foot, c in frames.items():
            assert (c.name, c.link, c.offset_m) == (foot + FRAME_SUFFIX, spec.foot_frames[foot].link,
                                                   spec.foot_frames[foot].offset_m)
