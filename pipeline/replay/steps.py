"""The replay of one batch of frames as small named steps (``F`` frames, batched linear algebra throughout)::

    contact_sets -> dynamics (Pinocchio) -> eq 15/16 -> force sources (pred, the selected estimators)
      -> per-foot forces (and their error against truth) -> feasibility -> consistency, numerics -> continuity

A batch comes with its context (:class:`~.window.BatchWindow`: the frames before and after it that the
estimators' filters need), so a streamed replay computes what one batch of the whole log would.

:func:`replay_batch` chains them into a :class:`~.result.FrameResult`. Only Pinocchio's model evaluation loops
over frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..dynamics.checks import constraint_consistency
from ..dynamics.decomposition import InverseDynamicsResult, inverse_dynamics
from ..dynamics.grouped import ContactFactorization, contact_singular_values
from ..dynamics.svd import contact_decomposition
from ..errors import InputError
from ..io.source import FrameBatch
from .columns import TRUTH
from .context import ReplayContext
from .continuity import Continuity
from .estimators import EstimatorInputs, available, selected_sources
from .feasibility import check_batch, checked_sources
from .result import FrameResult, JumpEvents, Jumps
from .window import BatchWindow

__all__ = ["ContactSets", "contact_sets", "replay_batch", "torque_residuals"]


@dataclass(frozen=True)
class ContactSets:
    """The contact set of each frame: ``active (F, c)`` flags over ``names``; one tuple per distinct set
    (``unique``), shared by its frames (``set_of (F,)``)."""

    active: np.ndarray
    unique: list[tuple[str, ...]]
    set_of: np.ndarray

    @property
    def per_frame(self) -> list[tuple[str, ...]]:
        return [self.unique[i] for i in self.set_of]


def contact_sets(ctx: ReplayContext, batch: FrameBatch) -> ContactSets:
    """The controller's contact belief, or a robot log's detected contacts (``contacts="log"``), or the truth points
    pressing harder than the threshold (``contacts="truth"``)."""
    cfg = ctx.config
    if cfg.contacts == "log":
        assert batch.contact_active is not None
        active, names = batch.contact_active, np.array(ctx.log.contact_names, dtype=object)
    else:
        assert batch.truth_in_contact is not None and batch.truth_force is not None
        active = batch.truth_in_contact & (np.nan_to_num(batch.truth_force[:, :, 2]) > cfg.truth_contact_threshold_N)
        names = np.array(ctx.log.truth_point_names, dtype=object)
    if active.shape[1]:
        uniq, set_of = np.unique(active, axis=0, return_inverse=True)
        set_of = set_of.reshape(-1)
    else:
        uniq, set_of = active[:1], np.zeros(batch.n_frames, dtype=int)
    return ContactSets(active, [tuple(names[row]) for row in uniq], set_of)


def torque_residuals(tau: np.ndarray, res: InverseDynamicsResult) -> tuple[np.ndarray, np.ndarray]:
    """``(tau - tau_id, tau - tau*)``, ``(F, n)`` each (N m): the measured torque ``tau`` against eq 15's, and
    against the closest torque consistent with the dynamics.

    With ``A = S_u Q^T S^T`` and ``b_u = S_u Q^T (M qdd + h)``, every torque with ``A tau = b_u`` produces the
    motion with some contact force; eq 15 returns the least-norm one, ``tau_id = A^+ b_u``. Where ``A`` has a
    null space (two feet or more down: the internal force between them is free), the applied torque differs from
    ``tau_id`` by a null-space part ``(I - A^+ A) tau`` that only changes that internal force: no model error.
    The closest consistent torque is ``tau* = tau - A^+ (A tau - b_u)``, and the model residual
    ``A^+ (A tau - b_u) = P S^T tau - tau_id`` (``P = A^+ S_u Q^T``, the eq-15 projector; with eq-16 weights
    the closest in the weighted norm) is the part of ``tau`` that only model error, friction, calibration,
    unmodelled external forces or errors of the estimated motion and contacts explain. With one 6-D foot (or
    none) ``A`` has no null space and the two are the same.
    """
    consistent = (res.P[..., :, 6:] @ tau[..., :, None])[..., 0]  # A^+ A tau
    return tau - res.tau, consistent - res.tau


def _cond_J(J_c: np.ndarray, rank: np.ndarray, decomposition: ContactFactorization | None = None) -> np.ndarray:
    """``(F,)`` condition of ``J_C (F, m, nv)`` on its ``rank (F,)`` independent rows, ``s_1 / s_rank`` (1
    without contacts): a nearly singular contact Jacobian (rows almost dependent, forces ill-determined)
    shows as a large value."""
    if J_c.shape[-2] == 0:
        return np.ones(rank.shape)
    s = contact_singular_values(J_c, decomposition)  # (F, min(m, nv)) descending
    s_k = np.take_along_axis(s, np.maximum(rank - 1, 0)[:, None], axis=1)[:, 0]
    return np.where(rank > 0, s[:, 0] / np.where(rank > 0, s_k, 1.0), 1.0)


@dataclass(frozen=True)
class _Sources:
    forces: dict[str, np.ndarray]  # (F, n_feet, 3) per source, truth first
    errors: dict[str, np.ndarray]  # (F,) ||f - f_truth|| per estimator
    lam: dict[str, np.ndarray]  # (F, m) contact forces per estimator, NaN rows invalid
    seconds: dict[str, float]  # wall time per estimator on the batch
    moments: dict[str, np.ndarray]  # (F, n_feet, 3) moments at the 6-D foot frames per estimator


def _per_foot(ctx: ReplayContext, sets: ContactSets, m_max: int, x: EstimatorInputs,
              truth: np.ndarray | None) -> _Sources:
    """Each source's force on each foot ``(F, n_feet, 3)`` (truth first), its error, ``lambda``, time, and the
    moments ``(F, n_feet, 3)`` at the 6-D foot frames (N m, world axes; only for a log whose contacts are foot
    frames)."""
    F = x.batch.n_frames
    agg = np.stack([ctx.aggregation(s, m_max) for s in sets.unique])[sets.set_of]  # (F, 3 n_feet, m_max)
    mom = (np.stack([ctx.moment_aggregation(s, m_max) for s in sets.unique])[sets.set_of]
           if ctx.moment_feet else None)  # (F, 3 n_feet, m_max)
    out = _Sources({} if truth is None else {TRUTH: truth}, {}, {}, {}, {})
    for name in selected_sources(ctx.config):
        if not available(name, x.batch, ctx.config):
            continue
        t0 = time.perf_counter()
        lam, valid = x.estimate(name)
        out.seconds[name] = time.perf_counter() - t0
        if valid is not None:
            lam = np.where(valid[:, None], lam, np.nan)
        per_foot = (agg @ np.nan_to_num(lam)[:, :, None]).reshape(F, -1, 3)
        if valid is not None:
            per_foot[~valid] = np.nan
        out.forces[name], out.lam[name] = per_foot, lam
        if mom is not None:
            m = (mom @ np.nan_to_num(lam)[:, :, None]).reshape(F, -1, 3)
            if valid is not None:
                m[~valid] = np.nan
            out.moments[name] = m
        if truth is not None:
            out.errors[name] = np.linalg.norm((per_foot - truth).reshape(F, -1), axis=1)
    return out


def _truth_per_foot(ctx: ReplayContext, batch: FrameBatch) -> np.ndarray | None:
    """``(F, n_feet, 3)`` ground-truth force on each foot (the sum over its truth points), or None."""
    if not ctx.has_truth or batch.truth_force is None:
        return None
    out = np.zeros((batch.n_frames, len(ctx.feet), 3))
    for i in range(len(ctx.feet)):
        out[:, i] = batch.truth_force[:, ctx.truth_foot == i].sum(axis=1)
    return out


def _numerics(ctx: ReplayContext, batch: FrameBatch, sets: ContactSets, res: InverseDynamicsResult,
              J_c: np.ndarray) -> dict[str, np.ndarray]:
    has_ff = ctx.log.has_feedforward and batch.tau_ff is not None
    err_ff = np.max(np.abs(res.tau - batch.tau_ff), axis=1) if has_ff else None
    return {
        "n_contacts": sets.active.sum(axis=1).astype(np.int64),
        "rows_J": np.asarray(res.n_rows, dtype=np.int64),
        "rank_J": np.asarray(res.rank, dtype=np.int64),
        "rank_A": np.asarray(res.rank_A, dtype=np.int64),
        "cond_J": _cond_J(J_c, np.asarray(res.rank), res.decomposition),
        "cond_A": np.asarray(res.cond_A, dtype=float),
        "underactuated": np.asarray(res.underactuated, dtype=bool),
        "residual_eq15": np.asarray(res.residual, dtype=float),
        "tau_ff_error_Nm": err_ff if err_ff is not None else np.full(batch.n_frames, np.nan),
    }


def replay_batch(ctx: ReplayContext, window: BatchWindow, continuity: Continuity | None) -> FrameResult:
    """Replay one batch (``window``: the batch with the context its estimators need).

    The inverse dynamics takes the log's ``qdd_des`` (a controller's log), else the acceleration estimated from the
    measurements (``batch.qdd``: a robot's log), and the residuals ``tau - tau_id`` and ``tau - tau*``
    (:func:`torque_residuals`) per joint are reported where the log has efforts."""
    batch = window.batch
    qdd = batch.qdd_des if batch.qdd_des is not None else batch.qdd
    if qdd is None:
        raise InputError(f"{ctx.log.source}: the frames have neither desired nor estimated accelerations")
    sets = contact_sets(ctx, batch)
    fd = ctx.model.batch_dynamics(batch.q, batch.v, sets.per_frame)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, ctx.weights)
    dec = res.decomposition if res.decomposition is not None else contact_decomposition(fd.J_c)
    x = EstimatorInputs(ctx, window, fd, res, dec, sets)
    src = _per_foot(ctx, sets, fd.J_c.shape[1], x, _truth_per_foot(ctx, batch))
    feasibility = None
    if ctx.config.feasibility:
        checked = {s: src.lam[s] for s in checked_sources(ctx) if s in src.lam}
        feasibility = check_batch(ctx, x, checked, res.tau)
    jv, acc = constraint_consistency(fd.J_c, fd.Jdot_v, batch.v, qdd)
    residual = model_residual = None
    if batch.qdd_des is None and batch.tau is not None:
        residual, model_residual = torque_residuals(batch.tau, res)
    jumps: Jumps | None = None
    events = JumpEvents.empty()
    if continuity is not None:
        set_hash = [hash(s) for s in sets.unique]
        jumps, events = continuity.step(batch.t_ns, [set_hash[i] for i in sets.set_of], fd.J_c, res, dec)
    return FrameResult(t_ns=batch.t_ns.astype(np.int64), **_numerics(ctx, batch, sets, res, fd.J_c),
                       Jv_norm_mps=jv, constraint_acc_mps2=acc, tau_id_Nm=res.tau, forces_N=src.forces,
                       force_error_N=src.errors, jumps=jumps, jump_events=events, moments_Nm=src.moments,
                       tau_residual_Nm=residual, tau_model_residual_Nm=model_residual, feasibility=feasibility,
                       extras=x.extras, estimator_s=src.seconds)
