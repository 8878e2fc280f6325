"""Floating-base inverse dynamics by orthogonal decomposition (Mistry, Buchli & Schaal, ICRA 2010).

Plain functions on arrays, batched over any leading axes ``...`` (frames), with no Python loop over
frames. Pinocchio's ordering: the first 6 velocity coordinates are the base, so ``S = [0  I_n]``.

The dynamics ``M qdd + h = S^T tau + J_C^T lambda`` with ``J_C qdd + Jdot_C v = 0`` are split by an
orthogonal ``Q`` whose first ``k`` columns span the range of ``J_C^T`` (``k = rank J_C``):

- ``J_C^T = Q [R; 0]`` (QR when the rows of ``J_C`` are independent), ``S_c = [I_k 0]``,
  ``S_u = [0 I_{nv-k}]``;
- the last ``nv - k`` equations, ``S_u Q^T (M qdd + h) = S_u Q^T S^T tau``, do not contain the
  contact forces;
- **eq 15**: ``tau = (S_u Q^T S^T)^+ S_u Q^T (M qdd_d + h)``, and the projector
  ``P = (S_u Q^T S^T)^+ S_u Q^T`` (shape ``(n, nv)``) so that ``tau = P (M qdd_d + h)``;
- **eq 16**: a weighted pseudoinverse in place of ``^+`` to distribute torque among redundant joints;
- **eq 17**: ``lambda = R^-1 S_c Q^T (M qdd_d + h - S^T tau)``.

``Q`` itself is not unique (column signs, and any rotation of the null-space block); ``P``, ``tau``
and ``lambda`` are. :func:`inverse_dynamics` builds ``Q`` from the SVD of ``J_C`` (which is also
the rank-revealing step, so dependent rows and zero rows are handled); :func:`canonical_qr` gives
the paper's QR with ``diag(R) > 0`` and :func:`householder_qr` the raw LAPACK one, for continuity
checks. All give the same ``P``.

**Weights (eq 16).** As printed, ``A# = W^-1 A^T (A W^-1 A^T)^-1`` minimises ``tau^T W tau``, so a
*small* entry of ``W`` makes a joint *cheap* and it takes *more* torque. The paper's experiment sets
1e-5 on the left knee to *spare* it (3x less knee torque), i.e. its weights sit where ``W^-1`` is.
This module follows the experiment: ``weights = w`` means ``tau`` minimises ``sum_i tau_i^2 / w_i``
(``W^-1 = diag(w)``), so a small weight gives that joint a small torque. It is computed as
``tau = D (A D)^+ b`` with ``D = diag(sqrt(w))``, which equals ``diag(w) A^T (A diag(w) A^T)^-1 b``
when ``A`` has full row rank and is the weighted least-squares solution otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from . import kernels
from .grouped import (
    _NORMAL_SIGMA_MIN,
    ContactFactorization,
    _factorization_forces,
    _group_projector,
    factorize_contacts,
    frame_basis,
)
from .svd import (
    DEFAULT_RANK_RTOL,
    ContactDecomposition,
    _as_float,
    _check_J,
    _sqrt_weights,
    projector,
    svd_contact_forces,
)

__all__ = ["InverseDynamicsResult", "contact_forces", "inverse_dynamics"]


@dataclass(frozen=True)
class InverseDynamicsResult:
    """Result of :func:`inverse_dynamics`, batched over the leading axes ``...``.

    Units: torques N m (N for prismatic joints), forces N (wrench moments N m).
    """

    tau: np.ndarray  # (..., n) eq 15/16 joint torques
    contact_forces: np.ndarray  # (..., m) eq 17, minimum-norm lambda for dependent rows
    generalized_contact_force: np.ndarray  # (..., nv) J_C^T lambda (unique)
    P: np.ndarray  # (..., n, nv) projector with tau = P (M qdd + h)
    n_rows: np.ndarray  # (...,) int, non-zero constraint rows given
    rank: np.ndarray  # (...,) int, rank of J_C used (k)
    rank_A: np.ndarray  # (...,) int, rank of A = S_u Q^T S^T
    cond_A: np.ndarray  # (...,) condition number of A over its min(nv-k, n) singular values
    residual: np.ndarray  # (...,) || S_u Q^T (M qdd + h - S^T tau) ||
    underactuated: np.ndarray  # (...,) bool: rank_A < nv - k, tau is a least-squares solution
    decomposition: ContactFactorization | None = None  # the decomposition used (batched calls), for reuse



def contact_forces(
    dec: ContactDecomposition | ContactFactorization, generalized_force: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """eq 17 on a decomposition: the minimum-norm ``lambda`` with ``J_C^T lambda = Q_c Q_c^T r``.

    ``generalized_force`` ``r = M qdd + h - S^T tau``, ``(..., nv)``. Returns
    ``(lambda (..., m), J_C^T lambda (..., nv))``. With independent rows this is exactly
    ``R^-1 S_c Q^T r``.
    """
    r = np.asarray(generalized_force, dtype=float)
    if isinstance(dec, ContactFactorization):
        lam, fc = _factorization_forces(dec, r.reshape(int(np.prod(dec.lead)), dec.nv))
        return lam.reshape(*r.shape[:-1], dec.m), fc.reshape(r.shape)
    return svd_contact_forces(dec, r)


# ---------------------------------------------------------------------------- one frame
def frame_subspaces(J: np.ndarray, rtol: float) -> tuple[int, np.ndarray, np.ndarray, bool]:
    """One ``J_C (m, nv)``'s ``(k, Q^T, L, certified)``: ``Q^T``'s first ``k`` rows span range(``J_C^T``), and
    ``lambda = L (S_c Q^T r)`` is the minimum-norm force of ``J_C^T lambda = Q_c Q_c^T r``. From the certified
    compiled QR (:func:`.grouped.frame_basis`, ``certified``), else from the SVD ``J_C = U diag(s) V^T`` (``Q = V``,
    ``L = U_k diag(1 / s_k)``)."""
    m, nv = J.shape
    fb = frame_basis(J, rtol)
    if fb is not None:
        return fb.k, fb.QT, fb.L, True
    if not m:
        return 0, np.eye(nv), np.zeros((0, 0)), False
    U, s, Vt = np.linalg.svd(J, full_matrices=True)
    k = int(np.count_nonzero(s > rtol * s[0])) if s[0] > 0 else 0
    return k, Vt, U[:, :k] / s[:k], False


def _inverse_dynamics_one(
    M: np.ndarray, h: np.ndarray, J: np.ndarray, qdd: np.ndarray, sw: np.ndarray | None, rtol: float
) -> InverseDynamicsResult:
    """The same algorithm as the batched path for a single frame, with exact sizes (no masks).

    A controller calls this every 2 ms: fewer numpy calls than the masked batch code matter here. ``J_C`` is
    decomposed by the certified compiled QR where it can be (:func:`frame_subspaces`), and the unweighted projector
    comes from the normal equations where they are well conditioned (as in the grouped path).
    """
    nv = M.shape[0]
    n = nv - 6
    n_rows = int(np.count_nonzero((J != 0.0).any(axis=1)))
    k, Vt, L, certified = frame_subspaces(J, rtol)
    b = M @ qdd + h
    Vu = Vt[k:]  # S_u Q^T, (nv - k, nv)
    r_u = nv - k
    P = None
    if r_u and certified and sw is None and r_u <= n:
        mu, Pn = kernels.null_projector(Vu.T[None])  # the singular values of A are sqrt(1 - mu^2) and 1
        sig = np.sqrt(np.maximum((1.0 - mu[0]) * (1.0 + mu[0]), 0.0))[::-1]
        if sig[-1] >= _NORMAL_SIGMA_MIN:
            P = Pn[0]
            sa = np.concatenate([np.ones(r_u - sig.size), sig])
    if r_u and P is None:
        Aw = Vu[:, 6:] if sw is None else Vu[:, 6:] * sw  # A = S_u Q^T S^T (weighted), (nv - k, n)
        Ua, sa, Vta = np.linalg.svd(Aw, full_matrices=False)
        keep = sa > rtol * max(float(sa[0]), np.finfo(float).tiny)
        Awp = (Vta[keep].T / sa[keep]) @ Ua[:, keep].T  # (n, nv - k)
        if sw is not None:
            Awp = Awp * sw[:, None]
        P = Awp @ Vu
    if r_u:
        assert P is not None
        rank_A = int(np.count_nonzero(sa > rtol * max(float(sa[0]), np.finfo(float).tiny)))
        r_exp = min(r_u, n)
        s_lo = float(sa[r_exp - 1])
        cond = float(sa[0]) / s_lo if (rank_A >= r_exp and s_lo > 0) else np.inf
    else:
        P, rank_A, cond = np.zeros((n, nv)), 0, np.inf
    tau = P @ b
    r = b.copy()
    r[6:] -= tau
    c = Vt[:k] @ r
    lam = L @ c
    fc = Vt[:k].T @ c
    ru = Vu @ r
    residual = math.sqrt(ru.dot(ru))  # np.linalg.norm's own formula for a vector, without its overhead
    return InverseDynamicsResult(
        tau=tau,
        contact_forces=lam,
        generalized_contact_force=fc,
        P=P,
        n_rows=np.asarray(n_rows),
        rank=np.asarray(k),
        rank_A=np.asarray(rank_A),
        cond_A=np.asarray(cond),
        residual=np.asarray(residual),
        underactuated=np.asarray(rank_A < r_u),
    )


# ---------------------------------------------------------------------------- the entry point
def inverse_dynamics(
    M: np.ndarray,
    h: np.ndarray,
    J_c: np.ndarray,
    qdd_des: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    rtol: float = DEFAULT_RANK_RTOL,
    check_finite: bool = True,
) -> InverseDynamicsResult:
    """Floating-base inverse dynamics by orthogonal decomposition (eq 15-17), batched.

    Args:
        M: ``(..., nv, nv)`` joint-space inertia matrix.
        h: ``(..., nv)`` Coriolis, centrifugal and gravity forces.
        J_c: ``(..., m, nv)`` stacked contact Jacobian; dependent rows (two flat feet as 8 point
            contacts: 24 rows, rank 12) and zero rows (padding) are removed by the rank-revealing
            step; ``m = 0`` (flight) is allowed.
        qdd_des: ``(..., nv)`` desired accelerations (consistent with the contacts:
            ``J_C qdd + Jdot_C v = 0``, else the torque realises its constraint-consistent part).
        weights: ``(n,)`` or ``(..., n)`` positive joint weights, ``None`` = identity. A small
            weight gives a small torque: ``tau`` minimises ``sum tau_i^2 / w_i`` (see module
            docstring on why this is the experiment's reading of eq 16).
        rtol: relative singular-value threshold for the ranks of ``J_c`` and ``S_u Q^T S^T``.
        check_finite: raise :class:`InputError` on NaN/Inf input.

    Returns:
        :class:`InverseDynamicsResult` with ``tau (..., n)``, ``contact_forces (..., m)`` and the
        per-frame diagnostics. When ``S_u Q^T S^T`` cannot satisfy all unconstrained equations
        (flight; two point feet) ``tau`` is the (weighted) least-squares solution and
        ``underactuated`` is True.
    """
    M = _as_float("M", M, check_finite)
    h = _as_float("h", h, check_finite)
    J = _as_float("J_c", J_c, check_finite)
    qdd = _as_float("qdd_des", qdd_des, check_finite)
    if M.ndim < 2 or M.shape[-1] != M.shape[-2]:
        raise InputError(f"M must have shape (..., nv, nv); got {M.shape}")
    nv = M.shape[-1]
    lead = M.shape[:-2]
    _check_J(J, nv)
    if h.shape != (*lead, nv):
        raise InputError(f"h has shape {h.shape}, expected {(*lead, nv)} to match M {M.shape}")
    if qdd.shape != (*lead, nv):
        raise InputError(f"qdd_des has shape {qdd.shape}, expected {(*lead, nv)} to match M {M.shape}")
    if J.shape[:-2] != lead:
        raise InputError(f"J_c has leading shape {J.shape[:-2]}, expected {lead} to match M {M.shape}")
    n = nv - 6
    if weights is not None:
        w = _as_float("weights", weights, check_finite)
        sw = _sqrt_weights(w, n, check_finite)
        if M.ndim == 2 and w.shape == (n,):  # one frame (a controller's call): the checked sqrt as is
            return _inverse_dynamics_one(M, h, J, qdd, sw, rtol)
        weights = np.broadcast_to(w, (*lead, n))

    if M.ndim == 2:
        return _inverse_dynamics_one(M, h, J, qdd, None if weights is None else np.sqrt(weights), rtol)
    return _inverse_dynamics_batched(M, h, J, qdd, weights, rtol)


def _inverse_dynamics_batched(
    M: np.ndarray, h: np.ndarray, J: np.ndarray, qdd: np.ndarray, weights: np.ndarray | None, rtol: float
) -> InverseDynamicsResult:
    """eq 15-17 over the leading axes: the grouped fast path where certified, the SVD path elsewhere."""
    nv = M.shape[-1]
    n, lead = nv - 6, M.shape[:-2]
    fac = factorize_contacts(J, rtol)
    F = int(np.prod(lead))
    m = J.shape[-2]
    Mf, hf, qf = M.reshape(F, nv, nv), h.reshape(F, nv), qdd.reshape(F, nv)
    sw = None if weights is None else np.sqrt(np.asarray(weights, dtype=float)).reshape(F, n)
    P = np.empty((F, n, nv))
    rank_A = np.empty(F, dtype=int)
    cond_A = np.empty(F)
    for g in fac.groups:
        P[g.idx], rank_A[g.idx], cond_A[g.idx] = _group_projector(g, None if sw is None else sw[g.idx], rtol)
    rest = fac.rest
    if rest.size:
        w_rest = None if weights is None else np.asarray(weights).reshape(F, n)[rest]
        P[rest], rank_A[rest], cond_A[rest] = projector(fac.rest_dec.Q, fac.rest_dec.rank, w_rest, rtol)
    b = (Mf @ qf[:, :, None])[:, :, 0] + hf  # M qdd + h
    tau = (P @ b[:, :, None])[:, :, 0]
    r = b.copy()
    r[:, 6:] -= tau  # M qdd + h - S^T tau
    lam, fc = _factorization_forces(fac, r)
    residual = np.empty(F)
    for g in fac.groups:
        residual[g.idx] = np.linalg.norm((np.swapaxes(g.N, -1, -2) @ r[g.idx][:, :, None])[:, :, 0], axis=-1)
    if rest.size:
        dec = fac.rest_dec
        unc = np.arange(nv) >= dec.rank[:, None]
        QTr = (np.swapaxes(dec.Q, -1, -2) @ r[rest][:, :, None])[:, :, 0]
        residual[rest] = np.linalg.norm(np.where(unc, QTr, 0.0), axis=-1)
    underactuated = rank_A < (nv - fac.rank)
    return InverseDynamicsResult(
        tau=tau.reshape(*lead, n),
        contact_forces=lam.reshape(*lead, m),
        generalized_contact_force=fc.reshape(*lead, nv),
        P=P.reshape(*lead, n, nv),
        n_rows=fac.n_rows.reshape(lead),
        rank=fac.rank.reshape(lead),
        rank_A=rank_A.reshape(lead),
        cond_A=cond_A.reshape(lead),
        residual=residual.reshape(lead),
        underactuated=underactuated.reshape(lead),
        decomposition=fac,
    )
