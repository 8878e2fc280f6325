"""Which parameters the data determine, and the physically consistent parameters closest to them and to the prior.

The unknowns ``x = [pi; phi]`` (:mod:`.regressor`) are written ``x = x0 + T z``: ``x0`` the prior (URDF inertias, no
friction), ``z`` the metric coordinates of :mod:`.bodies` for each free body (``|z_k| = 0.1``: about 10 % of the body's
mass distribution) and ``phi_j / s_j`` for each friction parameter (``s_j``: the joint's RMS torque, over its RMS
velocity for the viscous term). With ``R`` the factor of the stacked constraint-free rows (:mod:`.accumulate`) the
data say ``|R11 T z - c|^2`` with ``c = r12 - R11 x0``.

1. **What no motion can identify.** The null space of the constraint-free regressor of random states (:func:`~.regressor
   .reference_rows`), in ``z``, singular values below :data:`REFERENCE_RTOL` of the largest: *structural* (random
   states without contact: combinations no rigid-body motion shows, e.g. a link's inertia about its own joint axis
   with its parent's) and *hidden by contact* (random states in the log's contact sets only: a foot that never
   leaves the ground in 6-D contact shows nothing, its wrench is a contact force).
2. **What this data identifies** (the base parameters of the log). In the rest, the SVD of ``R11 T`` gives
   directions ``u_i``, singular values ``s_i`` and least-squares estimates ``w_i = u_i^T z``. Each estimate's standard
   deviation is the larger of the block jackknife over :data:`JACKKNIFE_BLOCKS` contiguous time blocks of the
   training frames (robust to errors correlated in time, such as model error, smoothing, unmodelled friction) and
   the white-noise value ``sigma / s_i``. A direction is *identified* when that deviation is below
   :data:`IDENTIFIED_STD` (50x tighter than the prior's :data:`PRIOR_STD`); the others are *not excited* by this motion
   (standing still leaves every inertia unexcited), and the data is not used along them: no noise becomes parameters.
   The jackknife sees the scatter between blocks, not an error common to all of them (an unmodelled force, noise in
   the regressor itself): measured on simulated logs with a known truth, identified estimates were off by up to 5 of
   their deviations (10 with sensor noise while standing), hence the tight threshold (a 0.05 threshold let
   directions 0.2 off through). A direction that only one short event excites is not identified either (leaving its
   block out leaves nothing): that is what :data:`JACKKNIFE_BLOCKS` trades against the blocks' length.
3. **The solution** is the data along the identified directions and the prior exactly along the others, ``z* =
   sum_id w_i u_i``, when every body of it is physically consistent and friction is non-negative. Otherwise it is the
   consistent ``z`` nearest to ``z*`` in units of the identified directions' deviations, the others still at the
   prior: ``z = z* + sum_id std_i v_i u_i`` with the least ``|v|^2`` subject to each free body's pseudo-inertia
   being positive semidefinite (above :data:`CONSISTENCY_MARGIN` of its prior's: strictly physical) and friction
   ``>= 0``, a linear matrix inequality (Wensing, Kim & Slotine 2018) per body: a convex problem, solved to its global
   minimum by Clarabel's interior-point method. Where the data ask for an inconsistent body (a negative mass, noise),
   the solution stops at the boundary of the consistent set and the misfit says by how much.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from .accumulate import RowFactor, qr_r
from .bodies import Body, metric, pseudo_inertia

__all__ = ["CONSISTENCY_MARGIN", "IDENTIFIED_STD", "JACKKNIFE_BLOCKS", "PRIOR_STD", "REFERENCE_RTOL", "Directions",
           "ParameterSpace", "Solution", "Subspaces", "analyse", "solve"]

PRIOR_STD = 0.5  # the prior's standard deviation per metric coordinate: a URDF trusted to about 50 %
IDENTIFIED_STD = 0.01  # a direction the data determine to this (50x tighter than the prior) is identified
#: Identified directions' deviations are taken at least this: a direction the (simulated) data fit exactly does not
#: make the solve ill-conditioned; its estimate moves by at most this, about 1 ppm of the body.
STD_FLOOR = 1e-6
#: Reference singular values (metric coordinates, random states) below this fraction of the largest are structural
#: zeros. Measured on the biped: the smallest physical one 3e-6, the largest zero 1e-16.
REFERENCE_RTOL = 1e-10
JACKKNIFE_BLOCKS = 20
CONSISTENCY_MARGIN = 1e-6  # a constrained body's pseudo-inertia stays above this fraction of its prior's


@dataclass(frozen=True)
class ParameterSpace:
    """``x = x0 + T z`` (module docstring): ``x0 (P,)``, ``T (P, Pz)``; ``bodies``, ``free`` (indices of the identified
    bodies, 10 coordinates of ``z`` each in this order), then one coordinate per friction parameter that is not
    ``fixed`` at zero (``2 n`` parameters, Coulomb then viscous by joint, if ``friction``)."""

    bodies: tuple[Body, ...]
    joints: tuple[str, ...]
    free: tuple[int, ...]
    friction: bool
    friction_scale: np.ndarray  # (2n,) s_j: N m (Coulomb), N m s / rad (viscous)
    friction_fixed: np.ndarray  # (2n,) bool: held at 0 (the data asked for a negative value)
    G: tuple[np.ndarray, ...]  # (10, 10) metric of each free body
    x0: np.ndarray
    T: np.ndarray

    @classmethod
    def build(cls, bodies: Sequence[Body], joints: Sequence[str], friction_scale: np.ndarray | None,
              friction_fixed: np.ndarray | None = None) -> ParameterSpace:
        free = tuple(i for i, b in enumerate(bodies) if b.free)
        G = tuple(metric(bodies[i].own) for i in free)
        n_pi = 10 * len(bodies)
        scale = np.zeros(0) if friction_scale is None else np.asarray(friction_scale, dtype=float)
        fixed = np.zeros(scale.size, dtype=bool) if friction_fixed is None else np.asarray(friction_fixed, bool)
        n_f = int(np.count_nonzero(~fixed))
        T = np.zeros((n_pi + scale.size, 10 * len(free) + n_f))
        for k, (i, g) in enumerate(zip(free, G, strict=True)):
            T[10 * i : 10 * i + 10, 10 * k : 10 * k + 10] = np.linalg.inv(g)
        rows = n_pi + np.flatnonzero(~fixed)
        T[rows, 10 * len(free) + np.arange(n_f)] = scale[~fixed]
        x0 = np.concatenate([np.concatenate([b.prior for b in bodies]), np.zeros(scale.size)])
        return cls(tuple(bodies), tuple(joints), free, friction_scale is not None, scale, fixed, G, x0, T)

    def with_fixed(self, fixed: np.ndarray) -> ParameterSpace:
        """The same space with the friction parameters ``fixed`` (more) held at zero."""
        return ParameterSpace.build(self.bodies, self.joints, self.friction_scale if self.friction else None,
                                    self.friction_fixed | fixed)

    @property
    def n_pi(self) -> int:
        return 10 * len(self.bodies)

    @property
    def n_z(self) -> int:
        return self.T.shape[1]

    def body_coords(self, i: int) -> np.ndarray:
        """The ``z`` indices of body ``i`` (empty if it is not free)."""
        if i not in self.free:
            return np.zeros(0, dtype=int)
        k = self.free.index(i)
        return np.arange(10 * k, 10 * k + 10)

    def friction_coords(self) -> np.ndarray:
        """The ``z`` indices of the friction parameters that are not fixed."""
        return np.arange(10 * len(self.free), self.n_z)

    def friction_coord(self, j: int) -> int | None:
        """The ``z`` index of friction parameter ``j`` (None: fixed at zero)."""
        if self.friction_fixed[j]:
            return None
        return 10 * len(self.free) + int(np.count_nonzero(~self.friction_fixed[:j]))

    def negative_friction(self, z: np.ndarray) -> np.ndarray:
        """``(2n,)`` the friction parameters that are negative at ``z``."""
        out = np.zeros(self.friction_fixed.size, dtype=bool)
        out[np.flatnonzero(~self.friction_fixed)] = z[self.friction_coords()] < 0.0
        return out

    def x(self, z: np.ndarray) -> np.ndarray:
        return self.x0 + self.T @ z


@dataclass(frozen=True)
class Subspaces:
    """Orthonormal bases ``(Pz, d)`` in ``z`` of four orthogonal subspaces that together span it (module docstring)."""

    structural: np.ndarray
    contact: np.ndarray
    unexcited: np.ndarray
    identified: np.ndarray

    def dims(self, coords: np.ndarray) -> dict[str, float]:
        """How many of the coordinates ``coords`` (of ``z``) lie in each subspace (sums to ``len(coords)``)."""
        return {name: float(np.sum(getattr(self, name)[coords] ** 2)) for name in
                ("identified", "unexcited", "contact", "structural")}

    def shares(self, g: np.ndarray) -> dict[str, float]:
        """Fractions of the functional ``g (Pz,)`` (a parameter as a function of ``z``) in each subspace."""
        n2 = float(g @ g)
        if n2 == 0:
            return {name: 0.0 for name in ("identified", "unexcited", "contact", "structural")}
        return {name: float(np.sum((getattr(self, name).T @ g) ** 2)) / n2 for name in
                ("identified", "unexcited", "contact", "structural")}


@dataclass(frozen=True)
class Directions:
    """The data's directions ``D (Pz, r)`` (orthonormal, in the candidate space), their singular values ``s``, least-
    squares estimates ``w``, deviations ``std`` (``std_jackknife``, ``std_white``) and ``identified`` flags."""

    D: np.ndarray
    s: np.ndarray
    w: np.ndarray
    std: np.ndarray
    std_jackknife: np.ndarray
    std_white: np.ndarray
    identified: np.ndarray
    sigma: float  # white-noise deviation of one row (the fit's RMS residual)

    @property
    def condition(self) -> float:
        """``s_max / s_min`` over the identified directions (1 with none)."""
        s = self.s[self.identified]
        return float(s.max() / s.min()) if s.size else 1.0


def _null_space(A: np.ndarray, n: int) -> np.ndarray:
    """``(n, d)`` orthonormal basis of the null space of ``A (rows, n)`` (relative threshold :data:`REFERENCE_RTOL`)."""
    if A.size == 0:
        return np.eye(n)
    if A.shape[0] > n:  # the same right singular vectors and values from the (n, n) R of A = Q R
        A = qr_r(A)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    r = int(np.count_nonzero(s > REFERENCE_RTOL * s[0])) if s.size and s[0] > 0 else 0
    return Vt[r:].T


def _complement(B: np.ndarray, n: int) -> np.ndarray:
    """``(n, n - d)`` orthonormal basis of the orthogonal complement of the orthonormal ``B (n, d)``."""
    if B.shape[1] == 0:
        return np.eye(n)
    Q = np.linalg.qr(B, mode="complete")[0]
    return Q[:, B.shape[1] :]


def _reference_subspaces(space: ParameterSpace, flight: np.ndarray, contact: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bases of the structural null space, the part of the contact sets' null space beyond it, and the candidate
    space (the contact sets' row space), in ``z``."""
    n = space.n_z
    structural = _null_space(flight @ space.T, n)
    hidden_all = _null_space(contact @ space.T, n)
    # the contact null space contains the structural one: its part orthogonal to it
    resid = hidden_all - structural @ (structural.T @ hidden_all)
    U, s, _ = np.linalg.svd(resid, full_matrices=False)
    d = hidden_all.shape[1] - structural.shape[1]
    hidden = U[:, : max(d, 0)] if s.size else np.zeros((n, 0))
    return structural, hidden, _complement(hidden_all, n)


def _estimate(R: np.ndarray, space: ParameterSpace, C: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares ``y`` (``z = C y``) of the factor ``R`` and its residual sum of squares."""
    M = R[:, :-1] @ space.T @ C
    c = R[:, -1] - R[:, :-1] @ space.x0
    if M.shape[0] == 0:
        return np.zeros(C.shape[1]), 0.0
    y = np.linalg.lstsq(M, c, rcond=None)[0]
    r = M @ y - c
    return y, float(r @ r)


def analyse(space: ParameterSpace, blocks: Sequence[RowFactor], flight: np.ndarray, contact: np.ndarray,
            identified_std: float = IDENTIFIED_STD) -> tuple[Subspaces, Directions]:
    """Steps 1 and 2 of the module docstring: the four subspaces and the data's directions, from the training
    ``blocks`` (contiguous in time) and the reference rows of random states without contact (``flight``) and in the
    log's contact sets (``contact``); a direction is identified when its deviation is below ``identified_std``."""
    width = space.T.shape[0] + 1
    structural, hidden, C = _reference_subspaces(space, flight, contact)
    train = RowFactor.merged(blocks, width)
    M = train.R[:, :-1] @ space.T @ C
    _, s, Vt = np.linalg.svd(M, full_matrices=False) if M.size else (np.zeros((0, 0)), np.zeros(0), np.eye(C.shape[1]))
    y, rss = _estimate(train.R, space, C)
    w = Vt @ y
    r = C.shape[1]
    dof = max(train.rows - r, 1)
    sigma = float(np.sqrt(rss / dof))
    s_full = np.concatenate([s, np.zeros(r - s.size)])
    tiny = s_full <= max(float(s_full.max(initial=0.0)), np.finfo(float).tiny) * 1e-14
    std_white = np.where(tiny, np.inf, sigma / np.where(tiny, 1.0, s_full))
    std_jk = _jackknife(space, blocks, C, Vt, width)
    std = np.maximum(np.maximum(std_white, std_jk), STD_FLOOR)
    identified = std < identified_std
    D = C @ Vt.T
    sub = Subspaces(structural, hidden, D[:, ~identified], D[:, identified])
    return sub, Directions(D, s_full, w, std, std_jk, std_white, identified, sigma)


def _jackknife(space: ParameterSpace, blocks: Sequence[RowFactor], C: np.ndarray, Vt: np.ndarray,
               width: int) -> np.ndarray:
    """Delete-one-block jackknife deviation of each direction's estimate (inf with fewer than 2 blocks of data).
    The factor without block ``k`` merges two: of the blocks before ``k`` and of those after (prefix and suffix
    factors, each one merge from the previous), ``3 K`` merges of two factors instead of ``K`` of ``K - 1``."""
    used = [b for b in blocks if b.rows]
    K = len(used)
    if K < 2:
        return np.full(Vt.shape[0], np.inf)
    before, after = [RowFactor(width)], [RowFactor(width)]
    for k in range(K - 1):
        before.append(RowFactor.merged([before[-1], used[k]], width))
        after.append(RowFactor.merged([after[-1], used[K - 1 - k]], width))
    ws = np.array([Vt @ _estimate(RowFactor.merged([before[k], after[K - 1 - k]], width).R, space, C)[0]
                   for k in range(K)])
    return np.sqrt((K - 1) / K * np.sum((ws - ws.mean(axis=0)) ** 2, axis=0))


@dataclass(frozen=True)
class Solution:
    """The consistent parameters ``x (P,)`` (``z``) and their covariance ``cov_x (P, P)`` (the identified directions'
    deviations, the prior's :data:`PRIOR_STD` along the others: a posterior); ``constrained``: the consistency
    constraint changed the data's estimate, by ``data_misfit`` (RMS of ``(u_i^T z - w_i) / std_i`` over the
    identified directions: 0 when it did not bind, much more than 1 when a body the data asked for is not physical)."""

    z: np.ndarray
    x: np.ndarray
    cov_x: np.ndarray
    data_misfit: float
    constrained: bool
    message: str


def _own_pseudo_inertias(space: ParameterSpace, z: np.ndarray) -> np.ndarray:
    """``(n_free, 4, 4)`` pseudo-inertias of the free bodies' own links at ``z``."""
    P = space.x(z)[: space.n_pi].reshape(-1, 10)
    return pseudo_inertia(np.stack([P[i] - space.bodies[i].fixed for i in space.free]).reshape(-1, 10))


def _consistent(space: ParameterSpace, z: np.ndarray) -> bool:
    """Every free body of ``x(z)`` physically consistent, and friction non-negative."""
    J = _own_pseudo_inertias(space, z)
    ok = bool(np.all(np.linalg.eigvalsh(J)[:, 0] > 0)) if len(J) else True
    return ok and bool(np.all(z[space.friction_coords()] >= 0.0))


def _svec(M: np.ndarray) -> np.ndarray:
    """Clarabel's ``PSDTriangleConeT`` vector of symmetric ``(..., n, n)``: the upper triangle column by column,
    off-diagonal entries times sqrt 2."""
    i, j = np.triu_indices(M.shape[-1])
    order = np.lexsort((i, j))  # column by column
    i, j = i[order], j[order]
    return M[..., i, j] * np.where(i == j, 1.0, np.sqrt(2.0))


def _constrained_step(space: ParameterSpace, z_star: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``u`` minimising ``|u|^2`` with ``z = z_star + B u`` physically consistent (each free body's own pseudo-
    inertia at least :data:`CONSISTENCY_MARGIN` times its prior's, friction >= 0): a convex conic problem (one 4 x 4
    semidefinite cone per body, linear inequalities) solved by Clarabel's interior-point method."""
    import clarabel

    n_u = B.shape[1]
    rows_A, rows_b, cones = [], [], []
    f = space.friction_coords()
    if f.size:
        rows_A.append(-B[f])
        rows_b.append(z_star[f])
        cones.append(clarabel.NonnegativeConeT(f.size))
    J_star = _own_pseudo_inertias(space, z_star)
    for k, i in enumerate(space.free):
        c = space.body_coords(i)
        cols = pseudo_inertia((space.T[10 * i : 10 * i + 10][:, c] @ B[c]).T)  # (n_u, 4, 4): J of each column
        J0 = pseudo_inertia(space.bodies[i].own)
        rows_A.append(-_svec(cols).T)
        rows_b.append(_svec(J_star[k] - CONSISTENCY_MARGIN * J0))
        cones.append(clarabel.PSDTriangleConeT(4))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    A = sp.csc_matrix(np.concatenate(rows_A))
    sol = clarabel.DefaultSolver(sp.identity(n_u, format="csc") * 2.0, np.zeros(n_u), A, np.concatenate(rows_b),
                                 cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise ModelError(f"the physically consistent solution was not found ({sol.status})")
    return np.asarray(sol.x)


def solve(space: ParameterSpace, dirs: Directions) -> Solution:
    """Step 3 of the module docstring. ``z* = sum_id w_i u_i`` (the data along the identified directions, the prior
    along the others) if it is physically consistent; otherwise the consistent ``z = z* + sum_id std_i v_i u_i``
    with the least ``|v|^2`` (:func:`_constrained_step`): the constraint is met by giving up fit along the identified
    directions, each in units of its deviation, and the others keep the prior exactly."""
    Did, w, std = dirs.D[:, dirs.identified], dirs.w[dirs.identified], dirs.std[dirs.identified]
    z = Did @ w
    message, constrained = "the data's estimate is physically consistent", False
    if not _consistent(space, z):
        B = Did / dirs.s[dirs.identified][None, :]
        u = _constrained_step(space, z, B)
        z = z + B @ u
        z[space.friction_coords()] = np.maximum(z[space.friction_coords()], 0.0)  # the solver's rounding
        message, constrained = "constrained to physical consistency (semidefinite program, Clarabel)", True
    misfit = float(np.sqrt(np.mean(((Did.T @ z - w) / std) ** 2))) if w.size else 0.0
    P_perp = np.eye(space.n_z) - Did @ Did.T
    cov_z = (Did * std**2) @ Did.T + PRIOR_STD**2 * P_perp  # the data's where identified, the prior's elsewhere
    cov_x = space.T @ cov_z @ space.T.T
    return Solution(z, space.x(z), cov_x, misfit, constrained, message)
