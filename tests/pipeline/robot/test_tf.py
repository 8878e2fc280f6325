"""The TF tree (pipeline.robot.tf) against Pinocchio's forward kinematics, an independent reference: composing the
published transforms along each chain from ``world`` gives every link's and wrench frame's pose."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pinocchio as pin
import pytest

from pipeline import RobotModel, RobotSpec
from pipeline.robot.tf import TransformTree, quat_multiply, quat_rotate
from pipeline.robot.wrench import wrench_frames

POSITION_ATOL_M = 1e-9  # the bound; rounding of composed float64 transforms is ~1e-15 m
ROTATION_ATOL = 1e-9  # rotation matrix entries, same reason


def compose(pairs: Iterable[tuple[str, str, np.ndarray, np.ndarray]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose (translation, quaternion x y z w) of every frame, composing ``parent -> child`` transforms in
    the order given (a parent before its children, as a TF listener would after receiving them all)."""
    pose = {"world": (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))}
    pending = list(pairs)
    while pending:
        rest = [p for p in pending if p[0] not in pose]
        for parent, child, t, r in (p for p in pending if p[0] in pose):
            pt, pr = pose[parent]
            pose[child] = (pt + quat_rotate(pr, t), quat_multiply(pr, r))
        assert len(rest) < len(pending), f"frames without a path to world: {[p[1] for p in rest]}"
        pending = rest
    return pose


def tree_pairs(tree: TransformTree, t: np.ndarray, r: np.ndarray) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    moving = list(zip(tree.parents, tree.children, t, r, strict=True))
    static = [(s.parent, s.child, np.array(s.translation), np.array(s.rotation)) for s in tree.static]
    return moving + static


def assert_matches_pinocchio(pm: pin.Model, q: np.ndarray, pose: dict[str, tuple[np.ndarray, np.ndarray]],
                             frames: Iterable[str]) -> None:
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, q)
    for name in frames:
        expected = data.oMf[pm.getFrameId(name)]
        t, r = pose[name]
        np.testing.assert_allclose(t, expected.translation, atol=POSITION_ATOL_M, err_msg=name)
        np.testing.assert_allclose(pin.Quaternion(r).toRotationMatrix(), expected.rotation, atol=ROTATION_ATOL,
                                   err_msg=name)


@pytest.mark.parametrize("robot", ["biped", "quadruped"])
def test_tf_tree_composes_to_pinocchio_forward_kinematics(robot: str, biped_spec: RobotSpec,
                                                          quadruped_spec: RobotSpec) -> None:
    """For 20 seeded random configurations (joints over +-3 rad, any base pose), /tf (the base and each moving
    joint, from one batched call) and /tf_static composed along every chain give each URDF link and each foot's
    wrench frame at Pinocchio's forward-kinematics pose to 1e-9 m; the tree has one transform per link."""
    spec = biped_spec if robot == "biped" else quadruped_spec
    model = spec.model()
    frames = wrench_frames(spec)
    tree = TransformTree.from_model(model, {c.name: (c.link, c.offset_m) for c in frames.values()})
    pm = model.model
    rng = np.random.default_rng(15)
    q = np.array([pin.randomConfiguration(pm, -3 * np.ones(pm.nq), 3 * np.ones(pm.nq)) for _ in range(20)])
    t, r = tree.moving(q)
    assert t.shape == (20, 1 + model.n_joints, 3) and r.shape == (20, 1 + model.n_joints, 4)
    links = [f.name for f in pm.frames if f.type == pin.FrameType.BODY]
    assert sorted(tree.children) == sorted(links)  # every link once: the base from world, the rest from a joint
    assert tree.joint_names == model.joint_names
    for k in rng.permutation(20)[:20]:
        pose = compose(tree_pairs(tree, t[k], r[k]))
        assert_matches_pinocchio(pm, q[k], pose, [*links, *(c.name for c in frames.values())])


def test_single_frame_and_batch_agree(biped: RobotModel) -> None:
    """``moving(q (nq,))`` (the recorder, into reused arrays) equals row k of the batched call bit for bit, and the
    base transform is q[0:3], q[3:7] as given."""
    tree = TransformTree.from_model(biped)
    pm = biped.model
    q = np.array([pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq)) for _ in range(5)])
    t, r = tree.moving(q)
    out = (np.empty(t.shape[1:]), np.empty(r.shape[1:]))
    for k in range(5):
        tree.moving(q[k], out)
        np.testing.assert_array_equal(out[0], t[k])
        np.testing.assert_array_equal(out[1], r[k])
        np.testing.assert_array_equal(t[k, 0], q[k, :3])
        np.testing.assert_array_equal(r[k, 0], q[k, 3:7])


_INERTIAL = '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
_LIMIT = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
URDF_FIXED_PRISMATIC = f"""<robot name="odd">
  <link name="base">{_INERTIAL}</link><link name="slider">{_INERTIAL}</link>
  <link name="bracket">{_INERTIAL}</link><link name="arm">{_INERTIAL}</link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="slider"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.5"/><axis xyz="0.6 0 0.8"/>{_LIMIT}</joint>
  <joint name="mount" type="fixed"><parent link="slider"/><child link="bracket"/>
    <origin xyz="0 0.05 0.1" rpy="1 0 0.2"/></joint>
  <joint name="swing" type="revolute"><parent link="bracket"/><child link="arm"/>
    <origin xyz="0.3 0 0" rpy="0 0.4 0"/><axis xyz="0 -0.6 0.8"/>{_LIMIT}</joint>
</robot>"""


def test_fixed_joint_is_static_and_prismatic_joint_moves() -> None:
    """A URDF with a prismatic joint (unaligned axis), a fixed joint and a revolute joint after it (an unaligned
    axis, on a link Pinocchio merges into its parent): the fixed joint is on /tf_static, the others on /tf, and the
    composed tree matches Pinocchio's forward kinematics for every link."""
    model = RobotModel.from_urdf(URDF_FIXED_PRISMATIC)
    tree = TransformTree.from_model(model)
    assert [(s.parent, s.child) for s in tree.static] == [("slider", "bracket")]
    assert list(zip(tree.parents, tree.children, strict=True)) == [("world", "base"), ("base", "slider"),
                                                                   ("bracket", "arm")]
    pm = model.model
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
        q[7:] = rng.uniform(-1, 1, 2)
        t, r = tree.moving(q)
        assert_matches_pinocchio(pm, q, compose(tree_pairs(tree, t, r)), ["base", "slider", "bracket", "arm"])
