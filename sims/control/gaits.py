"""Gaits for legged robots with point feet: a statically stable crawl planned by inverse kinematics.

:func:`crawl_plan` plans the base and foot trajectories of a four-legged crawl (one leg at a time,
the order hind-left, front-left, hind-right, front-right) and turns them into the joint-space plan
``q_des, v_des, a_des`` of a :class:`~sims.control.motions.PlannedMotion`:

- each step ``k`` has a *shift* phase (all feet down; the base moves so that the centre of mass goes
  from where it is to a point inside the support triangle of the three feet that stay down) and a
  *swing* phase (the base holds still; one foot lifts by ``lift_m``, moves ``stride_m`` forward in
  +x and comes down again);
- the centre-of-mass target of step ``k`` is ``c4 + stability_fraction (c3 - c4)``, with ``c4`` the
  centroid of the four footholds and ``c3`` the centroid of the support triangle; the base target is
  that minus the COM-to-base offset of the robot's configuration at mid-swing (the swinging leg
  moves the COM by about ``m_leg stride / 2 m`` during the swing, a few mm here);
- every lift-off and touch-down is a constraint switch of the stance schedule (the feet the
  controller believes in contact); the ground is believed flat at the footholds' initial height: the
  plan never knows about obstacles;
- joints from position inverse kinematics on the Pinocchio model with the base pose given (3-D
  targets per point foot; 6-D targets also accepted by :func:`solve_feet_ik`), velocities and
  accelerations from central differences of the sampled plan.

Robots are data: the feet, their reference points and the leg joints come from the spec and the
model (a foot's leg is the chain of joints that supports its contact frame); only the number of
feet (four) is assumed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from pipeline import RobotModel, RobotSpec
from pipeline.errors import InputError, ModelError

from .motions import PlannedMotion

__all__ = ["CrawlGait", "FootTarget", "crawl_plan", "crawl_sequence", "foot_reference", "leg_columns", "minimum_jerk",
           "solve_feet_ik", "swing_profile"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_DAMPING = {3: 1e-10 * np.eye(3), 6: 1e-10 * np.eye(6)}  # damped least squares (singular legs stay finite)
IK_TOL_M = 1e-11  # converged IK: second differences at 2 ms amplify its residual by 1/dt^2 (~3e-6 rad/s^2)


def minimum_jerk(u: float) -> float:
    """Quintic ramp ``10 u^3 - 15 u^4 + 6 u^5`` clamped to [0, 1] (zero velocity and acceleration at the ends)."""
    u = min(1.0, max(0.0, u))
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def swing_profile(u: float, flat_fraction: float = 0.15) -> tuple[float, float]:
    """Swing foot at phase ``u`` in [0, 1]: ``(forward progress in [0, 1], lift in [0, 1])``.

    The lift is ``(4 u (1 - u))^2`` (zero vertical velocity at lift-off and touch-down, peak 1 at
    mid-swing); the forward motion is a minimum-jerk ramp over ``[flat_fraction, 1 - flat_fraction]``,
    so the foot first rises (to 26% of the lift at the default 0.15) before it moves forward.
    """
    a = flat_fraction
    s = minimum_jerk((u - a) / (1.0 - 2.0 * a))
    b = 4.0 * u * (1.0 - u)
    return s, b * b


@dataclass(frozen=True)
class CrawlGait:
    """Parameters of the crawl (SI units; times in seconds of the plan)."""

    stride_m: float = 0.08  # every foot moves this far forward per cycle (the base too)
    lift_m: float = 0.05  # swing foot height at mid-swing above its foothold
    shift_s: float = 0.5  # body shift (four feet down) before each swing
    swing_s: float = 0.4  # one foot in the air
    stability_fraction: float = 0.8  # COM target: 0 = centre of the four feet, 1 = centroid of the support triangle
    settle_s: float = 0.5  # standing still before the first shift
    flat_fraction: float = 0.15  # swing phase share at each end with no forward foot motion
    body_height_m: float | None = None  # None: the spec's nominal base height

    def __post_init__(self) -> None:
        for name in ("stride_m", "lift_m", "shift_s", "swing_s", "settle_s"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise InputError(f"crawl {name} must be finite and >= 0, got {val!r}")
        if self.shift_s <= 0 or self.swing_s <= 0:
            raise InputError(f"crawl shift_s and swing_s must be > 0, got {self.shift_s!r}, {self.swing_s!r}")
        if not 0.0 <= self.stability_fraction <= 1.0:
            raise InputError(f"crawl stability_fraction must be in [0, 1], got {self.stability_fraction!r}")
        if not 0.0 <= self.flat_fraction < 0.5:
            raise InputError(f"crawl flat_fraction must be in [0, 0.5), got {self.flat_fraction!r}")

    @property
    def cycle_s(self) -> float:
        """One cycle: four steps (each foot once)."""
        return 4.0 * (self.shift_s + self.swing_s)

    @property
    def speed_mps(self) -> float:
        """Planned mean forward speed once walking."""
        return self.stride_m / self.cycle_s


class FootTarget(NamedTuple):
    """One IK target: a frame, its world position (3,), optionally its world rotation (3, 3), and the
    leg's joint columns (indices into the actuated joints) that move it."""

    frame_id: int
    position: np.ndarray
    rotation: np.ndarray | None
    columns: list[int]


def leg_columns(model: RobotModel, frame_id: int) -> list[int]:
    """Actuated-joint indices of the chain supporting a frame (its leg), root to tip."""
    m = model.model
    jid = m.frames[frame_id].parentJoint
    cols = [m.joints[j].idx_v - 6 for j in m.supports[jid] if j > 1]
    if not cols:
        raise ModelError(f"frame {m.frames[frame_id].name!r} is on the base: it has no leg joints")
    return cols


def solve_feet_ik(
    model: RobotModel,
    data: pin.Data,
    q: np.ndarray,
    targets: Sequence[FootTarget],
    q_rest: np.ndarray,
    *,
    iters: int = 30,
    tol: float = IK_TOL_M,
    posture_gain: float = 0.5,
) -> tuple[np.ndarray, float]:
    """Joints so that every target holds with the base pose of ``q`` fixed; returns ``(q, residual)``.

    Gauss-Newton on each leg (legs are independent with the base fixed): position targets use the
    3 translational rows of the frame Jacobian (world-aligned), pose targets the 6 rows of the
    LOCAL Jacobian with the ``log6`` error. ``q_rest`` (n,) regularises redundant legs in the task's
    null space (a square, non-singular leg has none). ``residual`` is the largest error left (m / rad).
    """
    q = q.copy()
    worst = math.inf
    for _ in range(iters):
        pin.framesForwardKinematics(model.model, data, q)
        pin.computeJointJacobians(model.model, data, q)
        worst = 0.0
        for t in targets:
            cols = [6 + c for c in t.columns]
            if t.rotation is None:
                err = t.position - data.oMf[t.frame_id].translation
                J = pin.getFrameJacobian(model.model, data, t.frame_id, _LWA)[:3, cols]
            else:
                err = pin.log6(data.oMf[t.frame_id].actInv(pin.SE3(t.rotation, t.position))).vector
                J = pin.getFrameJacobian(model.model, data, t.frame_id, pin.ReferenceFrame.LOCAL)[:, cols]
            e = float(np.max(np.abs(err)))
            worst = max(worst, e)
            if e < tol:
                continue
            JJt = J @ J.T + _DAMPING[J.shape[0]]
            dq = J.T @ np.linalg.solve(JJt, err)
            if J.shape[1] > J.shape[0]:
                N = np.eye(J.shape[1]) - J.T @ np.linalg.solve(JJt, J)
                dq += N @ (posture_gain * (q_rest[t.columns] - q[7:][t.columns]))
            q[7:][t.columns] += dq
        if worst < tol:
            break
    return q, worst


def crawl_sequence(foot_xy: Mapping[str, np.ndarray]) -> tuple[str, ...]:
    """Crawl order hind-left, front-left, hind-right, front-right of four feet, from where they stand.

    Front/hind and left/right are taken relative to the centroid of the feet (x forward, y left).
    """
    if len(foot_xy) != 4:
        raise InputError(f"a crawl needs four feet, the spec has {len(foot_xy)}: {sorted(foot_xy)}")
    c = np.mean(np.array(list(foot_xy.values())), axis=0)
    quadrant: dict[tuple[bool, bool], str] = {}
    for f, p in foot_xy.items():
        key = (bool(p[0] > c[0]), bool(p[1] > c[1]))  # (front, left)
        if key in quadrant:
            raise InputError(f"feet {quadrant[key]!r} and {f!r} stand in the same quadrant: no crawl order")
        quadrant[key] = f
    return tuple(quadrant[k] for k in ((False, True), (True, True), (False, False), (True, False)))


def _centred_stagger(home_xy: Mapping[str, np.ndarray], seq: Sequence[str], stride_m: float,
                     fraction: float, iters: int = 60) -> dict[str, float]:
    """Forward offsets (m) of the start footholds so that, in the periodic crawl, each foot's range
    relative to its hip (lift-off to touch-down) is centred on the hip's home offset.

    Planar geometry with the COM at the base origin (the legs' share of the COM offset is nearly
    constant); the map from offsets to ranges is linear, so a damped fixed-point iteration converges.
    The common mode (all feet moved alike) changes nothing relative to the hips and is removed.
    """
    d = dict.fromkeys(home_xy, 0.0)
    for _ in range(iters):
        holds = {f: np.asarray(home_xy[f], float) + np.array([d[f], 0.0]) for f in home_xy}
        centre = dict.fromkeys(home_xy, 0.0)
        for k in range(8):
            swing = seq[k % 4]
            c4 = np.mean([holds[f] for f in home_xy], axis=0)
            c3 = np.mean([holds[f] for f in home_xy if f != swing], axis=0)
            hip_x = float((c4 + fraction * (c3 - c4))[0] + home_xy[swing][0])
            if k >= 4:  # second cycle: periodic
                centre[swing] = holds[swing][0] + 0.5 * stride_m - hip_x
            holds[swing] = holds[swing] + np.array([stride_m, 0.0])
        for f in d:
            d[f] -= 0.5 * centre[f]
        mean = float(np.mean(list(d.values())))
        d = {f: v - mean for f, v in d.items()}
    return d


def foot_reference(spec: RobotSpec, foot: str) -> str:
    """The contact name whose position a foot's IK target sets: its 6-D frame, else its single point."""
    if foot in spec.foot_frames:
        return spec.foot_frames[foot].name
    points = spec.feet[foot]
    if len(points) != 1:
        raise ModelError(f"foot {foot!r} of spec {spec.name!r} has {len(points)} contact points and no "
                         "foot frame: a point-foot gait needs one reference point per foot")
    return points[0]


@dataclass(frozen=True)
class _Legs:
    """The IK of a crawl: the robot's feet, their reference frames and leg columns, the rest posture."""

    model: RobotModel
    data: pin.Data
    feet: tuple[str, ...]
    fids: Mapping[str, int]
    cols: Mapping[str, list[int]]

    def solve(self, q: np.ndarray, feet_at: Mapping[str, np.ndarray], q_rest: np.ndarray) -> tuple[np.ndarray, float]:
        """:func:`solve_feet_ik` with every foot's reference point at ``feet_at[foot]`` (world, m)."""
        targets = [FootTarget(self.fids[f], feet_at[f], None, self.cols[f]) for f in self.feet]
        return solve_feet_ik(self.model, self.data, q, targets, q_rest)


@dataclass(frozen=True)
class _Steps:
    """The crawl's steps: footholds before each step (and after the last), the base target of each."""

    gait: CrawlGait
    seq: tuple[str, ...]
    holds_at: list[dict[str, np.ndarray]]
    base_at: list[np.ndarray]
    start_xy: np.ndarray  # base x-y before the first shift

    def at(self, t: float) -> tuple[np.ndarray, str | None, dict[str, np.ndarray]]:
        """Base x-y target, swing foot (None while all four are down) and foot positions at ``t`` (s)."""
        gait = self.gait
        step_s = gait.shift_s + gait.swing_s
        tp = t - gait.settle_s
        if tp < 0:
            k, in_swing, u = 0, False, 0.0
            base_xy = self.start_xy.copy()
        else:
            k, r = divmod(tp, step_s)
            k = min(int(k), len(self.base_at) - 1)
            prev = self.base_at[k - 1] if k > 0 else self.start_xy
            in_swing = r >= gait.shift_s
            if in_swing:
                base_xy, u = self.base_at[k], (r - gait.shift_s) / gait.swing_s
            else:
                base_xy, u = prev + (self.base_at[k] - prev) * minimum_jerk(r / gait.shift_s), 0.0
        swing = self.seq[k % 4] if in_swing else None
        feet_at = dict(self.holds_at[k])
        if swing is not None:
            p = feet_at[swing]
            s, b = swing_profile(u, gait.flat_fraction)
            feet_at[swing] = p + s * (self.holds_at[k + 1][swing] - p) + b * np.array([0.0, 0.0, gait.lift_m])
        return base_xy, swing, feet_at


def _plan_steps(legs: _Legs, gait: CrawlGait, home: Mapping[str, np.ndarray], q0: np.ndarray,
                n_steps: int) -> tuple[_Steps, dict[str, float]]:
    """Footholds and base targets of ``n_steps`` steps, and the start stagger of each foot (m).

    Every step moves one foot by the stride; the start stance is staggered so that each foot is used
    symmetrically about its hip. The base target puts the COM at ``c4 + stability_fraction (c3 - c4)``
    with the swinging foot at mid-swing (three fixed-point iterations of the COM-to-base offset).
    """
    feet = legs.feet
    seq = crawl_sequence({f: home[f][:2] for f in feet})
    lift = np.array([0.0, 0.0, gait.lift_m])

    def com_offset(base_xy: np.ndarray, feet_at: Mapping[str, np.ndarray], q_warm: np.ndarray):
        """COM minus base (x-y) with the base at ``base_xy`` and the feet at ``feet_at``."""
        q = q_warm.copy()
        q[:2] = base_xy
        q, _ = legs.solve(q, feet_at, q0[7:])
        com = pin.centerOfMass(legs.model.model, legs.data, q)
        return com[:2] - q[:2], q

    stagger = _centred_stagger({f: home[f][:2] for f in feet}, seq, gait.stride_m, gait.stability_fraction)
    holds = {f: home[f] + np.array([stagger[f], 0.0, 0.0]) for f in feet}
    holds_at: list[dict[str, np.ndarray]] = []
    base_at: list[np.ndarray] = []
    q_warm = q0.copy()
    for k in range(n_steps):
        swing = seq[k % 4]
        land = holds[swing] + np.array([gait.stride_m, 0.0, 0.0])
        c4 = np.mean([holds[f][:2] for f in feet], axis=0)
        c3 = np.mean([holds[f][:2] for f in feet if f != swing], axis=0)
        com_target = c4 + gait.stability_fraction * (c3 - c4)
        mid_swing = {**holds, swing: 0.5 * (holds[swing] + land) + lift}
        base = com_target.copy()
        for _ in range(3):
            off, q_warm = com_offset(base, mid_swing, q_warm)
            base = com_target - off
        holds_at.append({f: p.copy() for f, p in holds.items()})
        base_at.append(base)
        holds[swing] = land
    holds_at.append(holds)
    return _Steps(gait, seq, holds_at, base_at, q0[:2].copy()), stagger


def _check_limits(model: RobotModel, q_plan: np.ndarray, t: np.ndarray) -> None:
    """Refuse a plan whose joints leave their limits (:class:`InputError` naming the first)."""
    lo, hi = model.model.lowerPositionLimit[7:], model.model.upperPositionLimit[7:]
    bad = np.argwhere((q_plan < lo) | (q_plan > hi))
    if bad.size:
        i, j = bad[0]
        raise InputError(f"crawl: joint {model.joint_names[j]!r} leaves its limits [{lo[j]:.3g}, {hi[j]:.3g}] "
                         f"at t = {t[i]:.3f} s (q = {q_plan[i, j]:.3g} rad)")


def crawl_plan(
    spec: RobotSpec,
    model: RobotModel,
    gait: CrawlGait = CrawlGait(),
    *,
    dt_s: float,
    duration_s: float,
) -> PlannedMotion:
    """The crawl sampled every ``dt_s`` for ``duration_s`` (see the module docstring).

    Raises :class:`~pipeline.errors.InputError` when a foothold is out of the leg's reach or a
    planned joint leaves its limits.
    """
    data = model.model.createData()
    feet = tuple(spec.feet)
    fids = {f: model.model.getFrameId(foot_reference(spec, f)) for f in feet}
    legs = _Legs(model, data, feet, fids, {f: leg_columns(model, fids[f]) for f in feet})
    q0 = model.neutral()
    q0[2] = spec.nominal_base_height_m
    q0[7:] = model.joint_vector(spec.nominal_q)
    pin.framesForwardKinematics(model.model, data, q0)
    home = {f: data.oMf[fids[f]].translation.copy() for f in feet}  # nominal stance, base at the origin in x-y
    if gait.body_height_m is not None:  # the same footholds under a lower (or higher) body
        q0[2] = gait.body_height_m
        q0, _ = legs.solve(q0, home, q0[7:])
    n_steps = max(1, math.ceil((duration_s - gait.settle_s) / (gait.shift_s + gait.swing_s)) + 1)
    steps, stagger = _plan_steps(legs, gait, home, q0, n_steps)

    T = round(duration_s / dt_s) + 1
    t = np.arange(T) * dt_s
    q_plan = np.empty((T, model.n_joints))
    base_pos = np.zeros((T, 3))
    stance: list[tuple[str, ...]] = []
    q = q0.copy()
    for i, ti in enumerate(t.tolist()):
        base_xy, swing, feet_at = steps.at(ti)
        if i >= 2:  # warm start: extrapolate the last two frames
            q[7:] = 2.0 * q_plan[i - 1] - q_plan[i - 2]
        q[:2], q[2] = base_xy, q0[2]
        q, residual = legs.solve(q, feet_at, q0[7:])
        if residual > 1e-6:
            raise InputError(f"crawl: a foothold is out of reach at t = {ti:.3f} s (IK residual {residual:.2e} m); "
                             "reduce stride_m, lift_m or stability_fraction")
        q_plan[i] = q[7:]
        base_pos[i] = q[:3]
        stance.append(tuple(f for f in feet if f != swing))
    _check_limits(model, q_plan, t)
    params = {
        "type": "crawl",
        **asdict(gait),
        "body_height_m": float(q0[2]),
        "sequence": list(steps.seq),
        "start_stagger_m": {f: float(v) for f, v in stagger.items()},
        "cycle_s": gait.cycle_s,
        "planned_speed_mps": gait.speed_mps,
        "duration_s": duration_s,
        "ground_belief": "flat at the initial footholds' height",
    }
    return PlannedMotion.from_samples(dt_s, q_plan, stance, base_pos, params)
