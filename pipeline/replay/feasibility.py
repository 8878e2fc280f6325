"""Feasibility of a replayed batch: the contact forces and torques checked against what the robot can do.

Per frame (geometry and tolerances: :mod:`pipeline.dynamics.feasibility`):

- for the force sources ``pred`` (what the controller believed) and the replay's estimate ``est`` (the first
  ``--force-estimator``), per foot in contact: unilateral normal force, friction cone (``mu`` from ``--mu``, else
  the robot profile, else the log's ground; skipped when none is known), centre of pressure inside the sole
  (flat feet);
- the applied torque (the log's ``tau``; ``tau_id`` when the log has none) against the effort limits, the logged
  joint velocities against the velocity limits (the profile: the URDF's by default).

Also the ``feasible`` estimator's projection (:func:`project_estimate`), which uses the same foot wrenches.
:class:`FeasibilityEpisodes` turns the per-frame flags into one event per violation episode.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..dynamics.feasibility import FeasibilityTolerances, cop_margin, friction_margin, limit_ratio, normal_force
from ..dynamics.projection import project_wrenches
from ..io.source import FrameBatch
from .estimators import feasible_base
from .result import EventArrays, Feasibility, FeasibilityEvent

if TYPE_CHECKING:
    from .context import ReplayContext
    from .estimators import EstimatorInputs

__all__ = ["FORCE_CHECKS", "LIMIT_CHECKS", "FeasibilityEpisodes", "FeasibilityEvents", "FootFrames", "check_batch",
           "check_values", "checked_sources", "foot_frames", "local_wrenches", "project_estimate"]

FORCE_CHECKS = ("unilateral", "cone", "cop")  # per force source; margins in N, N, m
LIMIT_CHECKS = ("torque", "velocity")  # worst |x| / limit over the joints
WORLD_UP = np.array([0.0, 0.0, 1.0])  # the ground's normal: level ground (a log gives no terrain normal)


def checked_sources(ctx: ReplayContext) -> tuple[str, ...]:
    """The force sources the checks apply to: ``pred`` and the replay's estimate (the first estimator)."""
    from .estimators import PREDICTED

    first = ctx.config.force_estimators[0] if ctx.config.force_estimators else PREDICTED
    return tuple(dict.fromkeys((PREDICTED, first)))


@dataclass(frozen=True)
class FootFrames:
    """Per frame, each foot's contact-frame rotation ``R (F, k, 3, 3)`` (identity for a foot without a frame),
    the ground normal in its axes ``n (F, k, 3)``, and ``active (F, k)``: the foot has a contact in the set."""

    R: np.ndarray
    n: np.ndarray
    active: np.ndarray


def foot_frames(ctx: ReplayContext, batch: FrameBatch, sets: Any) -> FootFrames:
    """The :class:`FootFrames` of a batch (``sets``: its :class:`~.steps.ContactSets`)."""
    feet = ctx.foot_profiles
    F, k = batch.n_frames, len(feet)
    R = np.tile(np.eye(3), (F, k, 1, 1))
    framed = [i for i, f in enumerate(feet) if f.frame is not None]
    if framed:
        R[:, framed] = ctx.model.frame_rotations(batch.q, [feet[i].frame for i in framed])  # type: ignore[misc]
    n = np.einsum("fkji,j->fki", R, WORLD_UP)  # R^T e_z
    per_set = np.array([[any(ctx.foot_of.get(c) == i for c in s) for i in range(k)] for s in sets.unique],
                       dtype=bool).reshape(len(sets.unique), k)
    return FootFrames(R, n, per_set[sets.set_of])


def local_wrenches(ctx: ReplayContext, sets: Any, frames: FootFrames, lam: np.ndarray) -> np.ndarray:
    """``(F, k, 6)`` each foot's wrench in its local axes from the contact forces ``lam (F, m)``."""
    F, m = lam.shape
    out = np.zeros((F, frames.R.shape[1], 6))
    lam3 = np.nan_to_num(lam).reshape(F, m // 3, 3)
    for s, names in enumerate(sets.unique):
        idx = np.flatnonzero(sets.set_of == s)
        G, foot_of_triplet = ctx.wrench_map(names, m)  # (6 k, m) local, (m/3,) foot (-1: none)
        local = np.zeros((idx.size, m // 3, 3))
        for i in np.unique(foot_of_triplet[foot_of_triplet >= 0]):
            t = np.flatnonzero(foot_of_triplet == i)
            local[:, t] = lam3[idx][:, t] @ frames.R[idx, i]  # f^T R = (R^T f)^T, per 3-vector
        out[idx] = (local.reshape(idx.size, m) @ G.T).reshape(idx.size, -1, 6)
    return out


def project_estimate(x: EstimatorInputs, lam: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """The ``feasible`` estimate: ``lam (F, m)`` moved to the closest feasible foot wrenches, the change spread
    over each foot's contacts by the minimum-norm ``dlam`` with ``G dlam = dw``; records ``feasible_shift_N``."""
    ctx, sets, frames = x.ctx, x.sets, x.foot_frames
    F, m = lam.shape
    w0 = x.local_wrenches(feasible_base(ctx.config), lam)
    soles = [f.sole_polygon_m for f in ctx.foot_profiles]
    ok = np.ones(F, dtype=bool) if valid is None else valid
    proj = project_wrenches(w0[ok], frames.active[ok], frames.n[ok], soles, ctx.mu)
    dw = np.zeros_like(w0)
    dw[ok] = proj.w - w0[ok]  # NaN for a frame the solver could not project: an invalid frame
    shift = np.full(F, np.nan)
    shift[ok] = proj.shift_N
    x.extras["feasible_shift_N"] = shift
    out = lam.copy()
    for s, names in enumerate(sets.unique):
        idx = np.flatnonzero(sets.set_of == s)
        G, foot_of_triplet = ctx.wrench_map(names, m)
        dlam_local = (dw[idx].reshape(idx.size, -1) @ np.linalg.pinv(G).T).reshape(idx.size, m // 3, 3)
        dlam = np.zeros_like(dlam_local)
        for i in np.unique(foot_of_triplet[foot_of_triplet >= 0]):
            t = np.flatnonzero(foot_of_triplet == i)
            dlam[:, t] = dlam_local[:, t] @ np.swapaxes(frames.R[idx, i], 1, 2)  # back to world axes: R dlam
        out[idx] += dlam.reshape(idx.size, m)
    return out


def _force_margins(ctx: ReplayContext, w: np.ndarray, frames: FootFrames) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per force check, the worst margin over the feet in contact ``(F,)`` (NaN: none applies) and that foot."""
    tol = ctx.tolerances
    f = w[:, :, :3]
    per: dict[str, np.ndarray] = {"unilateral": normal_force(f, frames.n)}
    if ctx.mu is not None:
        per["cone"] = friction_margin(f, frames.n, ctx.mu)
    cop = np.full(frames.active.shape, np.nan)
    for i, foot in enumerate(ctx.foot_profiles):
        if foot.has_sole:
            cop[:, i] = cop_margin(w[:, i], foot.sole_polygon_m, tol.min_load_N)
    per["cop"] = cop
    out = {}
    for check, values in per.items():
        v = np.where(frames.active, values, np.nan)
        anyv = np.any(np.isfinite(v), axis=1)
        where = np.argmin(np.where(np.isfinite(v), v, np.inf), axis=1)
        worst = np.where(anyv, np.take_along_axis(np.nan_to_num(v, nan=np.inf), where[:, None], 1)[:, 0], np.nan)
        out[check] = (worst, where)
    return out


def check_batch(ctx: ReplayContext, x: EstimatorInputs, forces: dict[str, np.ndarray],
                tau_id: np.ndarray) -> Feasibility:
    """The feasibility of one batch: the force checks of :func:`checked_sources` (their ``lambda`` in
    ``forces``: ``(F, m)``, NaN rows invalid) and the torque and velocity limits."""
    tol: FeasibilityTolerances = ctx.tolerances
    margins: dict[tuple[str, str], np.ndarray] = {}
    where: dict[tuple[str, str], np.ndarray] = {}
    violated: dict[str, np.ndarray] = {}
    limits = {"unilateral": tol.force_N, "cone": tol.force_N, "cop": tol.cop_m}
    for src, lam in forces.items():
        w = x.local_wrenches(src, lam)
        valid = np.all(np.isfinite(lam), axis=1)
        for check, (worst, foot) in _force_margins(ctx, w, x.foot_frames).items():
            worst = np.where(valid, worst, np.nan)
            margins[(check, src)], where[(check, src)] = worst, foot
            violated[f"{check}:{src}"] = worst < -limits[check]
    b = x.batch
    tau = b.tau if b.tau is not None else tau_id
    prof = ctx.profile
    t_ratio, t_joint = limit_ratio(tau, prof.effort_limit_Nm)
    v_ratio, v_joint = limit_ratio(b.v[:, 6:], prof.velocity_limit_radps)
    violated["torque"] = t_ratio > 1.0 + tol.limit_ratio
    violated["velocity"] = v_ratio > 1.0 + tol.limit_ratio
    return Feasibility(margins, where, t_ratio, t_joint, v_ratio, v_joint, violated)


def check_values(ctx: ReplayContext, f: Feasibility, key: str) -> tuple[np.ndarray, np.ndarray, Sequence[str], bool]:
    """Of check ``key`` (``"<check>:<source>"``, ``"torque"``, ``"velocity"``): its values ``(F,)``, the index of the
    foot or joint of each, their names, and whether a larger value is worse (limit ratios) or a smaller (margins)."""
    if key in LIMIT_CHECKS:
        ratio, joint = (f.torque_ratio, f.torque_joint) if key == "torque" else (f.velocity_ratio, f.velocity_joint)
        return ratio, joint, ctx.profile.joint_names, True
    check, src = key.split(":", 1)
    return f.margins[(check, src)], f.where[(check, src)], ctx.feet, False


def _worse_than(run: np.ndarray, worst: float, larger: bool) -> int | None:
    """The first index of ``run``'s worst value if it is strictly worse than ``worst`` (larger when ``larger``,
    else smaller), else None: what updating the worst frame by frame gives (a NaN is never worse, nor is anything
    than a NaN)."""
    if not run.size or np.isnan(run).all():
        return None
    i = int(np.nanargmax(run) if larger else np.nanargmin(run))
    return i if (run[i] > worst if larger else run[i] < worst) else None


@dataclass
class _Open:
    start_ns: int
    end_ns: int
    frames: int
    worst: float
    where: str


class FeasibilityEvents(EventArrays):
    """The violation episodes of a replay, in start order, kept as arrays (start, end, frames, worst, which check
    and where, 40 B an episode); a :data:`FeasibilityEvent` (``(start_ns, "infeasible:<check>", detail)``) is
    built only when one is read."""

    __slots__ = ("end_ns", "frames", "key", "keys", "names", "start_ns", "where", "worst")

    def __init__(self, start_ns: np.ndarray, end_ns: np.ndarray, frames: np.ndarray, worst: np.ndarray,
                 key: np.ndarray, where: np.ndarray, keys: Sequence[str], names: Sequence[str]) -> None:
        self.start_ns, self.end_ns, self.frames, self.worst = start_ns, end_ns, frames, worst
        self.key, self.where, self.keys, self.names = key, where, keys, names

    def __len__(self) -> int:
        return int(self.start_ns.shape[0])

    def _select(self, s: slice) -> FeasibilityEvents:
        return FeasibilityEvents(self.start_ns[s], self.end_ns[s], self.frames[s], self.worst[s], self.key[s],
                                 self.where[s], self.keys, self.names)

    def _event(self, i: int) -> FeasibilityEvent:
        check, _, src = self.keys[int(self.key[i])].partition(":")
        detail: dict[str, Any] = {"end_t_ns": int(self.end_ns[i]), "frames": int(self.frames[i]),
                                  "worst": float(self.worst[i])}
        detail["joint" if check in LIMIT_CHECKS else "foot"] = self.names[int(self.where[i])]
        if src:
            detail["source"] = src
        return int(self.start_ns[i]), f"infeasible:{check}", detail


class FeasibilityEpisodes:
    """One event per violation episode (consecutive violating frames of one check), across batches; the closed
    ones kept as typed arrays (:class:`FeasibilityEvents`), not as a dict each."""

    def __init__(self, ctx: ReplayContext) -> None:
        self.ctx = ctx
        self.open: dict[str, _Open] = {}
        self.frames: dict[str, int] = {}
        self._columns: dict[str, array[Any]] = {name: array(code) for name, code in
                         (("start_ns", "q"), ("end_ns", "q"), ("frames", "q"), ("worst", "d"), ("key", "q"),
                          ("where", "q"))}
        self._keys: dict[str, int] = {}
        self._names: dict[str, int] = {}

    def add(self, t_ns: np.ndarray, f: Feasibility) -> None:
        """The batch's violations: per check, its runs of violating frames (no loop over frames), each extending
        the episode open since the batch before or opening one; a run that ends inside the batch closes it."""
        for key, bad in f.violated.items():
            bad = np.asarray(bad, dtype=bool)
            self.frames[key] = self.frames.get(key, 0) + int(bad.sum())
            if not bad.any() and key not in self.open:
                continue
            values, index, names, larger = check_values(self.ctx, f, key)
            F = len(t_ns)
            if F and not bad[0] and key in self.open:
                self._close(key)
            edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
            for s, e in zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True):
                ep = self.open.get(key)
                if ep is None:  # a new episode: the run's first frame is its worst so far
                    ep = self.open[key] = _Open(int(t_ns[s]), int(t_ns[s]), 1, float(values[s]), names[int(index[s])])
                    s0 = s + 1
                else:
                    s0 = s
                ep.end_ns, ep.frames = int(t_ns[e - 1]), ep.frames + (e - s0)
                best = _worse_than(values[s0:e], ep.worst, larger)
                if best is not None:
                    ep.worst, ep.where = float(values[s0 + best]), names[int(index[s0 + best])]
                if e < F:
                    self._close(key)

    def _close(self, key: str) -> None:
        ep = self.open.pop(key)
        c = self._columns
        c["start_ns"].append(ep.start_ns)
        c["end_ns"].append(ep.end_ns)
        c["frames"].append(ep.frames)
        c["worst"].append(ep.worst)
        c["key"].append(self._keys.setdefault(key, len(self._keys)))
        c["where"].append(self._names.setdefault(ep.where, len(self._names)))

    def finish(self) -> FeasibilityEvents:
        """Closes the open episodes; every episode, in start order."""
        for key in list(self.open):
            self._close(key)
        cols = {name: np.array(values) for name, values in self._columns.items()}  # int64 ("q"), float64 ("d")
        order = np.argsort(cols["start_ns"], kind="stable")
        return FeasibilityEvents(cols["start_ns"][order], cols["end_ns"][order], cols["frames"][order],
                                 cols["worst"][order], cols["key"][order], cols["where"][order], list(self._keys),
                                 list(self._names))
