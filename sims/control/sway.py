"""A standing robot swaying its base: the feet stay where they stand, the base moves on a slow ellipse and bobs up
and down (a squat), for any robot spec with any feet (point feet hold their position, 6-D feet their pose).

:func:`sway_plan` samples the motion every control period by inverse kinematics of the feet with the base pose
given (upright, at its nominal position plus the sway offset), like the biped's stepping plan; velocities and
accelerations by central differences of the samples (:meth:`PlannedMotion.from_samples`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from pipeline import RobotModel, RobotSpec

from .motions import PlannedMotion, smoothstep

__all__ = ["BaseSway", "sway_offsets", "sway_plan"]

_DAMPING = 1e-12  # damped least squares of the stacked feet tasks
_TOLERANCE = 1e-9  # largest foot task error (m, rad) the IK stops at (the damping leaves ~1e-13)


@dataclass(frozen=True)
class BaseSway:
    """Base offset from its nominal position, world axes: ``amplitude_m[i] sin(2 pi freq_hz[i] t + phase_rad[i])``,
    scaled by a smooth ramp from 0 to 1 over ``ramp_s`` (a start from rest)."""

    amplitude_m: tuple[float, float, float] = (0.01, 0.02, 0.015)
    freq_hz: tuple[float, float, float] = (0.5, 0.5, 1.0)
    phase_rad: tuple[float, float, float] = (0.0, 1.5707963267948966, 0.0)
    ramp_s: float = 0.5


def sway_offsets(sway: BaseSway, t_s: np.ndarray) -> np.ndarray:
    """``(T, 3)`` base offsets (m) at the times ``t_s``."""
    e, _, _ = smoothstep(t_s, 0.0, sway.ramp_s)
    w = 2.0 * np.pi * np.asarray(sway.freq_hz)
    return e[:, None] * np.asarray(sway.amplitude_m) * np.sin(w * t_s[:, None] + np.asarray(sway.phase_rad))


class _FeetIK:
    """Joints that put every foot at its target with the base pose given: stacked foot tasks (a 6-D foot its pose,
    in its frame; a point foot its world position), damped least squares, the posture ``q_rest`` in the null space."""

    def __init__(self, spec: RobotSpec, model: RobotModel, q0: np.ndarray) -> None:
        self.model, self.data = model, model.model.createData()
        pm = model.model
        self.tasks: list[tuple[int, bool, pin.SE3]] = []  # (frame id, 6-D, target)
        pin.framesForwardKinematics(pm, self.data, q0)
        for foot in spec.feet:
            six = foot in spec.foot_frames and spec.foot_contact == "6d"
            frame = spec.foot_frames[foot].name if six else spec.feet[foot][0]
            fid = pm.getFrameId(frame)
            self.tasks.append((fid, six, self.data.oMf[fid].copy()))
        self.q_rest = q0[7:].copy()

    def _errors(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pm, data = self.model.model, self.data
        pin.framesForwardKinematics(pm, data, q)
        pin.computeJointJacobians(pm, data, q)
        errs, rows = [], []
        for fid, six, target in self.tasks:
            if six:
                errs.append(pin.log6(data.oMf[fid].actInv(target)).vector)
                rows.append(pin.getFrameJacobian(pm, data, fid, pin.ReferenceFrame.LOCAL)[:, 6:])
            else:
                errs.append(target.translation - data.oMf[fid].translation)
                rows.append(pin.getFrameJacobian(pm, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3, 6:])
        return np.concatenate(errs), np.vstack(rows)

    def solve(self, q: np.ndarray, iters: int = 30) -> np.ndarray:
        q = q.copy()
        for _ in range(iters):
            err, J = self._errors(q)
            if np.abs(err).max() < _TOLERANCE:
                break
            G = J @ J.T + _DAMPING * np.eye(len(err))
            dq = J.T @ np.linalg.solve(G, err)
            null = np.eye(J.shape[1]) - J.T @ np.linalg.solve(G, J)
            q[7:] += dq + null @ (0.5 * (self.q_rest - q[7:]))
        return q


def sway_plan(spec: RobotSpec, model: RobotModel, sway: BaseSway, *, dt_s: float, duration_s: float,
              stance: Sequence[str] | None = None) -> PlannedMotion:
    """The sway (:class:`BaseSway`) of ``spec`` sampled every ``dt_s`` for ``duration_s``, every foot in stance (or
    ``stance``); the feet's targets are where they are in the nominal posture."""
    q0 = model.neutral()
    q0[2] = spec.nominal_base_height_m
    q0[7:] = model.joint_vector(spec.nominal_q)
    ik = _FeetIK(spec, model, q0)
    T = round(duration_s / dt_s) + 1
    base = q0[:3] + sway_offsets(sway, np.arange(T) * dt_s)
    q_plan = np.empty((T, model.n_joints))
    q = q0.copy()
    for i in range(T):
        q[:3] = base[i]
        q = ik.solve(q)
        q_plan[i] = q[7:]
    feet = tuple(spec.feet) if stance is None else tuple(stance)
    params = {"type": "sway", **asdict(sway), "duration_s": duration_s}
    return PlannedMotion.from_samples(dt_s, q_plan, [feet] * T, base, params)
