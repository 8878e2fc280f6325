"""The certified grouped fast path of the decomposition (batched calls of :func:`.inverse_dynamics`).

Frames with the same non-zero rows of ``J_C`` are factored together by one Householder QR of ``k`` pivoted
columns of ``J_C^T``; every frame is certified to have the SVD's rank and a residual at rounding level, so
``P``, ``tau`` and ``lambda`` agree with the SVD path (:mod:`.svd`) to rounding. Frames without the
certificate take the SVD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from . import kernels
from .svd import DEFAULT_RANK_RTOL, ContactDecomposition, _check_J, contact_decomposition, svd_contact_forces

__all__ = ["ContactFactorization", "FrameBasis", "contact_singular_values", "factorize_contacts", "frame_basis"]


@dataclass(frozen=True)
class _FastGroup:
    """Frames with the same non-zero rows of ``J_C``, factored by one Householder QR of the same ``k``
    well-conditioned (pivoted) columns of ``J_C^T``: ``J_C^T = B C + E``, ``E`` at rounding level."""

    idx: np.ndarray  # (G,) flat frame indices
    rows: np.ndarray  # (m_g,) the non-zero rows of J_C (indices into its m rows)
    sel: np.ndarray  # (k,) the columns of J_C^T[:, rows] factored, ascending
    Q: np.ndarray  # (G, nv, nv) numpy's complete Householder Q of those columns
    C: np.ndarray  # (G, k, m_g) B^T J_C^T on the non-zero rows, B = Q[:, :, :k]
    C_pinv: np.ndarray  # (G, m_g, k) C^+ (C has full row rank k)
    JT: np.ndarray  # (G, nv, m_g) J_C^T on the non-zero rows
    e2: np.ndarray  # (G, m_g) squared norm of each column of E = J_C^T - B C
    R_C: np.ndarray  # (G, k, k) R of C^T = Q_C R_C: the singular values of J_C's range part

    @property
    def k(self) -> int:
        """Rank of ``J_C``."""
        return int(self.sel.size)

    @property
    def B(self) -> np.ndarray:
        """``(G, nv, k)`` orthonormal basis of range(``J_C^T``)."""
        return self.Q[:, :, : self.k]

    @property
    def N(self) -> np.ndarray:
        """``(G, nv, nv - k)`` orthonormal basis of the null space of ``J_C``."""
        return self.Q[:, :, self.k :]

    @property
    def raw(self) -> bool:
        """``Q`` is also numpy's Householder ``Q`` of ``J_C^T`` itself (all rows independent, leading)."""
        return self.k == self.rows.size and bool(np.all(self.rows == np.arange(self.rows.size)))


@dataclass(frozen=True)
class ContactFactorization:
    """The rank-revealing decomposition :func:`inverse_dynamics` uses on a batch, for reuse.

    Frames are grouped by their non-zero rows of ``J_C``. In a group, one representative frame picks
    ``k = rank J_C`` columns of ``J_C^T`` by column pivoting (largest residual first); every frame of
    the group is then factored by one Householder QR of those columns, ``J_C^T = B C + E``: ``B`` spans
    the range of ``J_C^T``, the remaining columns of that QR the null space, and ``lambda = C^+ B^T r``
    is the minimum-norm eq-17 force. A frame keeps this factorization only with a certificate that
    the SVD (:func:`contact_decomposition`) gives the same rank with a factor-2 margin on both sides of
    its threshold (``||E||_F`` bounds the singular values beyond ``k`` from above, ``1 / ||R_C^-1||_F``
    with ``C^T = Q_C R_C`` the ``k``-th from below) and that ``E`` is at rounding level (so ``B`` spans
    the range of ``J_C^T`` to the SVD's accuracy, and ``P``, ``tau`` and ``lambda`` carry its rounding).
    The other frames (near-threshold ranks, poorly conditioned picks, flight, ``k = nv``) are
    decomposed by the SVD (``rest``). Arrays are flat over the leading axes ``lead``.
    """

    lead: tuple[int, ...]
    m: int
    nv: int
    n_rows: np.ndarray  # (F,) int
    rank: np.ndarray  # (F,) int
    groups: tuple[_FastGroup, ...]
    rest: np.ndarray  # (K,) flat indices of the frames decomposed by SVD
    rest_dec: ContactDecomposition  # the SVD of J_C[rest]
    rtol: float  # the rank threshold used


#: ``||E||_F`` of a certified frame is at most this many ulps of ``||J_C||_F`` (measured: 1.5-4 with
#: pivoted columns; a pick of nearly dependent columns gives ~1e4).
_E_ROUNDING = 32.0

#: Smallest singular value of ``A = S_u Q^T S^T`` (largest is 1) for which the projector is formed by
#: the normal equations: their rounding, ``cond(A)^2 eps``, then stays below ``64 eps`` (measured here:
#: smallest singular values 0.3-0.6).
_NORMAL_SIGMA_MIN = 0.125


def _pivot_columns(JT: np.ndarray, k: int) -> np.ndarray:
    """``k`` columns of one ``JT (nv, m)`` by greedy column pivoting (largest residual first), ascending."""
    R = JT.copy()
    picked: list[int] = []
    for _ in range(k):
        norms = np.sum(R * R, axis=0)
        norms[picked] = -1.0
        j = int(np.argmax(norms))
        picked.append(j)
        u = R[:, j] / np.sqrt(norms[j])
        R -= np.outer(u, u @ R)
    return np.array(sorted(picked), dtype=int)


def _fast_group(J: np.ndarray, idx: np.ndarray, rows: np.ndarray, rtol: float) -> _FastGroup | None:
    """Factor frames ``J[idx]`` (all with non-zero rows ``rows``); None if no frame is certified."""
    nv = J.shape[-1]
    mg = rows.size
    Jg = J[idx] if mg == J.shape[-2] else J[idx[:, None], rows[None, :], :]  # (G, m_g, nv)
    JT = np.swapaxes(Jg, -1, -2)  # (G, nv, m_g)
    dec0 = contact_decomposition(Jg[:1], rtol)  # one representative frame picks the columns
    k = int(dec0.rank[0])
    if k == 0 or k >= nv:
        return None
    sel = np.arange(mg) if k == mg else _pivot_columns(JT[0], k)
    # one compiled pass per frame (kernels.group_qr; kernels.reference_group_qr is the numpy reference): numpy's
    # Householder Q of the picked columns, C = B^T J_C^T, E's column norms, C^T = Q_C R_C, R_C^-1 and C^+
    Qf, C, e2, Rc, Rc_inv, C_pinv = kernels.group_qr(Jg, sel)
    singular = ~np.isfinite(np.sum(Rc_inv, axis=(-2, -1)))
    e_f = np.sqrt(np.sum(e2, axis=-1))
    j_f = np.sqrt(np.sum(JT * JT, axis=(-2, -1)))
    with np.errstate(over="ignore"):  # an R_C^-1 beyond 1e154 (a J_C outside the certified range): s_min 0
        s_min = 1.0 / np.sqrt(np.sum(Rc_inv * Rc_inv, axis=(-2, -1)))  # <= s_k(C)
    good = ~singular & _certified(e_f, j_f, s_min, mg, nv, rtol)
    if not np.any(good):
        return None
    if not np.all(good):
        idx, Qf, C, C_pinv, JT, e2, Rc = idx[good], Qf[good], C[good], C_pinv[good], JT[good], e2[good], Rc[good]
    return _FastGroup(idx, rows, sel, Qf, C, C_pinv, JT, e2, Rc)


def _certified(e_f: Any, j_f: Any, s_min: Any, m: int, nv: int, rtol: float) -> Any:
    """The certificate of ``J_C^T = B C + E`` (see :class:`ContactFactorization`): ``E`` at rounding level and the
    SVD's rank with a factor-2 margin on both sides of its threshold (arrays over frames, or one frame's floats)."""
    # range(B) = range(J_C^T - E): at rounding level, B spans range(J_C^T) as accurately as the SVD
    # (angle <= ||E|| / s_k; an ill-conditioned pick shows here as a larger E)
    # the sums of squares behind e_f, j_f and s_min are unscaled: within this range of ||J_C||_F none of the squares
    # that matter under- or overflows (a J_C at 1e-154 would lose its rounding-level residual and pass)
    good = (j_f > _CERTIFIED_NORM[0]) & (j_f < _CERTIFIED_NORM[1])
    good &= e_f <= _E_ROUNDING * _EPS * j_f
    # rank: s_{k+1}(J) <= ||E||_F and s_k(J) >= s_min(C) - ||E||_F, against rtol * s_1(J)
    good &= e_f < 0.5 * rtol * j_f / math.sqrt(min(m, nv))
    good &= s_min - e_f > 2.0 * rtol * j_f
    return good


_EPS = float(np.finfo(float).eps)
_CERTIFIED_NORM = (1e-120, 1e120)


class FrameBasis(NamedTuple):
    """One frame's certified rank-revealing QR of ``J_C (m, nv)`` (:func:`frame_basis`): ``Q^T`` (``nv x nv``, its
    first ``k`` rows span range(``J_C^T``): ``S_c Q^T``, the others ``S_u Q^T``) and ``L (m, k)`` with ``lambda = L
    S_c Q^T r`` the minimum-norm force of ``J_C^T lambda = Q_c Q_c^T r`` (``L = C^+``, ``J_C^T = Q_c C``)."""

    k: int
    QT: np.ndarray
    L: np.ndarray


def frame_basis(J_c: np.ndarray, rtol: float = DEFAULT_RANK_RTOL) -> FrameBasis | None:
    """The rank-revealing decomposition of one ``J_C (m, nv)`` in one compiled call (``kernels.contact_qr``:
    Householder QR with column pivoting on ``J_C^T``) instead of its SVD, with the certificate of the grouped
    path (``E`` at rounding level, the SVD's rank with a factor-2 margin): the same ``k``, and a basis whose
    ``P``, ``tau`` and ``lambda`` are the SVD's to rounding. None where it is not certified (near-threshold ranks,
    no rows, ``k = nv``): take the SVD."""
    J = np.asarray(J_c, dtype=float)
    m, nv = J.shape
    if m == 0:
        return None
    global _LAST_FRAME_BASIS
    key = (J.shape, J.tobytes(), rtol)
    last_key, last = _LAST_FRAME_BASIS  # one read of one tuple: no other thread's entry half-seen
    if last_key == key:  # a controller asks twice a frame (qdd_d's solve, then eq 15 on the same J_C)
        return last
    k_, _, Q, _, e2, s_min, C_pinv = kernels.contact_qr(J[None], rtol)
    k = int(k_[0])
    out = None
    Jr = J.ravel()
    if 0 < k < nv and _certified(math.sqrt(float(e2[0].sum())), math.sqrt(float(Jr @ Jr)), float(s_min[0]), m, nv,
                                 rtol):
        QT, L = Q[0].T, C_pinv[0, :, :k]
        QT.flags.writeable = False  # shared with the next call on the same J_C
        L.flags.writeable = False
        out = FrameBasis(k, QT, L)
    _LAST_FRAME_BASIS = (key, out)
    return out


#: :func:`frame_basis`'s last ``(key, result)``: the same ``J_C`` and ``rtol`` give the same (read-only) result
_LAST_FRAME_BASIS: tuple[Any, FrameBasis | None] = (None, None)


def factorize_contacts(J_c: np.ndarray, rtol: float = DEFAULT_RANK_RTOL) -> ContactFactorization:
    """The rank-revealing decomposition of a batch of contact Jacobians ``(..., m, nv)`` (see
    :class:`ContactFactorization`); the same ranks, projectors and forces as :func:`contact_decomposition`."""
    J = np.asarray(J_c, dtype=float)
    _check_J(J)
    lead, m, nv = J.shape[:-2], J.shape[-2], J.shape[-1]
    F = int(np.prod(lead))
    Jf = J.reshape(F, m, nv)
    nz = np.any(Jf != 0.0, axis=-1)  # (F, m)
    n_rows = np.count_nonzero(nz, axis=-1)
    rank = np.zeros(F, dtype=int)
    todo = np.ones(F, dtype=bool)
    groups: list[_FastGroup] = []
    if m and F:
        # frames by their set of non-zero rows; consecutive frames mostly share it, so label runs
        change = np.ones(F, dtype=bool)
        change[1:] = np.any(nz[1:] != nz[:-1], axis=1)
        starts = np.flatnonzero(change)
        labels: dict[bytes, int] = {}
        run_label = np.array([labels.setdefault(nz[i].tobytes(), len(labels)) for i in starts])
        label = run_label[np.cumsum(change) - 1]
        first = {lab: int(starts[i]) for i, lab in reversed(list(enumerate(run_label)))}
        for lab in range(len(labels)):
            rows = np.flatnonzero(nz[first[lab]])
            if rows.size == 0:
                continue
            grp = _fast_group(Jf, np.flatnonzero(label == lab), rows, rtol)
            if grp is not None:
                groups.append(grp)
                todo[grp.idx] = False
                rank[grp.idx] = grp.k
    rest = np.flatnonzero(todo)
    rest_dec = contact_decomposition(Jf[rest], rtol)
    rank[rest] = rest_dec.rank
    return ContactFactorization(tuple(lead), m, nv, n_rows, rank, tuple(groups), rest, rest_dec, rtol)


def _factorization_forces(fac: ContactFactorization, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`contact_forces` on a :class:`ContactFactorization` (``r`` flat ``(F, nv)``)."""
    F = r.shape[0]
    lam = np.zeros((F, fac.m))
    fc = np.zeros((F, fac.nv))
    for g in fac.groups:
        B = g.B
        c = np.swapaxes(B, -1, -2) @ r[g.idx][:, :, None]  # (G, k, 1)
        lam[g.idx[:, None], g.rows[None, :]] = (g.C_pinv @ c)[:, :, 0]
        fc[g.idx] = (B @ c)[:, :, 0]
    if fac.rest.size:
        lam[fac.rest], fc[fac.rest] = svd_contact_forces(fac.rest_dec, r[fac.rest])
    return lam, fc


def _group_projector(
    g: _FastGroup, sw: np.ndarray | None, rtol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`projector` on a group's null-space basis ``N``: ``A = N^T S^T`` at its exact size.

    Unweighted and well conditioned: from the 6 base rows of ``N`` (see below). Else with
    ``nv - k <= n`` the singular values of ``A D`` are those of ``R_A`` in ``(A D)^T = Q_A R_A``; where they
    give full row rank, ``(A D)^+ = Q_A R_A^-T``. Other frames take the SVD pseudoinverse.
    """
    N = g.N  # (G, nv, r)
    G, n = N.shape[0], N.shape[1] - 6
    r_u = N.shape[2]
    Aw = np.swapaxes(N[:, 6:, :], -1, -2)  # (G, r, n) = S_u Q^T S^T
    if sw is not None:
        Aw = Aw * sw[:, None, :]
    r_exp = min(r_u, n)
    Awp = np.empty((G, n, r_u))
    P = None
    if sw is None and r_u <= n:
        # [N_b; N_j] has orthonormal columns, so A A^T = N_j^T N_j = I - N_b^T N_b: the singular values of A
        # are sqrt(1 - mu^2) for the min(6, r) singular values mu of the 6-row N_b, and 1 for the others.
        # Well conditioned (all >= _NORMAL_SIGMA_MIN), A^+ = N_j (N_j^T N_j)^-1 to rounding level, and
        # P = A^+ N^T; mu and P in one compiled pass (kernels.null_projector; numpy reference beside it)
        mu, P = kernels.null_projector(N)  # (G, min(6, r)) descending, (G, n, nv)
        sig = np.sqrt(np.maximum((1.0 - mu) * (1.0 + mu), 0.0))[:, ::-1]  # ascending mu -> descending sigma
        sa = np.concatenate([np.ones((G, r_u - mu.shape[1])), sig], axis=1)
        easy = sa[:, -1] >= _NORMAL_SIGMA_MIN
        hard = np.flatnonzero(~easy)
    else:
        sa = np.empty((G, r_exp))
        hard = np.arange(G)
    if hard.size and r_u <= n:
        Qa, Ra = kernels.qr(np.swapaxes(Aw[hard], -1, -2))  # (K, n, r), (K, r, r); numpy's QR, compiled
        sh = np.linalg.svd(Ra, compute_uv=False)  # (K, r): the singular values of A D
        sa[hard] = sh
        full = np.all(sh > rtol * np.maximum(sh[:, :1], np.finfo(float).tiny), axis=-1) & np.isfinite(sh[:, 0])
        if np.any(full):
            Awp[hard[full]] = Qa[full] @ np.swapaxes(kernels.upper_inverse(Ra[full]), -1, -2)
        svd_frames = hard[~full]
    else:
        svd_frames = hard
    if svd_frames.size:
        Ua, sv, Vta = np.linalg.svd(Aw[svd_frames], full_matrices=False)  # (K, r, p), (K, p), (K, p, n)
        tol_s = rtol * np.maximum(sv[:, :1], np.finfo(float).tiny)
        keep_s = sv > tol_s
        inv = np.where(keep_s, 1.0 / np.where(keep_s, sv, 1.0), 0.0)
        Awp[svd_frames] = np.swapaxes(Vta, -1, -2) @ (inv[:, :, None] * np.swapaxes(Ua, -1, -2))
        sa[svd_frames] = sv
    tol = rtol * np.maximum(sa[:, :1], np.finfo(float).tiny)
    rank_A = np.count_nonzero(sa > tol, axis=-1)
    s_lo = sa[:, r_exp - 1]
    ok = (rank_A >= r_exp) & (s_lo > 0)
    cond = np.where(ok, sa[:, 0] / np.where(ok, s_lo, 1.0), np.inf)
    if P is None:
        if sw is not None:
            Awp = Awp * sw[:, :, None]
        P = Awp @ np.swapaxes(N, -1, -2)
    elif hard.size:  # the frames the normal equations do not serve (sw is None here)
        P[hard] = Awp[hard] @ np.swapaxes(N[hard], -1, -2)
    return P, rank_A, cond


def contact_singular_values(J_c: np.ndarray, decomposition: ContactFactorization | None = None) -> np.ndarray:
    """``np.linalg.svd(J_c, compute_uv=False)``, ``(F, min(m, nv))`` descending, batched over frames.

    With the factorization of the same ``J_c`` the non-zero ones are those of its ``R_C`` (``k x k``:
    ``J_C^T = B C + E`` with ``B`` orthonormal and ``E`` at rounding level); the others are 0.
    """
    J = np.asarray(J_c, dtype=float)
    if decomposition is None:
        return np.linalg.svd(J, compute_uv=False)
    fac = decomposition
    F, p = int(np.prod(fac.lead)), min(fac.m, fac.nv)
    s = np.zeros((F, p))
    for g in fac.groups:
        s[g.idx, : g.k] = np.linalg.svd(g.R_C, compute_uv=False)
    if fac.rest.size:
        s[fac.rest] = fac.rest_dec.s
    return s


