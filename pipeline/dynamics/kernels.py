"""Compiled batched kernels for the decomposition's small dense linear algebra (``_kernels.c``).

numpy's batched LAPACK costs 2-8 us per small matrix and frame; these plain loops over a batch of matrices of a few
dozen rows cost a fraction of that (``make bench`` prints each kernel against its numpy reference). Each function
takes ``(..., rows, cols)`` arrays like the numpy call it replaces and gives the same values to rounding, which
``tests/pipeline/dynamics/test_kernels.py`` checks against numpy on random, rank-deficient, zero and NaN inputs:

- :func:`qr`: ``np.linalg.qr(A, mode="complete" | "reduced")`` for ``n >= k`` (LAPACK's Householder convention,
  so the signs are numpy's too), with ``R`` as its ``k x k`` upper block;
- :func:`singular_values`: ``np.linalg.svd(A, compute_uv=False)`` (one-sided Jacobi);
- :func:`upper_inverse`: ``np.linalg.inv`` of an upper-triangular matrix;
- :func:`gram_solve`: ``N @ np.linalg.inv(N^T N)`` (Cholesky).

The extension is built by ``pip install`` (setuptools, a C compiler and the Python headers; no numpy headers: the
arrays are passed as buffers). The kernels release the GIL.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels

__all__ = ["contact_qr", "gram_solve", "group_qr", "null_projector", "qr", "singular_values", "upper_inverse"]


def _batch(A: np.ndarray, name: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """``A`` as a C-contiguous float64 ``(G, rows, cols)`` array and its leading shape."""
    if np.iscomplexobj(A):
        raise TypeError(f"{name}: real matrices only")
    A = np.ascontiguousarray(A, dtype=float)
    if A.ndim < 2:
        raise ValueError(f"{name}: needs (..., rows, cols), got shape {A.shape}")
    lead = A.shape[:-2]
    return A.reshape(math.prod(lead), *A.shape[-2:]), lead


def qr(A: np.ndarray, mode: str = "reduced") -> tuple[np.ndarray, np.ndarray]:
    """Householder QR of ``A (..., n, k)``, ``n >= k``: ``Q (..., n, n | k)`` as ``np.linalg.qr(A, mode)`` gives it
    and ``R (..., k, k)`` (its upper ``k x k`` block; the rows below are zero). Entries within ~1e-150..1e150 (the
    column norms are unscaled, unlike LAPACK's); NaN propagates."""
    Ab, lead = _batch(A, "qr")
    G, n, k = Ab.shape
    if n < k:
        raise ValueError(f"qr: needs rows >= columns, got {n} x {k}")
    if mode not in ("complete", "reduced"):
        raise ValueError(f"qr: mode must be 'complete' or 'reduced', got {mode!r}")
    qc = n if mode == "complete" else k
    Q = np.empty((G, n, qc))
    R = np.empty((G, k, k))
    _kernels.householder_qr(Ab, G, n, k, qc, Q, R)
    return Q.reshape(*lead, n, qc), R.reshape(*lead, k, k)


def singular_values(A: np.ndarray) -> np.ndarray:
    """``np.linalg.svd(A, compute_uv=False)``: ``(..., min(p, q))`` descending (NaN where ``A`` has NaN; finite
    entries within ~1e-150..1e150, the sums of squares being unscaled)."""
    Ab, lead = _batch(A, "singular_values")
    G, p, q = Ab.shape
    s = np.empty((G, min(p, q)))
    _kernels.singular_values(Ab, G, p, q, s)
    return s.reshape(*lead, min(p, q))


def upper_inverse(U: np.ndarray) -> np.ndarray:
    """``np.linalg.inv(U)`` of upper-triangular ``U (..., k, k)`` (only its upper triangle is read; a zero pivot gives
    Inf or NaN rather than an error)."""
    Ub, lead = _batch(U, "upper_inverse")
    G, k, k2 = Ub.shape
    if k != k2:
        raise ValueError(f"upper_inverse: needs square matrices, got {k} x {k2}")
    X = np.empty_like(Ub)
    _kernels.upper_inverse(Ub, G, k, X)
    return X.reshape(*lead, k, k)


def gram_solve(N: np.ndarray) -> np.ndarray:
    """``N (N^T N)^-1`` for ``N (..., n, r)`` by the Cholesky factor of ``N^T N`` (NaN where it is not positive
    definite): ``A^+`` of ``A = N^T`` when ``N`` has full column rank."""
    Nb, lead = _batch(N, "gram_solve")
    G, n, r = Nb.shape
    X = np.empty_like(Nb)
    _kernels.gram_solve(Nb, G, n, r, X)
    return X.reshape(*lead, n, r)


def contact_qr(J_c: np.ndarray, rtol: float) -> tuple[np.ndarray, ...]:
    """The rank-revealing QR of each ``J_C`` of ``J_c (G, m, n)`` that :mod:`.grouped` makes for a group, made here
    per frame: ``k`` columns of ``J_C^T`` picked by Householder QR with column pivoting (the largest residual first)
    while a residual is above ``rtol ||J_C||_F``.

    Returns ``(k (G,), sel (G, m), Q (G, n, n), C (G, p, m), e2 (G, m), s_min (G,), C_pinv (G, m, p))``, ``p =
    min(n, m)``: ``sel[:k]`` the picked columns in pick order (the rest -1), ``Q`` the Householder ``Q`` of
    ``J_C^T[:, sel[:k]]`` in that order,
    ``C = B^T J_C^T`` (``B = Q[:, :k]``; rows from ``k`` zero), ``e2`` the squared column norms of ``E = J_C^T - B C``,
    ``s_min = 1 / ||R_C^-1||_F`` (``<= s_k(C)``) with ``C^T = Q_C R_C``, 0 if ``R_C`` is singular, and ``C_pinv = C^+
    = Q_C R_C^-T`` (columns from ``k`` zero). Certify before use (:func:`pipeline.dynamics.grouped` says how).
    """
    J = np.ascontiguousarray(J_c, dtype=float)
    if J.ndim != 3:
        raise ValueError(f"contact_qr: needs (G, m, n), got shape {J.shape}")
    G, m, n = J.shape
    p = min(n, m)
    k = np.empty(G, dtype=np.int64)
    sel = np.empty((G, m), dtype=np.int64)
    Q = np.empty((G, n, n))
    C = np.empty((G, p, m))
    e2 = np.empty((G, m))
    s_min = np.empty(G)
    C_pinv = np.empty((G, m, p))
    _kernels.contact_qr(J, G, n, m, float(rtol), k, sel, Q, C, e2, s_min, C_pinv)
    return k, sel, Q, C, e2, s_min, C_pinv


def group_qr(J_c: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, ...]:
    """A group's factorization (:func:`pipeline.dynamics.grouped._fast_group`): the columns ``sel`` (ascending, ``k``
    of them) of every ``J_C^T`` of ``J_c (G, m, n)`` factored by one Householder QR.

    Returns ``(Q (G, n, n), C (G, k, m), e2 (G, m), R_C (G, k, k), R_C^-1 (G, k, k), C^+ (G, m, k))``: ``Q``
    numpy's complete Householder ``Q`` of ``J_C^T[:, sel]``, ``C = B^T J_C^T`` (``B = Q[:, :, :k]``), ``e2`` the
    squared column norms of ``E = J_C^T - B C``, ``C^T = Q_C R_C`` (with ``k == m``: ``Q_C = I``, ``R_C = C^T``),
    and ``C^+ = Q_C R_C^-T``; ``R_C^-1`` and ``C^+`` are NaN where ``R_C`` is singular."""
    J = np.ascontiguousarray(J_c, dtype=float)
    if J.ndim != 3:
        raise ValueError(f"group_qr: needs (G, m, n), got shape {J.shape}")
    sel_in = np.asarray(sel)
    if sel_in.ndim != 1 or not np.issubdtype(sel_in.dtype, np.integer):
        raise ValueError(f"group_qr: sel must be a 1-D array of column indices, got {sel_in.dtype} {sel_in.shape}")
    sel = np.array(sel_in, dtype=np.int64)  # a copy: the kernel reads it without the GIL
    G, m, n = J.shape
    k = sel.size
    Q = np.empty((G, n, n))
    C = np.empty((G, k, m))
    e2 = np.empty((G, m))
    Rc = np.empty((G, k, k))
    Ri = np.empty((G, k, k))
    Cp = np.empty((G, m, k))
    _kernels.group_qr(J, G, n, m, sel, k, Q, C, e2, Rc, Ri, Cp)
    return Q, C, e2, Rc, Ri, Cp


def null_projector(N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unweighted eq-15 projector of null-space bases ``N (G, nv, r)`` (orthonormal columns, ``r <= nv - 6``):
    ``(mu (G, min(6, r)), P (G, nv - 6, nv))`` with ``mu`` the singular values of ``N``'s 6 base rows, descending,
    and ``P = N_j (N_j^T N_j)^-1 N^T`` (``N_j`` its joint rows; NaN where ``N_j^T N_j`` is not positive definite).
    ``A = N_j^T`` has the singular values ``sqrt(1 - mu^2)`` (and 1); where they are well away from 0 this ``P`` is
    ``A^+ N^T`` to rounding."""
    N = np.ascontiguousarray(N, dtype=float)
    if N.ndim != 3 or N.shape[1] < 7:
        raise ValueError(f"null_projector: needs (G, nv, r) with nv > 6, got shape {N.shape}")
    G, nv, r = N.shape
    mu = np.empty((G, min(6, r)))
    P = np.empty((G, nv - 6, nv))
    _kernels.projector(N, G, nv, r, mu, P)
    return mu, P


# ------------------------------------------------------------------------------------------------ numpy references
def reference_group_qr(J_c: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`group_qr` in numpy (what :func:`pipeline.dynamics.grouped._fast_group` computed before the kernel):
    the reference the tests and ``make bench`` compare it with."""
    JT = np.swapaxes(np.asarray(J_c, dtype=float), -1, -2)
    k, m = len(sel), JT.shape[-1]
    Q, _ = np.linalg.qr(JT[:, :, sel], mode="complete")
    B = Q[:, :, :k]
    C = np.swapaxes(B, -1, -2) @ JT
    E = JT - B @ C
    if k == m:
        Qc, Rc = None, np.swapaxes(C, -1, -2)
    else:
        Qc, Rc = np.linalg.qr(np.swapaxes(C, -1, -2), mode="reduced")
    with np.errstate(divide="ignore", invalid="ignore"):
        Ri = np.linalg.inv(Rc)
    Cp = np.swapaxes(Ri, -1, -2) if Qc is None else Qc @ np.swapaxes(Ri, -1, -2)
    return Q, C, np.sum(E * E, axis=1), Rc, Ri, Cp


def reference_null_projector(N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`null_projector` in numpy (the grouped path's normal equations before the kernel)."""
    N = np.asarray(N, dtype=float)
    mu = np.linalg.svd(N[:, :6, :], compute_uv=False)
    Nj = N[:, 6:, :]
    return mu, Nj @ np.linalg.inv(np.swapaxes(Nj, -1, -2) @ Nj) @ np.swapaxes(N, -1, -2)
