"""The closest feasible contact wrenches: a force estimate projected onto the friction cones and sole polygons.

Per frame, with the feet in contact ``i`` and their estimated local wrenches ``w0_i = (f0_i, m0_i)``
(:mod:`.feasibility` for the axes and the constraints), the second-order cone program

    minimize    sum_i ||f_i - f0_i||^2 + ||m_i - m0_i||^2 / L_i^2
    subject to  n_i . f_i >= 0,   ||f_i - (n_i . f_i) n_i|| <= mu n_i . f_i          (every foot)
                f_z,i >= 0,   a_e . (-m_y,i, m_x,i) <= b_e f_z,i   for each sole edge e    (flat feet)

with ``L_i`` the foot's sole size (the RMS distance of its sole's vertices from the frame origin: a moment
counts like the force that produces it at the sole's edge). A point foot has no moment (its variables are the
force only). The set always holds ``w = 0``, so the problem is feasible, and strictly convex: one solution.

Solved by Clarabel (interior point, the exact Coulomb cone as a second-order cone), all frames of a call in one
block-diagonal problem (its sparse factorisation costs the same per frame as separate solves, without the
per-call overhead). Frames whose estimate is already feasible are returned unchanged, not solved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import FbidError
from .feasibility import sole_constraints, tangent_basis

__all__ = ["ProjectionResult", "moment_length", "project_wrenches"]


@dataclass(frozen=True)
class ProjectionResult:
    """``w (F, k, 6)`` the feasible wrenches; ``solved (F,)`` frames that needed the solver (the others were
    feasible and are unchanged); ``shift_N (F,)`` ``||f - f0||`` over the feet."""

    w: np.ndarray
    solved: np.ndarray
    shift_N: np.ndarray


def moment_length(sole: np.ndarray) -> float:
    """The RMS distance (m) of a sole polygon's vertices from the frame origin (1 m for a point foot)."""
    sole = np.asarray(sole, dtype=float).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(sole**2, axis=1)))) if len(sole) >= 3 else 1.0


def _violated(w: np.ndarray, active: np.ndarray, n: np.ndarray, soles: Sequence[np.ndarray], mu: float | None,
              tol: float) -> np.ndarray:
    """``(F,)`` frames where some active foot's wrench breaks a constraint by more than ``tol``."""
    bad = np.zeros(w.shape[0], dtype=bool)
    for i, sole in enumerate(soles):
        f = w[:, i, :3]
        fn = np.einsum("fi,fi->f", f, n[:, i])
        worse = -fn > tol
        if mu is not None:
            ft = np.linalg.norm(f - fn[:, None] * n[:, i], axis=1)
            worse |= ft - mu * fn > tol
        if len(sole) >= 3:
            worse |= np.max(w[:, i] @ sole_constraints(sole).T, axis=1) > tol
        bad |= worse & active[:, i]
    return bad


def project_wrenches(w0: np.ndarray, active: np.ndarray, normals: np.ndarray, soles: Sequence[np.ndarray],
                     mu: float | None, *, tol: float = 1e-9) -> ProjectionResult:
    """The closest feasible wrenches (see the module docstring).

    Args:
        w0: ``(F, k, 6)`` estimated local wrenches (N, N m); the moments of point feet are ignored.
        active: ``(F, k)`` feet in contact (the others get zero).
        normals: ``(F, k, 3)`` the ground's unit normal in each foot's local axes.
        soles: per foot its sole polygon ``(K, 2)`` (``(0, 2)``: a point foot).
        mu: friction coefficient (None: no friction constraint, the normal and CoP constraints only).
        tol: violations up to this (N, or N m for the CoP rows) count as feasible.
    """
    F = w0.shape[0]
    w = np.where(active[:, :, None], w0, 0.0)
    for i, sole in enumerate(soles):
        if len(sole) < 3:
            w[:, i, 3:] = 0.0
    todo = np.flatnonzero(_violated(w, active, normals, soles, mu, tol))
    shift = np.zeros(F)
    if todo.size:
        # each frame's problem scaled to unit size (the constraints are cones: scale-free), so that frames of
        # very different magnitudes share one well-conditioned solve
        scale = np.maximum(np.max(np.abs(w[todo]), axis=(1, 2)), 1e-12)[:, None, None]
        w[todo] = _solve_robust(w[todo] / scale, active[todo], normals[todo], soles, mu) * scale
        shift[todo] = np.linalg.norm((w[todo, :, :3] - np.where(active[todo, :, None], w0[todo, :, :3], 0.0))
                                     .reshape(todo.size, -1), axis=1)
    solved = np.zeros(F, dtype=bool)
    solved[todo] = True
    return ProjectionResult(w, solved, shift)


def _solve_robust(w0: np.ndarray, active: np.ndarray, normals: np.ndarray, soles: Sequence[np.ndarray],
                  mu: float | None) -> np.ndarray:
    """:func:`_solve` on all frames at once; if that fails, frame by frame, NaN for a frame the solver cannot
    solve (a degenerate estimate: the replay reports it as an invalid frame, never a wrong force)."""
    try:
        return _solve(w0, active, normals, soles, mu)
    except _NotSolved:
        out = np.full_like(w0, np.nan)
        for g in range(w0.shape[0]):
            try:
                out[g] = _solve(w0[g:g + 1], active[g:g + 1], normals[g:g + 1], soles, mu)[0]
            except _NotSolved:
                pass
        return out


class _NotSolved(FbidError):
    pass


def _solve(w0: np.ndarray, active: np.ndarray, normals: np.ndarray, soles: Sequence[np.ndarray],
           mu: float | None) -> np.ndarray:
    """One block-diagonal SOCP over the frames ``w0 (G, k, 6)`` (every one needing the projection): the
    variables of each (frame, foot in contact) are consecutive, the linear rows first, then one cone each."""
    import clarabel

    G = w0.shape[0]
    sizes = np.array([6 if len(s) >= 3 else 3 for s in soles])
    g_of, i_of = np.nonzero(active)  # the blocks, frame-major
    offset = np.concatenate([[0], np.cumsum(sizes[i_of])])
    n_var = int(offset[-1])
    diag, target = np.empty(n_var), np.empty(n_var)
    lin: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    soc: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    r_lin = r_soc = 0
    for i, sole in enumerate(soles):
        blocks = np.flatnonzero(i_of == i)
        if not blocks.size:
            continue
        s, o, n = int(sizes[i]), offset[blocks], normals[g_of[blocks], i]  # o (B,), n (B, 3)
        L = max(moment_length(sole), 1e-3) if s == 6 else 1.0
        cols = o[:, None] + np.arange(s)
        diag[cols] = np.array([1.0, 1.0, 1.0, *([1.0 / L**2] * (s - 3))])
        target[cols] = w0[g_of[blocks], i, :s]
        rows = np.zeros((blocks.size, 1, s))
        rows[:, 0, :3] = -n  # -n . f <= 0
        if s == 6:
            rows = np.concatenate([rows, np.broadcast_to(sole_constraints(sole), (blocks.size, len(sole) + 1, 6))], 1)
        r_lin = _add_rows(lin, rows, cols, r_lin)
        if mu is not None:
            S = -np.concatenate([mu * n[:, None, :], np.swapaxes(tangent_basis(n), 1, 2)], axis=1)  # s = -S f
            r_soc = _add_rows(soc, S, cols[:, :3], r_soc)
    A = sp.vstack([_coo(lin, r_lin, n_var), _coo(soc, r_soc, n_var)]).tocsc()
    cones = [clarabel.NonnegativeConeT(r_lin)] + [clarabel.SecondOrderConeT(3)] * (r_soc // 3)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(sp.diags(diag).tocsc(), -diag * target, A, np.zeros(r_lin + r_soc), cones,
                                    settings)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise _NotSolved(f"the feasible-force projection did not converge ({sol.status}) on {G} frames")
    x = np.asarray(sol.x)
    out = np.zeros_like(w0)
    for i in range(len(soles)):
        blocks = np.flatnonzero(i_of == i)
        s = int(sizes[i])
        out[g_of[blocks], i, :s] = x[offset[blocks][:, None] + np.arange(s)]
    return out


def _add_rows(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], rows: np.ndarray, cols: np.ndarray,
              start: int) -> int:
    """Append the blocks' rows ``rows (B, r, s)`` on their variables ``cols (B, s)`` as rows ``start...``; returns
    the next free row."""
    B, r, _ = rows.shape
    row_ids = start + np.arange(B * r).reshape(B, r)
    b, k, c = np.nonzero(rows)
    parts.append((row_ids[b, k], cols[b, c], rows[b, k, c]))
    return start + B * r


def _coo(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], rows: int, cols: int) -> sp.coo_matrix:
    if not parts:
        return sp.coo_matrix((rows, cols))
    r, c, v = (np.concatenate(x) for x in zip(*parts, strict=True))
    return sp.coo_matrix((v, (r, c)), shape=(rows, cols))
