"""Helpers the tests share (importable as ``helpers``: pytest puts ``tests/`` on the path): a log-header builder
and seeded random robot states consistent with a stance. Fixtures live in ``conftest.py``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin

import sims.robots
from pipeline import LogHeader, RobotModel, RobotSpec

DT_NS = 2_000_000  # 500 Hz control


def log_header(spec: RobotSpec | None = None, *, contacts: Sequence[str] | None = None, truth: Sequence[str] = (),
               scenario: str = "synthetic", controller: str = "pdff", seed: int = 0, control_dt_ns: int = DT_NS,
               sim_dt_ns: int = DT_NS // 2, parameters: Mapping[str, Any] | None = None,
               joints: Sequence[str] | None = None) -> LogHeader:
    """A log header for ``spec`` (default the biped): its joints in model order, every contact point as the
    contact names unless ``contacts`` is given, ``truth`` as the ground-truth points."""
    spec = spec or sims.robots.load("biped")
    return LogHeader(
        robot_spec=spec,
        joint_names=tuple(spec.model().joint_names if joints is None else joints),
        contact_names=tuple(c.name for c in spec.contact_points) if contacts is None else tuple(contacts),
        truth_point_names=tuple(truth),
        scenario=scenario,
        controller=controller,
        seed=seed,
        control_dt_ns=control_dt_ns,
        sim_dt_ns=sim_dt_ns,
        parameters=dict(parameters or {}),
    )


def random_configuration(model: RobotModel, spec: RobotSpec, rng: np.random.Generator, spread: float = 0.3):
    """Nominal posture plus uniform joint noise, random base position and a tilted base."""
    q = model.neutral()
    q[:3] = rng.uniform(-0.5, 0.5, 3) + np.array([0.0, 0.0, spec.nominal_base_height_m])
    axis = rng.normal(size=3)
    rot = pin.exp3(axis / np.linalg.norm(axis) * rng.uniform(0, 0.5))
    q[3:7] = pin.Quaternion(rot).coeffs()  # x, y, z, w
    q[7:] = model.joint_vector(spec.nominal_q) + rng.uniform(-spread, spread, model.n_joints)
    return q


def random_state(model: RobotModel, spec: RobotSpec, names: Sequence[str], rng: np.random.Generator):
    """(q, v) with v in the null space of J_C (the contacts are not moving)."""
    q = random_configuration(model, spec, rng)
    J = model.contact_jacobian(q, names)
    v = rng.normal(size=model.nv)
    if J.shape[0]:
        v = v - np.linalg.pinv(J, rcond=1e-10) @ (J @ v)
    return q, v


def achievable_qdd(model: RobotModel, q, v, names, rng, tau_scale: float = 20.0):
    """A qdd consistent with the contacts and achievable: constrained forward dynamics of a random torque."""
    from references import kkt_forward

    fd = model.frame_dynamics(q, v, names)
    tau0 = rng.normal(scale=tau_scale, size=model.n_joints)
    qdd, _, _ = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, tau0)
    return fd, qdd, tau0


class ArraySource:
    """A :class:`pipeline.io.source.FrameSource` over frames held in memory (one :class:`FrameBatch`), for
    replays of constructed motions. ``truth`` true: the batch's ``truth_*`` are the ground truth."""

    def __init__(self, spec: RobotSpec, frames, contact_names: Sequence[str], *, truth_points: Sequence[str] = (),
                 friction: float | None = 1.0, has_feedforward: bool = True) -> None:
        from pipeline.io.source import LogContext

        model = spec.model()
        self.context = LogContext(source="constructed", robot=spec, joint_names=model.joint_names,
                                  contact_names=tuple(contact_names), truth_point_names=tuple(truth_points),
                                  control_dt_ns=DT_NS, has_feedforward=has_feedforward,
                                  friction_coefficient=friction)
        self.frames = frames
        self.damage: list[str] = []
        self.has_truth = bool(truth_points)

    @property
    def frame_count(self) -> int:
        return self.frames.n_frames

    def batches(self, batch_frames: int):
        from pipeline.replay.window import slice_batch

        for start in range(0, self.frames.n_frames, batch_frames):
            yield slice_batch(self.frames, slice(start, start + batch_frames))

    def events(self) -> list:
        return []

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def constant_frames(q: np.ndarray, tau: np.ndarray, n_contacts: int, frames: int = 60, *, v=None, tau_ff=None):
    """``frames`` control frames at 500 Hz holding ``q`` still (``v = 0``, ``qdd_des = 0``) under ``tau``."""
    from pipeline.io.source import FrameBatch

    nv = q.size - 1
    return FrameBatch(
        t_ns=np.arange(frames, dtype=np.int64) * DT_NS,
        q=np.tile(q, (frames, 1)),
        v=np.zeros((frames, nv)) if v is None else np.tile(v, (frames, 1)),
        tau=np.tile(tau, (frames, 1)),
        qdd_des=np.zeros((frames, nv)),
        tau_ff=np.tile(tau if tau_ff is None else tau_ff, (frames, 1)),
        contact_active=np.ones((frames, n_contacts), dtype=bool),
    )
