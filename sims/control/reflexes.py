"""Terrain reflexes: the stance set from sensed contact, and swing feet that find the ground themselves.

The plan believes the ground flat; the terrain is not perceived. As on LittleDog (Mistry et al. 2010,
Section IV-E), the robot copes by feel. :class:`TerrainReflexes` sits between the motion and the
controller and turns the plan's :class:`~sims.control.controller.Reference` into the one the
controller tracks, from the foot load cells (:class:`sims.plant.foot_sensors.FootLoadSensors`):

- **sensed contact**: :class:`ContactEstimator`, a threshold with hysteresis (``touch_on_N`` /
  ``touch_off_N``) and a debounce of ``debounce_frames`` control frames on each foot's *support load*:
  the vertical (world) component of its three-axis force sensor, counted only when the force lies within
  ``support_cone`` of the vertical (:meth:`TerrainReflexes.support_loads`; measured on the obstacle
  field: a box's side wall hit in swing, read along the shank alone, was taken for a touch-down);
- **the stance set** given to the inverse dynamics (eq 15's ``J_C``) is the feet in *stance*: feet
  that touched down (sensed) and that the plan has not lifted yet; a planned lift-off takes the foot
  out at once (the controller unloads it);
- touch-downs are events (``touchdown``: foot, timing ``early`` / ``on_time`` / ``late`` / ``slid``, the
  planned time, ``height_m`` the foothold's measured height above the plan's believed ground);
- **early touch-down** (sensed contact in the descending part of a swing, ``u >= early_phase``,
  after the foot was airborne): the swing **stops**; the foot holds where it touched (its target
  ``preload_m`` lower, so the compliant PD presses it onto the ground as the plan's flat-ground
  target does: without it the foot sat in the PD's null-error position, unloaded within 0.1 s and
  lost contact on flat ground);
- **late touch-down** (the plan's touch-down time came, no contact): the foot **extends**, its target
  moving down at up to ``search_speed_mps`` (smooth start over ``search_ramp_s``) by at most
  ``max_extension_m`` below the plan, until it senses the ground;
- **a dropped foot** (a stance foot measured ``drop_m`` below its hold: it slid off an edge, or down the
  side of a box it had hit in swing, which its load cell took for a touch-down): held anew where it is if
  it senses contact, else it searches down from there (a foot held above where it stands would lift the
  body: measured, a fall on the obstacle field);
- **unloading** (a stance foot's sensor off for ``lost_contact_frames``) is reported (``contact_lost``);
  the foot stays in the stance set (the crawl unloads the foot it will lift next: measured on flat
  ground, dropping it from eq 15's set made contact flicker);
- **swing**: from wherever the foot stood, the offset from the plan's foothold decays along the
  plan's swing (minimum jerk over the planned swing time), so every swing aims at the plan's landing
  point on the believed-flat ground (an obstacle then stops it early, a hole extends it).

A foot target is the plan's foot position plus a world-frame offset ``o``: held feet keep the world
position where they touched (``o = p_hold - p_plan(t)``). Targets are relative to the plan's base
(its x-y from ``ref.base_xy``, upright, at the plan's height), so the joint targets follow from leg
inverse kinematics with the base fixed (damped Gauss-Newton: a target out of reach gives the nearest
reachable pose), and
``qd_d = J^+ (J_p qd_plan + o_dot)``, ``qdd_d = J^+ (J_p qdd_plan + Jdot_p qd_plan + o_ddot - Jdot qd_d)``
(``J_p`` the leg Jacobian at the plan's joints, ``J`` at the adapted ones). A foot's hold point is
measured: the leg's forward kinematics at the measured joints, placed at the plan's base.

Robots are data: feet, their reference frames and leg joints come from the spec and the model; a leg
of six joints or more also holds the plan's foot orientation (6-D target), a shorter one only its
position.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from pipeline import RobotModel, RobotSpec
from pipeline.errors import InputError

from .controller import Reference
from .gaits import foot_reference, leg_columns
from .motions import column_slice

__all__ = ["ContactEstimator", "Reflexes", "TerrainReflexes"]


def _finite_or_none(t_s: float) -> float | None:
    """An event's time: None where there is none (no planned touch-down: ``inf``; a log's JSON has no inf)."""
    return t_s if math.isfinite(t_s) else None

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
IK_ITERS = 10  # Gauss-Newton steps of the leg IK per frame, from the plan's joints (converges in 2-4)
IK_TOL_M = 1e-10  # ... to this residual (m, rad)
REACH_FRACTION = 0.99  # a foot target stays within this share of the straight leg's length from its hip
STANCE, SWING, SEARCH = "stance", "swing", "search"
ReflexEvent = tuple[str, dict[str, Any]]


@dataclass(frozen=True)
class Reflexes:
    """Parameters of :class:`TerrainReflexes` (SI units; frames are control frames)."""

    touch_on_N: float = 1.0  # sensed contact: support load above this for debounce_frames
    touch_off_N: float = 0.5  # ... and lost below this for debounce_frames
    debounce_frames: int = 2
    support_cone: float = 1.0  # a foot force leaning more than atan(this) from the vertical is no support (45 deg)
    early_phase: float = 0.5  # a swing's touch-down counts from this phase (the descending half)
    search_speed_mps: float = 0.1  # late touch-down: the foot target extends down at this speed
    search_ramp_s: float = 0.05  # ... reached after this time (constant acceleration)
    max_extension_m: float = 0.03  # ... by at most this far below the plan
    preload_m: float = 0.003  # a foot that touches down settles to this far below where it touched ...
    settle_s: float = 0.05  # ... in this time (minimum jerk from its target at touch-down)
    lost_contact_frames: int = 20  # a stance foot unloaded this long (40 ms) is reported (event contact_lost)
    drop_m: float = 0.008  # a stance foot this far below its hold slid off it: held anew, or searching if unloaded
    ik_damping: float = 1e-8  # damped least squares of the leg IK and rates (m^2: singular legs stay finite)

    def __post_init__(self) -> None:
        if not 0 <= self.touch_off_N <= self.touch_on_N:
            raise InputError(f"reflexes need 0 <= touch_off_N <= touch_on_N, got {self.touch_off_N!r}, "
                             f"{self.touch_on_N!r}")
        if self.debounce_frames < 1 or self.lost_contact_frames < 1:
            raise InputError("reflexes: debounce_frames and lost_contact_frames must be >= 1")
        if not (math.isfinite(self.preload_m) and self.preload_m >= 0):
            raise InputError(f"reflexes preload_m must be finite and >= 0, got {self.preload_m!r}")
        for name in ("search_speed_mps", "search_ramp_s", "max_extension_m", "settle_s", "drop_m", "support_cone"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InputError(f"reflexes {name} must be finite and > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.early_phase <= 1.0:
            raise InputError(f"reflexes early_phase must be in [0, 1], got {self.early_phase!r}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


class ContactEstimator:
    """Sensed contact per foot from load readings: hysteresis and debounce (see :class:`Reflexes`)."""

    def __init__(self, n_feet: int, config: Reflexes) -> None:
        self.config = config
        self.state: np.ndarray | None = None
        self._count = np.zeros(n_feet, dtype=int)

    def update(self, load_N: np.ndarray) -> np.ndarray:
        """The contact flags ``(n_feet,)`` after this reading (the first reading sets them without debounce)."""
        c = self.config
        if self.state is None:
            self.state = load_N > c.touch_on_N
            return self.state.copy()
        flip = np.where(self.state, load_N < c.touch_off_N, load_N > c.touch_on_N)
        self._count = np.where(flip, self._count + 1, 0)
        change = self._count >= c.debounce_frames
        self.state = self.state ^ change
        self._count[change] = 0
        return self.state.copy()


class _Foot:
    """One foot's reflex state: mode, offset of its target from the plan's (world, m) and the swing timing."""

    __slots__ = ("airborne", "hold", "lost", "mode", "o0", "planned", "t0", "t_land")

    def __init__(self) -> None:
        self.mode = STANCE
        self.hold = np.zeros(3)  # stance: where the foot stands (plan-world coordinates, m)
        self.o0 = np.zeros(3)  # swing: offset at lift-off; search: offset at its start; stance: target at touch-down
        self.t0 = 0.0  # start of the swing, the search or the stance (s)
        self.t_land = math.inf  # the plan's touch-down of this swing (s)
        self.airborne = False  # the sensor read "no contact" during this swing
        self.lost = 0  # frames a stance foot has read "no contact"
        self.planned = True  # the plan had the foot in stance at the previous frame


def _min_jerk3(u: float) -> tuple[float, float, float]:
    """Minimum-jerk ramp ``10 u^3 - 15 u^4 + 6 u^5`` on [0, 1] and its first two derivatives in ``u``."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    return u2 * u * (10 + u * (-15 + 6 * u)), 30 * u2 * (1 - u) ** 2, 60 * u * (1 - u) * (1 - 2 * u)


class TerrainReflexes:
    """The reflexes of :mod:`this module <sims.control.reflexes>` for one run (stateful; one per run).

    ``stance_at(t)`` is the motion's planned stance (to find the planned touch-down of a swing).
    Call it once per control frame: ``reflexes(t, q, ref, force_N) -> (reference, events)``.
    """

    def __init__(self, spec: RobotSpec, model: RobotModel, config: Reflexes,
                 stance_at: Callable[[float], tuple[str, ...]], control_dt_s: float) -> None:
        self.config = config
        self.model = model
        self.data = model.model.createData()
        self.feet = tuple(spec.feet)
        self.fids = [model.model.getFrameId(foot_reference(spec, f)) for f in self.feet]
        self.cols = [leg_columns(model, fid) for fid in self.fids]
        self.rows = [6 if len(c) >= 6 else 3 for c in self.cols]
        # each leg's columns of v (a slice where contiguous: a view of the Jacobian instead of a copy)
        self._v_cols = [column_slice(c, 6) for c in self.cols]
        self.stance_at = stance_at
        self.dt = control_dt_s
        self.estimator = ContactEstimator(len(self.feet), config)
        self.state = [_Foot() for _ in self.feet]
        self._q = model.neutral()  # base at the origin, upright: legs relative to the plan's base
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # the last (plan joints, adapted joints)
        # each leg's first joint (its hip, relative to the base) and its reach (straight leg: all joints 0)
        _, X0 = self._kinematics(np.zeros(model.n_joints))
        d0 = model.model.createData()
        pin.forwardKinematics(model.model, d0, self._q)
        self._hips = [d0.oMi[self._joint_id(c[0])].translation.copy() for c in self.cols]
        self._reach = [REACH_FRACTION * float(np.linalg.norm(X.translation - h)) for X, h in zip(X0, self._hips,
                                                                                                  strict=True)]
        self._started = False
        self._z_plan = 0.0  # the plan's base height above its believed ground (m), as of the last frame

    def _joint_id(self, col: int) -> int:
        """The Pinocchio joint id of actuated-joint column ``col``."""
        m = self.model.model
        return next(j for j in range(2, m.njoints) if m.joints[j].idx_v - 6 == col)

    # ------------------------------------------------------------------ kinematics (base fixed)
    def _kinematics(self, qj: np.ndarray) -> tuple[list[np.ndarray], list[pin.SE3]]:
        """Per foot: its leg's Jacobian (rows, n_leg; world-aligned) and its pose relative to the base."""
        m, d = self.model.model, self.data
        q = self._q
        q[7:] = qj
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J = [pin.getFrameJacobian(m, d, fid, _LWA)[:r, cols]
             for fid, cols, r in zip(self.fids, self._v_cols, self.rows, strict=True)]
        return J, [d.oMf[fid].copy() for fid in self.fids]

    def _drift(self, qj: np.ndarray, vj: np.ndarray) -> list[np.ndarray]:
        """Per foot: ``Jdot qd`` of its frame (rows,) with the base fixed (world-aligned, m/s^2 and rad/s^2)."""
        m, d = self.model.model, self.data
        q = self._q
        q[7:] = qj
        v = np.zeros(self.model.nv)
        v[6:] = vj
        pin.forwardKinematics(m, d, q, v, np.zeros(self.model.nv))
        out = []
        for fid, r in zip(self.fids, self.rows, strict=True):
            lin = pin.getFrameClassicalAcceleration(m, d, fid, _LWA).linear
            out.append(lin if r == 3 else np.concatenate([lin, pin.getFrameAcceleration(m, d, fid, _LWA).angular]))
        return out

    def _next_touchdown(self, foot: str, t: float) -> float:
        """The plan's next touch-down of ``foot`` after ``t`` (s), or ``inf`` within 60 s."""
        for k in range(1, round(60.0 / self.dt)):
            if foot in self.stance_at(t + k * self.dt):
                return t + k * self.dt
        return math.inf

    # ------------------------------------------------------------------ the reflexes
    def _offset(self, st: _Foot, t: float, plan: tuple[np.ndarray, np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The foot target's offset from the plan's foot ``plan = (p, v, a)`` (world, m, m/s, m/s^2), and its
        first two time derivatives."""
        c = self.config
        if st.mode == STANCE:
            # from the target at touch-down to the hold point, minimum jerk over settle_s; the settling's own
            # rate is not asked of qd_d and qdd_d (a stance foot's target moves only with the plan's base)
            s, _, _ = _min_jerk3((t - st.t0) / c.settle_s)
            return st.hold + (1.0 - s) * (st.o0 - st.hold) - plan[0], -plan[1], -plan[2]
        if st.mode == SWING:
            T = st.t_land - st.t0
            s, ds, dds = _min_jerk3((t - st.t0) / T) if math.isfinite(T) else (0.0, 0.0, 0.0)
            return st.o0 * (1.0 - s), -st.o0 * ds / T, -st.o0 * dds / T**2
        tau, v, tr = t - st.t0, c.search_speed_mps, c.search_ramp_s
        if tau < tr:
            depth, dd, ddd = 0.5 * v * tau * tau / tr, v * tau / tr, v / tr
        else:
            depth, dd, ddd = v * (tau - 0.5 * tr), v, 0.0
        if depth >= c.max_extension_m:
            depth, dd, ddd = c.max_extension_m, 0.0, 0.0
        down = np.array([0.0, 0.0, 1.0])
        return st.o0 - depth * down, -dd * down, -ddd * down

    def _transition(self, k: int, t: float, planned: bool, contact: bool, p_plan: np.ndarray,
                    p_meas: np.ndarray, offset: np.ndarray) -> ReflexEvent | None:
        """Update foot ``k``'s mode from the plan and its sensed contact; the reflex event, if any."""
        st, c, foot = self.state[k], self.config, self.feet[k]

        def touch(timing: str) -> ReflexEvent:
            st.mode, st.lost, st.t0 = STANCE, 0, t
            st.o0 = p_plan + offset  # the target at touch-down (world), where the settling starts
            st.hold = p_meas - np.array([0.0, 0.0, c.preload_m])
            return "touchdown", {"foot": foot, "timing": timing, "planned_t_s": _finite_or_none(st.t_land),
                                 "height_m": float(p_meas[2] + self._z_plan)}

        lift_off = st.planned and not planned
        st.planned = planned
        if lift_off:  # the plan lifts the foot: it swings from where it is (stance, or still searching)
            st.mode, st.o0, st.t0, st.airborne = SWING, offset.copy(), t, False
            st.t_land = self._next_touchdown(foot, t)
            return None
        if st.mode == STANCE:
            st.lost = st.lost + 1 if not contact else 0
            if p_meas[2] < st.hold[2] - c.drop_m:  # it slid off its hold (an edge, a wall it had met)
                if contact:
                    return touch("slid")
                st.mode, st.o0, st.t0 = SEARCH, p_meas - p_plan, t
                return "search", {"foot": foot, "reason": "dropped", "drop_m": float(st.hold[2] - p_meas[2])}
            if st.lost == c.lost_contact_frames:  # reported once per unloading; the foot stays a contact
                return "contact_lost", {"foot": foot}
        elif st.mode == SWING:
            st.airborne |= not contact
            if planned:
                if contact:
                    return touch("on_time")
                st.mode, st.o0, st.t0 = SEARCH, offset.copy(), t
                return "search", {"foot": foot, "planned_t_s": _finite_or_none(st.t_land)}
            T = st.t_land - st.t0
            if contact and st.airborne and (t - st.t0) >= c.early_phase * T:
                return touch("early")
        elif contact:  # SEARCH
            return touch("late")
        return None

    def support_loads(self, q: np.ndarray, X_m: list[pin.SE3], force_N: np.ndarray) -> np.ndarray:
        """Each foot's support load (n_feet,; N): the vertical world component of its sensed force (each row of
        ``force_N`` in its foot link's frame, turned into the world with the measured base orientation and
        joints), or 0 when the force leans more than ``atan(support_cone)`` from the vertical (a box's side
        wall pushing the foot back is no foothold)."""
        x, y, z, w = q[3:7].tolist()
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        out = np.zeros(len(self.feet))
        for k, X in enumerate(X_m):
            f = R @ (X.rotation @ force_N[k])
            if f[2] >= self.config.support_cone * math.hypot(f[0], f[1]):
                out[k] = f[2]
        return out

    def __call__(self, t: float, q: np.ndarray, ref: Reference, force_N: np.ndarray
                 ) -> tuple[Reference, list[ReflexEvent]]:
        """The adapted reference at control time ``t`` (s) from the measured ``q`` and the feet's sensed forces
        (n_feet, 3; N, each in its foot link's frame, :class:`sims.plant.foot_sensors.FootLoadSensors`)."""
        _, X_m = self._kinematics(q[7:])
        contact = self.estimator.update(self.support_loads(q, X_m, np.asarray(force_N, dtype=float)))
        drift_p = self._drift(ref.q_des, ref.v_des)
        J_p, X_p = self._kinematics(ref.q_des)
        base = np.zeros((3, 3))  # the plan's base: position (x, y, 0), velocity, acceleration (world)
        if ref.base_xy is not None:
            base[:, :2] = ref.base_xy
        z_meas = self._measured_heights(q, ref, X_m, X_p)
        events: list[ReflexEvent] = []
        offsets = []
        for k, foot in enumerate(self.feet):
            st, cols, J = self.state[k], self.cols[k], J_p[k][:3]
            plan = (base[0] + X_p[k].translation, base[1] + J @ ref.v_des[cols],
                    base[2] + J @ ref.a_des[cols] + drift_p[k][:3])
            p_meas = base[0] + X_m[k].translation
            if z_meas is not None:
                p_meas[2] = z_meas[k]
            if not self._started:
                st.hold, st.planned, st.t0 = p_meas.copy(), foot in ref.stance, -math.inf
                st.o0 = st.hold
            else:
                o, _, _ = self._offset(st, t, plan)
                ev = self._transition(k, t, foot in ref.stance, bool(contact[k]), plan[0], p_meas, o)
                if ev is not None:
                    events.append(ev)
            offsets.append(self._offset(st, t, plan))
        self._started = True
        self.offsets = offsets  # (the last frame's offsets and their rates, for inspection)
        qj, vj, aj = self._adapted_joints(ref, J_p, X_p, drift_p, offsets)
        stance = tuple(f for f, st in zip(self.feet, self.state, strict=True) if st.mode == STANCE)
        return Reference(qj, vj, aj, stance, ref.base_xy), events

    def _within_reach(self, k: int, p: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, float] | None]:
        """Foot ``k``'s target ``p`` (relative to the base), pulled back towards its hip to at most
        ``REACH_FRACTION`` of the straight leg's length (a held or searching foot that the plan's body moves
        away from would otherwise ask for a stretched knee, where the IK has two branches); and the unit
        vector from the hip and the ratio reach / distance when it was pulled back (the pulled-back target moves
        by that ratio times the target's motion across that vector), else None."""
        d = p - self._hips[k]
        r = float(np.linalg.norm(d))
        if r <= self._reach[k]:
            return p, None
        return self._hips[k] + d * (self._reach[k] / r), (d / r, self._reach[k] / r)

    def _solve_legs(self, qj_plan: np.ndarray, positions: list[np.ndarray], rotations: list[np.ndarray]) -> np.ndarray:
        """Joints (n,) that put every foot at ``positions`` (relative to the base; legs of six joints or more
        also at ``rotations``), from the plan's joints: damped Gauss-Newton (``ik_damping``: a target out of
        the leg's reach gives the nearest reachable pose, not a diverging step), joints kept in their limits."""
        m = self.model.model
        lo, hi = m.lowerPositionLimit[7:], m.upperPositionLimit[7:]
        q = self._q
        # warm start: the last solution moved as the plan moved (continuous where the leg is near its reach,
        # where a start from the plan's joints could land on either side of the stretched knee)
        q[7:] = qj_plan if self._last is None else self._last[1] + (qj_plan - self._last[0])
        lam = self.config.ik_damping
        for _ in range(IK_ITERS):
            J, X = self._kinematics(q[7:])
            worst = 0.0
            for k, cols in enumerate(self.cols):
                err = positions[k] - X[k].translation
                if self.rows[k] == 6:
                    err = np.concatenate([err, pin.log3(rotations[k] @ X[k].rotation.T)])
                worst = max(worst, float(np.abs(err).max()))
                q[7:][cols] = np.clip(q[7:][cols] + _damped_solve(J[k], err, lam), lo[cols], hi[cols])
            if worst < IK_TOL_M:
                break
        self._last = (np.array(qj_plan), q[7:].copy())
        return q[7:].copy()

    def _measured_heights(self, q: np.ndarray, ref: Reference, X_m: list[pin.SE3], X_p: list[pin.SE3]
                          ) -> np.ndarray | None:
        """Each foot's measured height (n_feet,) in the plan's coordinates (base at z = 0): its world height from
        the measured base pose and joints, minus the plan's base height above its believed ground (where the
        plan's stance feet put it); None when the plan has no foot down. A hold point measured so keeps the
        body's tilt and sag out of the foot targets (measured relative to the body, a tilted body at a
        touch-down would be held tilted)."""
        planned = [k for k, f in enumerate(self.feet) if f in ref.stance]
        if not planned:
            return None
        x, y, z, w = q[3:7].tolist()
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        z_plan = self._z_plan = -float(np.mean([X_p[k].translation[2] for k in planned]))
        return np.array([q[2] + float(R[2] @ X.translation) - z_plan for X in X_m])

    def _adapted_joints(self, ref: Reference, J_p: list[np.ndarray], X_p: list[pin.SE3], drift_p: list[np.ndarray],
                        offsets: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint targets, velocities and accelerations that put each foot at the plan's position plus its
        offset (leg inverse kinematics, base fixed; see the module docstring)."""
        reach = [self._within_reach(k, X.translation + o) for k, (X, (o, _, _)) in enumerate(zip(X_p, offsets,
                                                                                                    strict=True))]
        qj = self._solve_legs(ref.q_des, [p for p, _ in reach], [X.rotation for X in X_p])
        J_c, _ = self._kinematics(qj)
        lam = self.config.ik_damping
        vj = np.array(ref.v_des, dtype=float)
        for k, cols in enumerate(self.cols):
            rate = J_p[k] @ ref.v_des[cols]
            rate[:3] = _tangential(rate[:3] + offsets[k][1], reach[k][1])
            vj[cols] = _damped_solve(J_c[k], rate, lam)
        drift_c = self._drift(qj, vj)
        aj = np.array(ref.a_des, dtype=float)
        for k, cols in enumerate(self.cols):
            acc = J_p[k] @ ref.a_des[cols] + drift_p[k]
            acc[:3] = _tangential(acc[:3] + offsets[k][2], reach[k][1])
            aj[cols] = _damped_solve(J_c[k], acc - drift_c[k], lam)
        return qj, vj, aj


def _tangential(x: np.ndarray, pulled: tuple[np.ndarray, float] | None) -> np.ndarray:
    """The rate ``x`` of a target as :meth:`TerrainReflexes._within_reach` pulled it back (``pulled = (n, s)``):
    ``s (x - n (n . x))``, the first-order rate of the pulled-back target; ``x`` itself when None."""
    if pulled is None:
        return x
    n, scale = pulled
    return scale * (x - n * float(n @ x))


def _damped_solve(J: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """``J^T (J J^T + lam I)^-1 b``: the damped least-squares solution of ``J x = b`` (LAPACK ``gesv`` directly:
    a crawl solves about 17 of these 3 x 3 systems per frame, where numpy's ``solve`` wrapper costs four times the
    factorization)."""
    A = J @ J.T
    A.flat[:: A.shape[0] + 1] += lam
    *_, x, info = lapack.dgesv(A, b)
    if info != 0:  # (lam > 0 keeps J J^T + lam I positive definite: only a non-finite J gets here)
        raise ValueError(f"leg inverse kinematics: singular damped system (LAPACK info {info})")
    return J.T @ x
