"""The paper's QR made unique where it can be (``diag(R) > 0``), the raw LAPACK Householder QR, and the
canonical range basis the continuity checks compare across frames.

``Q`` is not unique (column signs, and any rotation of the null-space block); the projector, ``tau`` and
``lambda`` are. :func:`canonical_qr` fixes the signs (independent rows) or builds a Gram-Schmidt basis that stays
continuous (dependent rows, where an SVD basis rotates freely inside repeated singular values);
:func:`householder_qr` gives numpy's raw factors, whose signs flip between nearby ``J_C``.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .grouped import ContactFactorization, _FastGroup
from .svd import DEFAULT_RANK_RTOL, ContactDecomposition, _check_J, contact_decomposition

__all__ = ["canonical_basis", "canonical_qr", "householder_q", "householder_qr"]


def householder_qr(J_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw LAPACK Householder QR of ``J_C^T`` (batched): ``J_C^T = Q [R; 0]``.

    Returns ``Q (..., nv, nv)`` and ``R (..., min(m, nv), m)`` exactly as numpy gives them: the signs of
    ``diag(R)`` (and so of Q's first ``m`` columns) are arbitrary and can flip between nearby
    ``J_C``. Meaningful only for independent rows.
    """
    J = np.asarray(J_c, dtype=float)
    _check_J(J)
    m = J.shape[-2]
    Q, R = np.linalg.qr(np.swapaxes(J, -1, -2), mode="complete")
    return Q, R[..., :m, :]


def _cgs(JT: np.ndarray, k: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Gram-Schmidt over the columns of ``JT (K, nv, m)`` in order, keeping at most ``k (K,)`` of them.

    A column is kept when its residual against the kept ones is above ``sqrt(rtol)`` times the largest
    column norm (classical Gram-Schmidt, twice: orthogonal to machine precision). Returns the basis
    ``(K, nv, max k)`` (unused columns zero) and the ``(K, m)`` mask of kept columns.
    """
    K, nv, m = JT.shape
    kmax = int(k.max()) if K else 0
    scale = np.maximum(np.max(np.linalg.norm(JT, axis=-2), axis=-1), np.finfo(float).tiny)  # (K,)
    basis = np.zeros((K, nv, kmax))
    count = np.zeros(K, dtype=int)
    kept = np.zeros((K, m), dtype=bool)
    rows = np.arange(K)
    for j in range(m):
        r = JT[:, :, j].copy()
        for _ in range(2):  # classical Gram-Schmidt, twice (CGS2): orthogonal to machine precision
            r -= (basis @ (np.swapaxes(basis, -1, -2) @ r[:, :, None]))[:, :, 0]
        norm = np.linalg.norm(r, axis=-1)
        keep = (norm > np.sqrt(rtol) * scale) & (count < k)
        idx = np.flatnonzero(keep)
        basis[rows[idx], :, count[idx]] = r[idx] / norm[idx, None]
        count[idx] += 1
        kept[:, j] = keep
    return basis, kept


def canonical_qr(
    J_c: np.ndarray,
    rtol: float = DEFAULT_RANK_RTOL,
    decomposition: ContactDecomposition | ContactFactorization | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's QR made unique where it can be: ``diag(R) > 0``.

    Returns ``(Q, R, rank)``: ``Q (..., nv, nv)``, ``R (..., min(m, nv), m)``, ``rank (...)``.

    - Independent rows: ``J_C^T = Q [R; 0]`` (Householder) with the first ``m`` columns of ``Q`` and
      rows of ``R`` multiplied by ``sign(diag R)``: those are then unique and continuous in ``J_C``.
    - Dependent rows (two flat feet as 8 points): Gram-Schmidt over the columns of ``J_C^T`` in their
      order, dropping every column that depends on the earlier ones (relative residual below
      ``sqrt(rtol)``), twice orthogonalized. The ``k`` kept directions are the first columns of ``Q``,
      ``R = Q_c^T J_C^T`` (upper triangular on the kept columns, positive pivots). This basis is
      unique and continuous while the set of dropped rows stays the same (an SVD basis is not: the
      symmetric feet give repeated singular values whose vectors rotate freely).

    The null-space columns of ``Q`` (index ``>= rank``) are never unique: compare ``P``, ``tau`` and
    ``lambda`` across frames. ``decomposition``: the SVD of the same ``J_c`` if already computed, or
    the :class:`ContactFactorization` of :func:`inverse_dynamics` (its null-space columns are then those
    of the Householder QR of the kept rows rather than of the SVD).
    """
    J = np.asarray(J_c, dtype=float)
    if isinstance(decomposition, ContactFactorization):
        return _factorization_canonical_qr(J, rtol, decomposition)
    dec = contact_decomposition(J, rtol) if decomposition is None else decomposition
    m = J.shape[-2]
    Q, R = householder_qr(J)
    sign = np.sign(np.diagonal(R, axis1=-2, axis2=-1))
    sign = np.where(sign == 0, 1.0, sign)
    Q = Q.copy()
    Q[..., :m] *= sign[..., None, :]
    R = R * sign[..., :, None]
    deficient = dec.rank < m
    if np.any(deficient):
        JT = np.swapaxes(J[deficient], -1, -2)  # (K, nv, m)
        K = JT.shape[0]
        k = dec.rank[deficient]
        basis, _ = _cgs(JT, k, rtol)
        kmax = basis.shape[-1]
        Qd = dec.Q[deficient].copy()  # null-space block from the SVD
        used = np.arange(kmax) < k[:, None]  # (K, kmax)
        Qd[:, :, :kmax] = np.where(used[:, None, :], basis, Qd[:, :, :kmax])
        Q[deficient] = Qd
        Rd = np.zeros((K, R.shape[-2], m))
        Rd[:, : min(kmax, R.shape[-2]), :] = (np.swapaxes(basis, -1, -2) @ JT)[:, : R.shape[-2], :]
        R[deficient] = Rd
    return Q, R, dec.rank



#: Gram-Schmidt keep/drop decisions are taken over from another frame's pattern only when every
#: residual is this far (relatively) from the threshold: both residuals agree to ~1e-11 of the largest
#: column norm, the threshold is 3e-5 of it.
_GS_MARGIN = 1e-4
_GS_PATTERNS = 8
_GS_SAMPLE = 16


def _certify_pattern(
    g: _FastGroup, sub: np.ndarray, kept: np.ndarray, thr: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and certificate of the Gram-Schmidt of :func:`_cgs` keeping columns ``kept``, for the
    frames ``sub`` of group ``g`` (``thr``: their keep thresholds).

    The Q factor with positive diagonal of the kept columns is the basis that Gram-Schmidt builds from
    them. It is computed in the group's coordinates, ``J_C^T = B C + E``: ``B Q_k`` with ``Q_k`` from the
    QR of ``C[:, kept]`` (``k x k``). It is that Gram-Schmidt's result when every keep/drop decision
    comes out the same: kept columns' residuals (``|R_jj|``) above the threshold, the dropped ones'
    (against the kept columns before them, ``sum_{i >= p_j} (Q_k^T C)_ij^2 + ||E_j||^2``) below, each by
    the margin ``_GS_MARGIN``. Returns ``(Q_k (G, k, k), certified (G,))``.
    """
    k, mg = g.k, g.rows.size
    C = g.C[sub]
    Qk, Rk = kernels.qr(C[:, :, kept])  # (G, k, k), numpy's Householder QR (compiled)
    d = np.diagonal(Rk, axis1=-2, axis2=-1)  # signed Gram-Schmidt residuals of the kept columns
    Qk = Qk * np.where(d < 0, -1.0, 1.0)[:, None, :]
    ok = np.all(np.abs(d) > (1.0 + _GS_MARGIN) * thr[:, None], axis=-1)
    before = np.searchsorted(kept, np.arange(mg))  # kept columns before each column
    chk = np.setdiff1d(np.arange(mg), kept)
    chk = chk[before[chk] < k]  # dropped while fewer than k were kept: residual must be small
    if chk.size:
        Cd = np.swapaxes(Qk, -1, -2) @ C[:, :, chk]  # (G, k, n_chk)
        tail = np.arange(k)[:, None] >= before[chk][None, :]  # (k, n_chk): directions kept later
        res2 = g.e2[sub][:, chk] + np.sum(Cd * Cd * tail, axis=1)
        ok &= np.all(res2 < ((1.0 - _GS_MARGIN) * thr[:, None]) ** 2, axis=-1)
    return Qk, ok


def _group_canonical(g: _FastGroup, m: int, rtol: float) -> np.ndarray:
    """:func:`canonical_qr`'s range basis on a group: ``(G, nv, k)``.

    Unpadded independent rows: the sign-fixed Householder QR (the group's own). Otherwise the
    Gram-Schmidt of :func:`_cgs`: a frame's kept columns are usually those of many other frames, so
    the patterns of ``_GS_SAMPLE`` frames spread over the group (exact Gram-Schmidt) are tried with
    :func:`_certify_pattern`, the most common first, up to ``_GS_PATTERNS`` of them; frames none of
    them certifies run :func:`_cgs` itself.
    """
    k, mg, JT = g.k, g.rows.size, g.JT
    G, nv = g.idx.size, JT.shape[1]
    if k == m and mg == m:
        sign = np.sign(np.diagonal(g.C, axis1=-2, axis2=-1))  # C = R of the QR (all columns, in order)
        return g.B * np.where(sign == 0, 1.0, sign)[:, None, :]
    thr = np.sqrt(rtol) * np.maximum(np.sqrt(np.max(np.sum(JT * JT, axis=1), axis=-1)), np.finfo(float).tiny)
    Bc = np.empty((G, nv, k))
    todo = np.arange(G)
    tried: set[bytes] = set()
    rounds = 0
    while todo.size and rounds < _GS_PATTERNS:
        # the exact Gram-Schmidt on a few frames spread over the rest; their patterns, most common first
        sample = todo[np.unique(np.linspace(0, todo.size - 1, min(todo.size, _GS_SAMPLE)).astype(int))]
        _, kept_masks = _cgs(JT[sample], np.full(sample.size, k), rtol)
        counts: dict[bytes, int] = {}
        for km in kept_masks:
            if np.count_nonzero(km) == k:
                counts[km.tobytes()] = counts.get(km.tobytes(), 0) + 1
        patterns = [kp for kp in sorted(counts, key=lambda x: -counts[x]) if kp not in tried]
        if not patterns:
            break
        for kp in patterns:
            if not todo.size or rounds >= _GS_PATTERNS:
                break
            tried.add(kp)
            rounds += 1
            kept = np.flatnonzero(np.frombuffer(kp, dtype=bool))
            Qk, ok = _certify_pattern(g, todo, kept, thr[todo])
            done = todo[ok]
            Bc[done] = g.B[done] @ Qk[ok]
            todo = todo[~ok]
    if todo.size:
        Bc[todo], _ = _cgs(JT[todo], np.full(todo.size, k), rtol)
    return Bc


def canonical_basis(
    J_c: np.ndarray, decomposition: ContactFactorization, rtol: float = DEFAULT_RANK_RTOL
) -> np.ndarray:
    """The first ``rank`` columns of :func:`canonical_qr`'s ``Q``, the others zero: ``(F, nv, nv)``.

    What the continuity check compares; computed from the factorization of the same ``J_c``.
    """
    fac = decomposition
    m, nv = fac.m, fac.nv
    F = int(np.prod(fac.lead))
    Q = np.zeros((F, nv, nv))
    for g in fac.groups:
        Q[g.idx, :, : g.k] = _group_canonical(g, m, rtol)
    if fac.rest.size:
        Qr, _, kr = canonical_qr(J_c.reshape(F, m, nv)[fac.rest], rtol, fac.rest_dec)
        Q[fac.rest] = np.where(np.arange(nv) < kr[:, None, None], Qr, 0.0)
    return Q


def _factorization_canonical_qr(
    J: np.ndarray, rtol: float, fac: ContactFactorization
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`canonical_qr` from a :class:`ContactFactorization` of the same ``J``."""
    m, nv = fac.m, fac.nv
    F = int(np.prod(fac.lead))
    Jf = J.reshape(F, m, nv)
    p = min(m, nv)
    Q = np.empty((F, nv, nv))
    R = np.zeros((F, p, m))
    for g in fac.groups:
        Bc = _group_canonical(g, m, rtol)
        Cc = np.swapaxes(Bc, -1, -2) @ g.JT  # R = Q_c^T J_C^T on the non-zero rows
        Q[g.idx] = np.concatenate([Bc, g.N], axis=-1)
        Rg = np.zeros((g.idx.size, p, m))
        Rg[:, : g.k, g.rows] = Cc
        R[g.idx] = Rg
    rest = fac.rest
    if rest.size:
        Q[rest], R[rest], _ = canonical_qr(Jf[rest], rtol)
    return Q.reshape(*fac.lead, nv, nv), R.reshape(*fac.lead, p, m), fac.rank.reshape(fac.lead)


def householder_q(
    J_c: np.ndarray, where: np.ndarray | None = None, decomposition: ContactFactorization | None = None
) -> np.ndarray:
    """``Q`` of :func:`householder_qr` for the frames ``where`` (``(F,)`` bool; the others NaN).

    Frames that ``decomposition`` factored with all their rows (independent leading rows, trailing
    zero rows) reuse its QR, which is the same Householder QR: trailing zero columns of ``J_C^T``
    have the identity as reflector.
    """
    J = np.asarray(J_c, dtype=float)
    _check_J(J)
    F, m, nv = J.shape
    need = np.ones(F, dtype=bool) if where is None else np.asarray(where, dtype=bool).copy()
    Q = np.full((F, nv, nv), np.nan)
    if m == 0:
        Q[need] = np.eye(nv)
        return Q
    if decomposition is not None:
        for g in decomposition.groups:
            if g.raw:
                sel = need[g.idx]
                Q[g.idx[sel]] = g.Q[sel]
                need[g.idx[sel]] = False
    if np.any(need):
        Q[need] = householder_qr(J[need])[0]
    return Q


