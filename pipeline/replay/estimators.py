"""Contact-force sources of a replay: each a batched function of one replayed batch, registered by name.

The math lives in :mod:`pipeline.dynamics.estimators` (equations, assumptions, failure modes); this module
wires it to a replayed batch. Names (``--force-estimator NAME``, the summary's keys) use hyphens; the table's
columns use :func:`~.columns.source_token` (``eq17-diff`` -> ``f_eq17_diff_<foot>_<axis>_N``).

- ``pred``: eq 17 with ``qdd_des`` and the logged feedforward (``tau_id`` for a PD-only log): what the controller
  believed; on a robot's log (no controller) eq 17 with the estimated acceleration ``FrameBatch.qdd`` and the
  eq-15 torque ``tau_id``: the forces the model needs for the measured motion; always computed;
- ``eq17-diff``: eq 17 with the forward difference of the logged velocities and the applied torque (the paper's);
- ``eq17-smooth``: eq 17 with ``qdd`` from the zero-phase smoothing differentiator (``force_cutoff_hz``); on a
  robot's log the state estimate's own zero-phase accelerations ``FrameBatch.qdd`` (its ``--cutoff-hz``);
- ``momentum``: the generalized-momentum balance over the same window, projected by eq 17 (the default);
- ``eq6``: the constrained dynamics under the applied torque (rigid, non-slipping contacts);
- ``feasible``: another estimator's forces projected onto the friction cones and sole polygons (the first other
  estimator selected, else ``momentum``).

Each returns ``(lambda (F, m), valid (F,) or None)``; the forces of invalid frames become NaN. A source whose
inputs the log lacks (``needs``: no measured torque, no controller) is left out of the table, and its summary
error is None. Adding one is a function and one :func:`register_estimator` line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..dynamics.baselines import constrained_contact_forces
from ..dynamics.decomposition import InverseDynamicsResult
from ..dynamics.estimators import (
    forward_difference_acceleration,
    generalized_contact_force,
    momentum_residual,
    project_contact_forces,
    smoothed_acceleration,
)
from ..dynamics.grouped import ContactFactorization
from ..dynamics.svd import ContactDecomposition
from ..io.source import FrameBatch
from ..robot.model import FrameDynamics
from ..state.differentiate import SmoothingDifferentiator
from .config import ReplayConfig
from .window import BatchWindow, ContextSpan

if TYPE_CHECKING:
    from .context import ReplayContext
    from .feasibility import FootFrames
    from .steps import ContactSets

__all__ = ["ESTIMATORS", "FEASIBLE", "PREDICTED", "Estimate", "Estimator", "EstimatorInputs", "available",
           "context_spans", "feasible_base", "register_estimator", "selected_sources"]

PREDICTED = "pred"
FEASIBLE = "feasible"

#: ``(lambda (F, m), valid (F,) bool or None: every frame)``; the forces of invalid frames become NaN.
Estimate = tuple[np.ndarray, np.ndarray | None]


@dataclass
class EstimatorInputs:
    """What an estimator may use: the batch with its context, its model quantities, eq 15-17, and the other
    sources' results (:meth:`lam`, computed once each)."""

    ctx: ReplayContext
    window: BatchWindow
    fd: FrameDynamics  # M, h, J_C (padded to the largest contact set), Jdot_C v of the batch's frames
    res: InverseDynamicsResult  # eq 15/16 with qdd_des
    dec: ContactDecomposition | ContactFactorization  # the decomposition of J_C res used
    sets: ContactSets  # the contact set of each frame
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # (F,) by-products of sources (feasible_shift_N)
    _done: dict[str, Estimate] = field(default_factory=dict)
    _frames: FootFrames | None = None
    _wrenches: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def batch(self) -> FrameBatch:
        return self.window.batch

    @property
    def foot_frames(self) -> FootFrames:
        """Each foot's frame rotation, ground normal and contact flag per frame (computed on first use)."""
        if self._frames is None:
            from .feasibility import foot_frames

            self._frames = foot_frames(self.ctx, self.batch, self.sets)
        return self._frames

    @property
    def config(self) -> ReplayConfig:
        return self.ctx.config

    def local_wrenches(self, name: str, lam: np.ndarray) -> np.ndarray:
        """``(F, k, 6)`` each foot's local wrench from source ``name``'s ``lam (F, m)`` (computed once per source)."""
        if name not in self._wrenches:
            from .feasibility import local_wrenches

            self._wrenches[name] = local_wrenches(self.ctx, self.sets, self.foot_frames, lam)
        return self._wrenches[name]

    def estimate(self, name: str) -> Estimate:
        """The estimate of source ``name`` (computed on first use)."""
        if name not in self._done:
            self._done[name] = ESTIMATORS[name].fn(self)
        return self._done[name]

    def forces_from(self, r: np.ndarray) -> Estimate:
        """eq 17 of a generalized contact force ``r (F, nv)`` (NaN rows: invalid frames)."""
        ok = np.all(np.isfinite(r), axis=1)
        lam = np.full((r.shape[0], self.fd.J_c.shape[1]), np.nan)
        if np.any(ok):
            lam[ok] = project_contact_forces(self.dec, np.where(ok[:, None], r, 0.0))[ok]
        return lam, ok


@dataclass(frozen=True)
class Estimator:
    """A registered force source: ``fn``, the batch fields it needs, and the context it needs on each side."""

    name: str
    fn: Callable[[EstimatorInputs], Estimate]
    needs: tuple[str, ...] = ("tau",)
    context: Callable[[ReplayConfig], tuple[ContextSpan, ContextSpan]] = lambda c: (ContextSpan(), ContextSpan())


ESTIMATORS: dict[str, Estimator] = {}


def register_estimator(name: str, needs: tuple[str, ...] = ("tau",),
                       context: Callable[[ReplayConfig], tuple[ContextSpan, ContextSpan]] | None = None
                       ) -> Callable[[Callable[[EstimatorInputs], Estimate]], Callable[[EstimatorInputs], Estimate]]:
    """Register ``fn`` as the force source ``name`` (a decorator)."""

    def add(fn: Callable[[EstimatorInputs], Estimate]) -> Callable[[EstimatorInputs], Estimate]:
        ESTIMATORS[name] = Estimator(name, fn, needs, context or (lambda c: (ContextSpan(), ContextSpan())))
        return fn

    return add


def _smoother(config: ReplayConfig) -> SmoothingDifferentiator:
    return SmoothingDifferentiator(config.force_cutoff_hz)


def _window_context(config: ReplayConfig) -> tuple[ContextSpan, ContextSpan]:
    side = ContextSpan(seconds=_smoother(config).half_width_s)
    return side, side


def feasible_base(config: ReplayConfig) -> str:
    """The estimator ``feasible`` projects: the first other one selected, else ``momentum``."""
    return next((n for n in config.force_estimators if n != FEASIBLE), "momentum")


def selected_sources(config: ReplayConfig) -> tuple[str, ...]:
    """The sources a replay computes, in order: ``pred`` then the selected estimators."""
    return (PREDICTED, *(n for n in config.force_estimators if n != PREDICTED))


def available(name: str, batch: FrameBatch, config: ReplayConfig) -> bool:
    """Whether the log has what source ``name`` needs (a robot's log may lack torques or a controller)."""
    if name == FEASIBLE:
        name = feasible_base(config)
    return all(getattr(batch, f) is not None for f in ESTIMATORS[name].needs)


def context_spans(config: ReplayConfig) -> tuple[ContextSpan, ContextSpan]:
    """The context before and after each batch that the selected sources need."""
    before, after = ContextSpan(), ContextSpan()
    names = list(selected_sources(config))
    if FEASIBLE in names:
        names.append(feasible_base(config))
    for name in names:
        b, a = ESTIMATORS[name].context(config)
        before, after = before.union(b), after.union(a)
    return before, after


@register_estimator(PREDICTED, needs=())
def predicted(x: EstimatorInputs) -> Estimate:
    b = x.batch
    qdd = b.qdd_des if b.qdd_des is not None else b.qdd
    assert qdd is not None  # replay_batch refuses frames with neither
    tau = b.tau_ff if x.ctx.log.has_feedforward and b.tau_ff is not None else x.res.tau
    return project_contact_forces(x.dec, generalized_contact_force(x.fd.M, x.fd.h, qdd, tau)), None


def _eq17_with(x: EstimatorInputs, qdd: np.ndarray) -> Estimate:
    """eq 17 with a measured ``qdd (F, nv)`` (NaN rows: not measured) and the applied torque."""
    assert x.batch.tau is not None
    r = generalized_contact_force(x.fd.M, x.fd.h, np.nan_to_num(qdd), x.batch.tau)
    r[~np.all(np.isfinite(qdd), axis=1)] = np.nan
    return x.forces_from(r)


@register_estimator("eq17-diff", context=lambda c: (ContextSpan(), ContextSpan(frames=1)))
def eq17_diff(x: EstimatorInputs) -> Estimate:
    w = x.window
    return _eq17_with(x, forward_difference_acceleration(w.frames.t_ns, w.frames.v, w.at))


@register_estimator("eq17-smooth", context=_window_context)
def eq17_smooth(x: EstimatorInputs) -> Estimate:
    if x.batch.qdd is not None:  # a robot's log: its state estimate is already the zero-phase smoothed motion
        return _eq17_with(x, x.batch.qdd)
    w = x.window
    return _eq17_with(x, smoothed_acceleration(w.frames.t_ns, w.frames.v, _smoother(x.config), w.at))


@register_estimator("momentum", context=_window_context)
def momentum(x: EstimatorInputs) -> Estimate:
    w = x.window
    fr = w.frames
    assert fr.tau is not None
    M, h = _window_dynamics(x)
    Cv, CTv = x.ctx.model.coriolis_products(fr.q, fr.v)
    p = (M @ fr.v[:, :, None])[:, :, 0]
    r = momentum_residual(fr.t_ns, p, fr.tau, h - Cv, CTv, _smoother(x.config), w.at)
    return x.forces_from(r)


def _window_dynamics(x: EstimatorInputs) -> tuple[np.ndarray, np.ndarray]:
    """``M (N, nv, nv)`` and ``h (N, nv)`` over the window's frames: the batch's from its dynamics, the
    context's computed here."""
    w = x.window
    fr = w.frames
    nv = x.fd.M.shape[-1]
    M, h = np.empty((fr.n_frames, nv, nv)), np.empty((fr.n_frames, nv))
    sl = slice(w.start, w.start + w.batch.n_frames)
    M[sl], h[sl] = x.fd.M, x.fd.h
    ctx_idx = np.r_[0:w.start, w.start + w.batch.n_frames:fr.n_frames]
    if ctx_idx.size:
        fd = x.ctx.model.batch_dynamics(fr.q[ctx_idx], fr.v[ctx_idx], [])
        M[ctx_idx], h[ctx_idx] = fd.M, fd.h
    return M, h


@register_estimator("eq6")
def eq6(x: EstimatorInputs) -> Estimate:
    fd = x.fd
    assert x.batch.tau is not None
    return constrained_contact_forces(fd.M, fd.h, fd.J_c, fd.Jdot_v, x.batch.tau, decomposition=x.dec)[0], None


@register_estimator(FEASIBLE, context=lambda c: (ContextSpan(), ContextSpan()))
def feasible(x: EstimatorInputs) -> Estimate:
    from .feasibility import project_estimate

    lam, valid = x.estimate(feasible_base(x.config))
    out = project_estimate(x, lam, valid)
    ok = np.all(np.isfinite(out), axis=1)
    return out, ok if valid is None else (ok & valid)
