"""Desired motions: joint trajectories (with analytic or planned velocities and accelerations) and
the stance each instant believes in.

- :class:`SquatMotion`: the paper's squat/bow, combined sinusoids on hip, knee and ankle flexion of
  both legs (and the torso), with the knee centre drifting so the knee reaches full extension (its
  joint limit, 0 rad) at the end; a smooth envelope starts it from rest.
- :class:`ExcitationMotion`: an identification's excitation trajectory, a sum of sinusoids per joint (each joint
  its own amplitudes, frequencies and phases) on the nominal posture, feet kept down;
- :class:`PlannedMotion`: a joint trajectory sampled at the control rate (from inverse kinematics
  of base and foot trajectories), with a stance schedule and a base x-y reference for eq 19-20.
- :func:`stepping_plan`: the paper's stepping pattern (double, right, double, left, ...) with a
  squat superimposed, planned by inverse kinematics on the Pinocchio model; its base and stance
  (:func:`stepping_schedule`) need no inverse kinematics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from pipeline import RobotModel, RobotSpec

from .controller import Reference

__all__ = ["FEET", "ExcitationMotion", "Motion", "PlannedMotion", "SquatMotion", "StepPattern", "StepSchedule",
           "base_reference", "column_slice", "sample_index", "smoothstep", "stepping_base_xy", "stepping_plan",
           "stepping_schedule"]


class Motion(Protocol):
    """A desired motion: the reference at each control instant ``t`` (s) and the stance it believes in."""

    def __call__(self, t: float) -> Reference: ...

    def stance_at(self, t: float) -> tuple[str, ...]:
        """``self(t).stance`` without building the reference."""
        ...

    def parameters(self) -> dict[str, object]:
        """JSON-able description (the log's ``motion`` parameters)."""
        ...


def sample_index(t: float, dt_s: float, n: int) -> int:
    """The sample of a plan of ``n`` samples every ``dt_s`` that holds at ``t`` (s): nearest, clipped."""
    return min(max(round(float(t) / dt_s), 0), n - 1)  # scalar clip (called twice per control frame)


def smoothstep(t: float | np.ndarray, t0: float, t1: float) -> tuple[Any, Any, Any]:
    """Cubic ramp from 0 at ``t0`` to 1 at ``t1``, with its first and second time derivatives."""
    T = t1 - t0
    if isinstance(t, float | int):  # scalar fast path (called twice per control frame)
        u = min(1.0, max(0.0, (t - t0) / T))
        if 0.0 < u < 1.0:
            return 3 * u * u - 2 * u**3, 6 * u * (1 - u) / T, (6 - 12 * u) / T**2
        return 3 * u * u - 2 * u**3, 0.0, 0.0
    u = np.clip((np.asarray(t, float) - t0) / T, 0.0, 1.0)
    inside = (u > 0) & (u < 1)
    return 3 * u**2 - 2 * u**3, np.where(inside, 6 * u * (1 - u) / T, 0.0), np.where(inside, (6 - 12 * u) / T**2, 0.0)


@dataclass(frozen=True)
class SquatMotion:
    """Squat/bow: ``q_j(t) = q0_j + e(t) A_j sin(2 pi f t + phi_j)`` on sagittal joints of both legs.

    ``e(t)`` ramps smoothly from 0 to 1 over ``ramp_s``. With ``knee_extension`` the knee centre
    moves from its nominal value down to ``A_knee`` over the run, so that the knee's trough reaches
    0 rad (full extension, the joint limit) at ``duration_s``; hip and ankle flexion extend by half as
    much so the pelvis stays upright and the centre of mass stays over the feet.
    """

    spec: RobotSpec
    joint_names: tuple[str, ...]
    freq_hz: float
    duration_s: float
    amplitude_rad: Mapping[str, float]  # keys: hip_flex, knee_flex, ankle_flex, torso_flex
    phase_rad: Mapping[str, float] = field(default_factory=dict)
    ramp_s: float = 1.0
    knee_extension: bool = True
    stance: tuple[str, ...] = ("l_foot", "r_foot")

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        q0 = np.array([self.spec.nominal_q.get(j, 0.0) for j in self.joint_names])
        amp, phase = np.zeros(n), np.zeros(n)
        knee = np.zeros(n, dtype=bool)
        leg_pitch = np.zeros(n, dtype=bool)
        for i, j in enumerate(self.joint_names):
            key = j[2:] if j[:2] in ("l_", "r_") else j
            amp[i] = self.amplitude_rad.get(key, 0.0)
            phase[i] = self.phase_rad.get(key, 0.0)
            knee[i] = key == "knee_flex"
            leg_pitch[i] = key in ("hip_flex", "ankle_flex")
        object.__setattr__(self, "_q0", q0)
        object.__setattr__(self, "_amp", amp)
        object.__setattr__(self, "_phase", phase)
        object.__setattr__(self, "_knee", knee)
        object.__setattr__(self, "_leg_pitch", leg_pitch)
        # knee extension: the centre's total drop per joint (knee 1, hip and ankle flexion 1/2, others 0)
        if self.knee_extension:
            drop = float(np.max(q0[knee] - amp[knee]))
            share = np.where(knee, 1.0, np.where(leg_pitch, 0.5, 0.0))
            object.__setattr__(self, "_drop", share * drop)

    def parameters(self) -> dict[str, object]:
        return {
            "type": "squat",
            "freq_hz": self.freq_hz,
            "duration_s": self.duration_s,
            "amplitude_rad": dict(self.amplitude_rad),
            "phase_rad": dict(self.phase_rad),
            "ramp_s": self.ramp_s,
            "knee_extension": self.knee_extension,
            "stance": list(self.stance),
        }

    def __call__(self, t: float) -> Reference:
        q0, A, phi = self._q0, self._amp, self._phase  # type: ignore[attr-defined]
        w = 2 * np.pi * self.freq_hz
        e, de, dde = smoothstep(t, 0.0, self.ramp_s)
        s, c = np.sin(w * t + phi), np.cos(w * t + phi)
        q = q0 + e * A * s
        v = de * A * s + e * A * w * c
        a = dde * A * s + 2 * de * A * w * c - e * A * w**2 * s
        if self.knee_extension:
            # the knee centre moves from q0 to A (so its trough q0 - drop - A reaches 0); hip and
            # ankle extend by half as much each so hip - knee + ankle (the pelvis pitch with flat
            # feet) and the centre of mass over the feet are kept: the legs straighten
            r, dr, ddr = smoothstep(t, self.ramp_s, self.duration_s)
            drop = self._drop  # type: ignore[attr-defined]
            q -= drop * r
            v -= drop * dr
            a -= drop * ddr
        return Reference(q, v, a, self.stance)

    def stance_at(self, t: float) -> tuple[str, ...]:
        """``self(t).stance`` without building the reference."""
        return self.stance


@dataclass(frozen=True)
class ExcitationMotion:
    """``q_j(t) = q0_j + e(t) sum_k A_jk sin(2 pi f_k t + phi_jk)``: sinusoids ``terms`` (amplitude rad, frequency
    Hz, phase rad) per joint (full names) on the nominal posture ``q0``, under the envelope ``e(t)`` (0 to 1 over
    ``ramp_s``), in the stance ``stance`` throughout. Velocities and accelerations are the analytic derivatives."""

    spec: RobotSpec
    joint_names: tuple[str, ...]
    terms: Mapping[str, Sequence[tuple[float, float, float]]]
    ramp_s: float = 1.0
    stance: tuple[str, ...] = ("l_foot", "r_foot")

    def __post_init__(self) -> None:
        rows = [(i, a, 2 * np.pi * f, p) for i, j in enumerate(self.joint_names) for a, f, p in self.terms.get(j, ())]
        object.__setattr__(self, "_q0", np.array([self.spec.nominal_q.get(j, 0.0) for j in self.joint_names]))
        object.__setattr__(self, "_rows", tuple(np.array(c) for c in zip(*rows, strict=True)) if rows else None)

    def parameters(self) -> dict[str, object]:
        return {"type": "excitation", "terms": {j: [list(t) for t in ts] for j, ts in self.terms.items()},
                "ramp_s": self.ramp_s, "stance": list(self.stance)}

    def __call__(self, t: float) -> Reference:
        q0 = self._q0  # type: ignore[attr-defined]
        q, v, a = q0.copy(), np.zeros_like(q0), np.zeros_like(q0)
        if self._rows is not None:  # type: ignore[attr-defined]
            idx, A, w, phi = self._rows  # type: ignore[attr-defined]
            e, de, dde = smoothstep(t, 0.0, self.ramp_s)
            s, c = A * np.sin(w * t + phi), A * w * np.cos(w * t + phi)
            np.add.at(q, idx, e * s)
            np.add.at(v, idx, de * s + e * c)
            np.add.at(a, idx, dde * s + 2 * de * c - e * w**2 * s)
        return Reference(q, v, a, self.stance)

    def stance_at(self, t: float) -> tuple[str, ...]:
        """``self(t).stance`` without building the reference."""
        return self.stance


@dataclass(frozen=True)
class PlannedMotion:
    """A joint trajectory sampled every ``dt_s`` with its stance schedule and base x-y reference."""

    dt_s: float
    q: np.ndarray  # (T, n)
    v: np.ndarray  # (T, n)
    a: np.ndarray  # (T, n)
    stance: tuple[tuple[str, ...], ...]  # (T,)
    base_xy: np.ndarray  # (T, 3, 2)
    params: Mapping[str, object] = field(default_factory=dict)

    @classmethod
    def from_samples(cls, dt_s: float, q: np.ndarray, stance: Sequence[tuple[str, ...]], base_pos: np.ndarray,
                     params: Mapping[str, object]) -> PlannedMotion:
        """The plan of joint samples ``q`` (T, n) and base positions ``base_pos`` (T, 3, world, m):
        velocities and accelerations by central differences (:func:`base_reference` for the base). The
        plan's arrays are read-only (``q`` too: the plan takes it over)."""
        v = np.gradient(q, dt_s, axis=0)
        a = np.gradient(v, dt_s, axis=0)
        base_xy = base_reference(base_pos, dt_s)
        for arr in (q, v, a, base_xy):
            arr.flags.writeable = False  # a plan is data, shared by the runs that track it
        return cls(dt_s, q, v, a, tuple(stance), base_xy, params)

    @property
    def duration_s(self) -> float:
        return self.dt_s * (len(self.q) - 1)

    def parameters(self) -> dict[str, object]:
        return dict(self.params)

    def first(self, duration_s: float) -> PlannedMotion:
        """The plan that planning only ``duration_s`` gives, from this longer one: its first samples, with the
        velocities and accelerations differenced again (the last samples' one-sided differences) and the
        parameters' ``duration_s``; a plan of a sampled source that does not depend on its length is then the
        same bit for bit (:class:`~sims.scenarios.PlannedSource`)."""
        n = round(duration_s / self.dt_s) + 1
        if n > len(self.q):
            raise ValueError(f"a plan of {self.duration_s} s has no first {duration_s} s")
        base_pos = np.zeros((n, 3))
        base_pos[:, :2] = self.base_xy[:n, 0]
        params = {**self.params, "duration_s": duration_s} if "duration_s" in self.params else dict(self.params)
        return PlannedMotion.from_samples(self.dt_s, self.q[:n].copy(), self.stance[:n], base_pos, params)

    def _index(self, t: float) -> int:
        return sample_index(t, self.dt_s, len(self.q))

    def __call__(self, t: float) -> Reference:
        i = self._index(t)
        return Reference(self.q[i], self.v[i], self.a[i], self.stance[i], self.base_xy[i])

    def stance_at(self, t: float) -> tuple[str, ...]:
        """``self(t).stance`` without building the reference."""
        return self.stance[self._index(t)]


def base_reference(base_pos: np.ndarray, dt_s: float) -> np.ndarray:
    """The eq-19 base x-y reference (T, 3, 2) of base positions (T, 3) sampled every ``dt_s``: position
    (m), velocity (m/s) and acceleration (m/s^2) in world x-y, by central differences."""
    ref = np.zeros((len(base_pos), 3, 2))
    ref[:, 0] = base_pos[:, :2]
    ref[:, 1] = np.gradient(base_pos[:, :2], dt_s, axis=0)
    ref[:, 2] = np.gradient(ref[:, 1], dt_s, axis=0)
    return ref


# ------------------------------------------------------------------------------------ stepping
_LIFT_DAMPING = 1e-8 * np.eye(6)  # damped least squares of the 6-D foot task
_LIFT_DAMPING.flags.writeable = False


def _leg_joint_ids(model: RobotModel, prefix: str) -> list[int]:
    return [i for i, j in enumerate(model.joint_names) if j.startswith(prefix)]


def column_slice(cols: Sequence[int], offset: int) -> slice | list[int]:
    """The columns ``offset + c`` of ``cols`` as a slice where they are contiguous (a view, no copy)."""
    idx = [offset + c for c in cols]
    if idx == list(range(idx[0], idx[-1] + 1)):
        return slice(idx[0], idx[-1] + 1)
    return idx


def _solve_leg_ik(
    model: RobotModel,
    data: pin.Data,
    q: np.ndarray,
    targets: Sequence[tuple[int, pin.SE3, list[int]]],
    q_rest: np.ndarray,
    iters: int = 20,
) -> np.ndarray:
    """Joints so that each (frame, world pose) target holds, base fixed; posture ``q_rest`` regularises.

    Per leg and iteration: damped Gauss-Newton on the 6-D pose error ``e`` in the frame,
    ``dq = J^T (J J^T + D)^-1 e``, plus the posture step ``N (q_rest - q) / 2`` in the task's null space,
    ``N = I - J^T (J J^T + D)^-1 J`` (a 7-DOF leg has one redundant DOF); both from one LAPACK ``gesv`` with
    ``[e, J]`` as right-hand sides (a plan solves this about 20 times per frame: numpy's ``solve`` wrapper
    costs four times the factorization of a 6 x 6).
    """
    q = q.copy()
    m = model.model
    local = pin.ReferenceFrame.LOCAL
    # per leg: frame, target, its columns of v and of q, the identity of its size, its rest posture, [e, J]
    legs = [(fid, target, column_slice(cols, 6), column_slice(cols, 7), np.eye(len(cols)), q_rest[cols],
             np.empty((6, 1 + len(cols)))) for fid, target, cols in targets]
    for _ in range(iters):
        pin.computeJointJacobians(m, data, q)  # (and the joints' placements)
        pin.updateFramePlacements(m, data)
        worst = 0.0
        for fid, target, v_cols, q_cols, eye, rest, rhs in legs:
            err = pin.log6(data.oMf[fid].actInv(target)).vector  # in the frame (LOCAL)
            worst = max(worst, float(np.abs(err).max()))
            J = pin.getFrameJacobian(m, data, fid, local)[:, v_cols]
            rhs[:, 0], rhs[:, 1:] = err, J
            *_, x, info = lapack.dgesv(J @ J.T + _LIFT_DAMPING, rhs)
            if info != 0:  # (D > 0 keeps J J^T + D positive definite: only a non-finite J gets here)
                raise ValueError(f"leg inverse kinematics: singular system at frame {fid} (LAPACK info {info})")
            dq = J.T @ x[:, 0]
            dq += (eye - J.T @ x[:, 1:]) @ (0.5 * (rest - q[q_cols]))
            q[q_cols] += dq
        if worst < 1e-12:
            break
    return q


FEET = ("l_foot", "r_foot")


@dataclass(frozen=True)
class StepSchedule:
    """The stepping pattern sampled every ``dt_s``: where the base is and which foot is lifted how high.

    From frame ``repeat_from`` on the pattern repeats every ``period_frames`` frames (after the ramp and
    the first period, when the squat repeats with the pattern): those frames copy the frame one period
    earlier (``lift`` holds no entry for them).
    """

    dt_s: float
    base_pos: np.ndarray  # (T, 3) world, m (base upright)
    stance: tuple[tuple[str, ...], ...]  # (T,)
    lift: tuple[tuple[str | None, float], ...]  # (lifted foot or None, lift m) for frames before repeat_from
    repeat_from: int
    period_frames: int


@dataclass(frozen=True)
class StepPattern:
    """The paper's stepping pattern: double, right, double, left, ... every ``period_s``, after a ``ramp_s``
    start from rest.

    In each double-support quarter the base shifts sideways over the next stance foot
    (``shift_fraction`` of the way to it), in the single-support quarter the other foot lifts by
    ``lift_m`` and comes back down; a ``squat_hz`` vertical squat of ``squat_m`` is superimposed.
    """

    period_s: float = 3.0
    shift_fraction: float = 0.9
    lift_m: float = 0.04
    squat_hz: float = 2.0
    squat_m: float = 0.01
    ramp_s: float = 1.0


def stepping_schedule(spec: RobotSpec, foot_y_m: Mapping[str, float], pattern: StepPattern, *, dt_s: float,
                      duration_s: float) -> StepSchedule:
    """Base and feet of the stepping ``pattern`` every ``dt_s`` for ``duration_s``, no inverse kinematics.

    ``foot_y_m``: each foot's lateral position (world y, m) in the nominal stance; the base starts at
    x = 0 and shifts to ``shift_fraction`` of the way over the next stance foot.
    """
    period_s, lift_m, squat_hz, squat_m, ramp_s = (pattern.period_s, pattern.lift_m, pattern.squat_hz,
                                                   pattern.squat_m, pattern.ramp_s)
    y_over = {f: pattern.shift_fraction * foot_y_m[f] for f in FEET}
    T = round(duration_s / dt_s) + 1
    t = np.arange(T) * dt_s
    quarter = period_s / 4.0
    stance: list[tuple[str, ...]] = []
    lifts: list[tuple[str | None, float]] = []
    base_pos = np.zeros((T, 3))
    P = round(period_s / dt_s)
    periodic = abs(P * dt_s - period_s) < 1e-9 and abs(period_s * squat_hz - round(period_s * squat_hz)) < 1e-9
    repeat_from = T
    for i, ti in enumerate(t):
        # phase within the pattern after the initial ramp (the robot starts in double support, centred)
        tp = ti - ramp_s
        if periodic and tp >= period_s + quarter:
            repeat_from = min(repeat_from, i)
            base_pos[i] = base_pos[i - P]
            stance.append(stance[i - P])
            continue
        if tp < 0:
            y, st, lift_foot, lift = 0.0, FEET, None, 0.0
        else:
            k, u = divmod(tp, quarter)
            k = int(k) % 4
            nxt = "r_foot" if k in (0, 1) else "l_foot"
            prev_y = 0.0 if tp < quarter else y_over["l_foot" if k in (0, 1) else "r_foot"]
            if k in (0, 2):  # double support: shift over the next stance foot
                s, _, _ = smoothstep(float(u), 0.0, quarter)
                y, st, lift_foot, lift = prev_y + (y_over[nxt] - prev_y) * float(s), FEET, None, 0.0
            else:  # single support on nxt, the other foot lifts
                other = "l_foot" if nxt == "r_foot" else "r_foot"
                y, st, lift_foot = y_over[nxt], (nxt,), other
                lift = lift_m * np.sin(np.pi * u / quarter) ** 2
        e, _, _ = smoothstep(float(ti), 0.0, ramp_s)
        z = spec.nominal_base_height_m - squat_m * float(e) * (1 - np.cos(2 * np.pi * squat_hz * ti)) / 2
        base_pos[i] = [0.0, y, z]
        stance.append(tuple(st))
        lifts.append((lift_foot, lift))
    return StepSchedule(dt_s, base_pos, tuple(stance), tuple(lifts), repeat_from, P)


def _nominal_feet(spec: RobotSpec, model: RobotModel) -> tuple[pin.Data, np.ndarray, dict[str, int],
                                                                dict[str, pin.SE3]]:
    """Model data, the nominal standing configuration and each foot frame's id and world pose in it."""
    data = model.model.createData()
    q0 = model.neutral()
    q0[2] = spec.nominal_base_height_m
    q0[7:] = model.joint_vector(spec.nominal_q)
    fids = {f: model.model.getFrameId(f + "_frame") for f in FEET}
    pin.framesForwardKinematics(model.model, data, q0)
    return data, q0, fids, {f: data.oMf[fids[f]].copy() for f in FEET}


def _feet_y(foot0: Mapping[str, pin.SE3]) -> dict[str, float]:
    return {f: float(pose.translation[1]) for f, pose in foot0.items()}


def stepping_base_xy(spec: RobotSpec, model: RobotModel, pattern: StepPattern, *, dt_s: float,
                     duration_s: float) -> np.ndarray:
    """The base x-y reference (T, 3, 2) of :func:`stepping_plan` with the same arguments, without its
    inverse kinematics (the base and stance do not depend on the joints)."""
    *_, foot0 = _nominal_feet(spec, model)
    sched = stepping_schedule(spec, _feet_y(foot0), pattern, dt_s=dt_s, duration_s=duration_s)
    return base_reference(sched.base_pos, dt_s)


def stepping_plan(spec: RobotSpec, model: RobotModel, pattern: StepPattern = StepPattern(), *, dt_s: float,
                  duration_s: float) -> PlannedMotion:
    """The stepping ``pattern`` (:class:`StepPattern`) sampled every ``dt_s`` for ``duration_s``.

    Joint angles come from inverse kinematics with the base upright; velocities and accelerations
    from central differences of the sampled plan. The plan does not depend on ``duration_s`` (a
    longer plan starts with the same samples).
    """
    data, q0, fids, foot0 = _nominal_feet(spec, model)
    cols = {f: _leg_joint_ids(model, f[0] + "_") for f in FEET}
    sched = stepping_schedule(spec, _feet_y(foot0), pattern, dt_s=dt_s, duration_s=duration_s)
    base_pos = sched.base_pos
    q_plan = np.empty((len(base_pos), model.n_joints))
    q = q0.copy()
    for i in range(len(base_pos)):
        if i >= sched.repeat_from:  # the pattern repeats: copy instead of solving the same IK again
            q_plan[i] = q_plan[i - sched.period_frames]
            continue
        lift_foot, lift = sched.lift[i]
        q[:3] = base_pos[i]
        q[3:7] = q0[3:7]
        targets = []
        for f in FEET:
            target = foot0[f].copy()
            if f == lift_foot:
                target.translation = target.translation + np.array([0.0, 0.0, lift])
            targets.append((fids[f], target, cols[f]))
        q = _solve_leg_ik(model, data, q, targets, q0[7:])
        q_plan[i] = q[7:]
    params = {"type": "stepping", **asdict(pattern), "duration_s": duration_s, "pattern": "double, right, double, left"}
    return PlannedMotion.from_samples(dt_s, q_plan, sched.stance, base_pos, params)
