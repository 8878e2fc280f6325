"""One pass over a log: its frames' constraint-free rows (:mod:`.regressor`) into time blocks (:mod:`.accumulate`).

The frames are what the replay computes (:func:`~pipeline.replay.run.replay_frames`'s inputs): the source's ``q``,
``v`` (a robot log's estimated base state), the acceleration (a robot log's smoothing derivative ``FrameBatch.qdd``,
else the forward difference of the logged velocities over the control period, :func:`~pipeline.dynamics.estimators.
forward_difference_acceleration`, the replay's ``eq17-diff``: never ``qdd_des``, which is what the controller
wanted, not what happened), the applied
torques, and the replay's contact set per frame (:func:`~pipeline.replay.steps.contact_sets`); eq 15's decomposition
and projector come from :func:`~pipeline.dynamics.inverse_dynamics`.

The forward difference ``(v_{k+1} - v_k) / dt`` is the mean acceleration over the control period, under the torque
held there (zero-order hold), not the acceleration at frame ``k``: for a plant integrated with ``n`` (semi-implicit
Euler) steps per control period it is, to second order, the acceleration ``(n - 1) / 2`` steps after the frame (the
mean of ``a(t_k + i dt / n)``, ``i < n``), so the regressor is evaluated at the state that far into the period
(:func:`difference_time`; fbid's plant: 2 steps, a quarter period). Paired with the frame's own state instead, the
lag looks like a negative viscous friction of ``M omega^2 dt / 4`` (measured on the 0.4 Hz squat: 0.02 N m s/rad, and
a 12x larger residual). A robot log's smoothing derivative is centred on its frame: no shift.

Frames are split by time: the first ``1 - holdout`` of the log's frames train (in :data:`~.solve.JACKKNIFE_BLOCKS`
contiguous blocks), the rest are held out. Frames where the rigid-body model with the logged contacts cannot hold
are left out, counted by reason: no acceleration (the last frame), a contact switch within :data:`SWITCH_GUARD_S`
(the contact instant is uncertain, the smoothing spreads it, and an impact's fast transient breaks the difference
pairing below: measured on ``biped_stepping``, 0.05 s left 4x the held-out residual's error of 0.1 s), a joint
within :data:`LIMIT_MARGIN_RAD` of a
position limit (a hard stop's torque is in no model; the same time guard), a push (an external force on the robot
the equations do not have; :data:`EVENT_GUARD_S` around it) or a stumble (a swing foot touching), and from
:data:`FALL_GUARD_S` before a fall on (the robot lies on other bodies than its feet). Events the source knows before
the pass (an fbid log's) are used; contact switches and limits are found in each batch and its context (the frames
within the guard before and after it, :func:`~pipeline.replay.window.windows`).

Joints in stiction (``stick_radps`` > 0): a joint slower than that in a frame is taken as held by static friction, a
torque anywhere within its Coulomb bound that no regressor predicts; it is removed from the frame's equations as a
contact force is (:func:`locked_joint_rows`). Measured on the biped's realistic squat: the joints a squat never moves
(abduction, yaw) biased identified directions by 5-15 of their deviations without it.

Contacts are conservative: a log with ground truth (a simulation) also counts a foot as in contact whenever one of
its truth points presses (above the replay's ``truth_contact_threshold_N``), even if the controller believed it in
swing. An extra contact only removes equations; a missing one (a swing foot scuffing the ground: measured on
``biped_stepping``, 5 N m RMS of residual with the true model in single support) biases every parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from ..dynamics.decomposition import inverse_dynamics
from ..dynamics.estimators import forward_difference_acceleration
from ..errors import FbidError, InputError
from ..io.source import FrameBatch, FrameSource
from ..replay.context import ReplayContext
from ..replay.steps import ContactSets, contact_sets
from ..replay.window import BatchWindow, ContextSpan, windows
from ..state.differentiate import SmoothingDifferentiator
from .accumulate import RowFactor
from .regressor import projected_rows
from .solve import JACKKNIFE_BLOCKS

__all__ = ["EVENT_GUARD_S", "FALL_GUARD_S", "LIMIT_MARGIN_RAD", "SWITCH_GUARD_S", "LogRows", "collect",
           "difference_time"]

SWITCH_GUARD_S = 0.1  # frames this close to a contact switch (or to a joint at its limit) are left out
LIMIT_MARGIN_RAD = 2e-3  # a joint this close to a position limit (rad, or m) may be on its hard stop
EVENT_GUARD_S = 0.1  # ... this close to a push or a stumble
FALL_GUARD_S = 1.0  # ... and everything from this long before a fall
CHUNK_FRAMES = 256  # frames whose regressors are held at once (memory: 256 x nv x P doubles)


@dataclass
class LogRows:
    """What one log contributes: training blocks, held-out rows (constraint-free, and per joint the torque error),
    the contact sets of its training frames, frame counts by fate, and training sums for the friction scales."""

    source: str
    width: int  # P + 1
    n_joints: int
    train: list[RowFactor] = field(default_factory=list)
    test: RowFactor = field(init=False)
    test_joints: list[RowFactor] = field(default_factory=list)
    contact_sets: set[tuple[str, ...]] = field(default_factory=set)
    frames: dict[str, int] = field(default_factory=dict)
    tau_sq: np.ndarray = field(init=False)
    qd_sq: np.ndarray = field(init=False)
    t_split_ns: int | None = None  # stamp of the first held-out frame

    def __post_init__(self) -> None:
        self.train = [RowFactor(self.width) for _ in range(JACKKNIFE_BLOCKS)]
        self.test = RowFactor(self.width)
        self.test_joints = [RowFactor(self.width) for _ in range(self.n_joints)]
        self.tau_sq = np.zeros(self.n_joints)
        self.qd_sq = np.zeros(self.n_joints)
        self.frames = {"total": 0, "train": 0, "test": 0, "no_acceleration": 0, "contact_switch": 0,
                       "joint_limit": 0, "push": 0, "stumble": 0, "fall": 0}


def _event_intervals(source: FrameSource) -> list[tuple[int, int, str]]:
    """``(start_ns, end_ns, reason)`` of the frames to leave out for the events known before the pass."""
    try:
        events = source.events()
    except FbidError:  # a log without an events channel
        return []
    out: list[tuple[int, int, str]] = []
    push_start: int | None = None
    g, big = int(EVENT_GUARD_S * 1e9), np.iinfo(np.int64).max
    for ev in events:
        if ev.kind == "push_start":
            push_start = ev.t_ns
        elif ev.kind == "push_end" and push_start is not None:
            out.append((push_start - g, ev.t_ns + g, "push"))
            push_start = None
        elif ev.kind == "stumble":
            out.append((ev.t_ns - g, ev.t_ns + g, "stumble"))
        elif ev.kind == "fall":
            out.append((ev.t_ns - int(FALL_GUARD_S * 1e9), big, "fall"))
    if push_start is not None:
        out.append((push_start - g, big, "push"))
    return out


def _switch_times(active: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Stamps of the frames whose contact flags differ from the frame before."""
    return t_ns[1:][np.any(active[1:] != active[:-1], axis=1)]


def _near(t_ns: np.ndarray, stamps: np.ndarray, guard_ns: int) -> np.ndarray:
    """``(F,)`` whether a stamp of ``stamps`` (sorted) is within ``guard_ns`` of each ``t_ns``."""
    return np.searchsorted(stamps, t_ns - guard_ns, side="left") < np.searchsorted(stamps, t_ns + guard_ns,
                                                                                    side="right")


class _Pass:
    """The state of one log's pass (see :func:`collect`)."""

    def __init__(self, ctx: ReplayContext, out: LogRows, first_test: int, friction: bool, alpha: float,
                 smoother: SmoothingDifferentiator | None = None, stick_radps: float = 0.0) -> None:
        self.ctx, self.out, self.first_test, self.friction = ctx, out, first_test, friction
        self.smoother, self.stick_radps = smoother, stick_radps
        self.alpha = 0.0 if smoother is not None else alpha  # a zero-phase smoothing is centred on its frame
        self.index = 0  # stream position of the batch's first frame
        self.intervals: list[tuple[int, int, str]] = []
        pm = ctx.model.model
        self.lower, self.upper = pm.lowerPositionLimit[7:], pm.upperPositionLimit[7:]
        log = ctx.log
        foot_of = log.foot_of()
        truth_foot = np.array([foot_of.get(p, -1) for p in log.truth_point_names], dtype=int)
        contact_foot = np.array([foot_of.get(c, -1) for c in log.contact_names], dtype=int)
        # (P, c): truth point p touching puts contact c (of the same foot) in the set
        self.truth_to_contact = (truth_foot[:, None] == contact_foot[None, :]) & (truth_foot[:, None] >= 0)

    def contacts(self, batch: FrameBatch) -> ContactSets:
        """The replay's contact sets of ``batch``, with every foot its ground truth shows touching (module
        docstring)."""
        cfg = self.ctx.config
        if (cfg.contacts != "log" or batch.contact_active is None or batch.truth_in_contact is None
                or batch.truth_force is None or not self.truth_to_contact.size):
            return contact_sets(self.ctx, batch)
        touching = batch.truth_in_contact & (np.nan_to_num(batch.truth_force[:, :, 2]) > cfg.truth_contact_threshold_N)
        active = batch.contact_active | ((touching.astype(int) @ self.truth_to_contact.astype(int)) > 0)
        return contact_sets(self.ctx, replace(batch, contact_active=active))

    def reasons(self, window: BatchWindow, qdd: np.ndarray) -> np.ndarray:
        """``(F,)`` object array: why each frame of the window's batch is left out (``""``: kept). Switches (of the
        replay's contact flags or the conservative ones) and joints at a limit are looked for in the window's
        context too."""
        frames, t_ns = window.frames, window.batch.t_ns
        why = np.full(len(t_ns), "", dtype=object)
        g = int(SWITCH_GUARD_S * 1e9)
        flags = np.concatenate([self.contacts(frames).active, contact_sets(self.ctx, frames).active], axis=1)
        why[_near(t_ns, _switch_times(flags, frames.t_ns), g)] = "contact_switch"
        qj = frames.q[:, 7:]
        at_limit = np.any((qj - self.lower < LIMIT_MARGIN_RAD) | (self.upper - qj < LIMIT_MARGIN_RAD), axis=1)
        why[(why == "") & _near(t_ns, frames.t_ns[at_limit], g)] = "joint_limit"
        for lo, hi, reason in self.intervals:
            why[(why == "") & (t_ns >= lo) & (t_ns <= hi)] = reason
        why[(why == "") & ~np.all(np.isfinite(qdd), axis=1)] = "no_acceleration"
        return why

    def effective_state(self, window: BatchWindow) -> FrameBatch:
        """The batch's states advanced by ``alpha`` of the control period (module docstring): ``q`` along the
        geodesic to the next frame's (``pinocchio.interpolate``), ``v`` linearly (the log's last frame stays)."""
        batch = window.batch
        if self.alpha == 0.0:
            return batch
        frames, at = window.frames, window.at
        nxt = np.minimum(at + 1, frames.n_frames - 1)
        pm = self.ctx.model.model
        q = np.array([pin.interpolate(pm, frames.q[i], frames.q[j], self.alpha) for i, j in zip(at, nxt, strict=True)])
        return replace(batch, q=q, v=batch.v + self.alpha * (frames.v[nxt] - batch.v))

    def motion(self, window: BatchWindow) -> tuple[np.ndarray, FrameBatch]:
        """The batch's acceleration and the state and torque its rows use: a robot log's own (its smoothing
        derivative); with a smoother (``--acceleration smooth``: an fbid log with noisy sensors) the zero-phase
        smoothed ``v``, its derivative and the torque smoothed alike (the same filter on both sides of the
        equations, so that their noise does not bias the fit: a noisy ``v`` in the viscous regressor would shrink
        the viscous friction); else the forward difference of the logged velocities at the effective state."""
        batch, frames = window.batch, window.frames
        if batch.qdd is not None:
            return batch.qdd, batch
        if self.smoother is not None and frames.tau is not None:
            v, qdd = self.smoother(frames.t_ns, frames.v, orders=(0, 1), at=window.at)
            (tau,) = self.smoother(frames.t_ns, frames.tau, orders=(0,), at=window.at)
            return qdd, replace(batch, v=v, tau=tau)
        return forward_difference_acceleration(frames.t_ns, frames.v, window.at), self.effective_state(window)

    def add(self, window: BatchWindow) -> None:
        """Rows of the kept frames of the window's batch."""
        out, batch = self.out, window.batch
        if batch.tau is None:
            raise InputError(f"{self.ctx.log.source}: the log has no joint efforts (torques): nothing to identify "
                             "inertial parameters from")
        qdd, batch = self.motion(window)
        sets = self.contacts(batch)
        why = self.reasons(window, qdd)
        for reason in np.unique(why[why != ""]):
            out.frames[str(reason)] += int(np.sum(why == reason))
        pos = self.index + np.arange(batch.n_frames)
        self.index += batch.n_frames
        out.frames["total"] += batch.n_frames
        if out.t_split_ns is None and pos[-1] >= self.first_test:
            out.t_split_ns = int(batch.t_ns[np.argmax(pos >= self.first_test)])
        keep = why == ""
        block = np.where(pos >= self.first_test, -1, pos * JACKKNIFE_BLOCKS // max(self.first_test, 1))
        for b in np.unique(block[keep]):
            idx = np.flatnonzero(keep & (block == b))
            for chunk in np.array_split(idx, -(-idx.size // CHUNK_FRAMES)):
                self._rows(batch, qdd, sets.per_frame, chunk, int(b))

    def _rows(self, batch: FrameBatch, qdd: np.ndarray, per_frame: list[tuple[str, ...]], idx: np.ndarray,
              block: int) -> None:
        out, ctx = self.out, self.ctx
        assert batch.tau is not None
        q, v, a, tau = batch.q[idx], batch.v[idx], qdd[idx], batch.tau[idx]
        names = [per_frame[i] for i in idx]
        fd = ctx.model.batch_dynamics(q, v, names)
        J = fd.J_c if self.stick_radps <= 0 else locked_joint_rows(fd.J_c, v[:, 6:], self.stick_radps)
        res = inverse_dynamics(fd.M, fd.h, J, a, ctx.weights)
        test = block < 0
        assert res.decomposition is not None
        rows = projected_rows(ctx.model.model, res.decomposition, res.P if test else None, q, v, a, tau,
                              self.friction)
        if test:
            out.test.add(rows.stacked())
            assert rows.C is not None and rows.d is not None
            for j, acc in enumerate(out.test_joints):
                acc.add(np.concatenate([rows.C[:, j, :], rows.d[:, j : j + 1]], axis=1))
            out.frames["test"] += idx.size
            return
        out.train[block].add(rows.stacked())
        out.frames["train"] += idx.size
        out.contact_sets.update(names)
        out.tau_sq += np.sum(tau**2, axis=0)
        out.qd_sq += np.sum(v[:, 6:] ** 2, axis=0)


def locked_joint_rows(J_c: np.ndarray, qd: np.ndarray, stick_radps: float) -> np.ndarray:
    """``(F, m + n, nv)``: ``J_c (F, m, nv)`` with, for each joint slower than ``stick_radps`` (``qd (F, n)``), the
    row ``e_{6 + j}^T`` (zero rows for the others, which the decomposition's rank-revealing step drops).

    A joint in stiction holds with a friction torque anywhere in ``+-F_c``, which no regressor predicts (nor does the
    smoothed Coulomb term ``F_c tanh(qd / v_s)`` below ``v_s``); like a contact force it is an unknown acting along
    a known direction, ``S^T e_j``, so the constraint-free rows are taken orthogonal to it as well: eq 15's
    decomposition of ``[J_C; e_j^T]`` removes it exactly as it removes the contact forces (the joint's torque and
    its friction then enter no row of that frame)."""
    F, _, nv = J_c.shape
    n = qd.shape[1]
    lock = np.zeros((F, n, nv))
    j = np.arange(n)
    lock[:, j, 6 + j] = (np.abs(qd) < stick_radps).astype(float)
    return np.concatenate([J_c, lock], axis=1)


def difference_time(source: FrameSource) -> float:
    """``alpha``: where in the control period the forward difference of an fbid log's velocities is the
    acceleration, as a fraction of the period (module docstring): ``(n - 1) / (2 n)`` for ``n`` simulation steps per
    control step (0 for a log that does not say)."""
    header = getattr(source, "header", None)
    sim, control = getattr(header, "sim_dt_ns", None), getattr(header, "control_dt_ns", None)
    if not (isinstance(sim, int) and isinstance(control, int) and 0 < sim <= control and control % sim == 0):
        return 0.0
    n = control // sim
    return (n - 1) / (2 * n)


def collect(source: FrameSource, ctx: ReplayContext, n_frames: int, holdout: float, friction: bool,
            batch_frames: int, smooth_hz: float | None = None, stick_radps: float = 0.0) -> LogRows:
    """The rows of every kept frame of ``source`` (module docstring); ``n_frames``: the log's frame count (the time
    split falls at frame ``floor((1 - holdout) n_frames)``); ``smooth_hz``: an fbid log's accelerations from the
    zero-phase smoothing derivative of this cut-off (:meth:`_Pass.motion`) instead of the forward difference;
    ``stick_radps``: joints slower than this are taken as in stiction (:func:`locked_joint_rows`; 0: none)."""
    n = ctx.model.n_joints
    width = 10 * (ctx.model.model.njoints - 1) + (2 * n if friction else 0) + 1
    out = LogRows(ctx.log.source, width, n)
    first_test = int(np.floor((1.0 - holdout) * n_frames))
    smoother = None if smooth_hz is None else SmoothingDifferentiator(smooth_hz)
    p = _Pass(ctx, out, first_test, friction, difference_time(source), smoother, stick_radps)
    p.intervals = _event_intervals(source)
    span = ContextSpan(frames=1, seconds=max(SWITCH_GUARD_S, 0.0 if smoother is None else smoother.half_width_s))
    for window in windows(source.batches(batch_frames), span, span):
        p.add(window)
    return out
