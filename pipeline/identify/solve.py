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
   :data:`IDENTIFIED_STD` (10x tighter than the prior's :data:`PRIOR_STD`); the others are *not excited* by this motion
   (standing still leaves every inertia unexcited), and the data is not used along them: no noise becomes parameters.
3. **The solution** minimises ``sum_id ((u_i^T z - w_i) / std_i)^2 + |P_perp z|^2 / PRIOR_STD^2`` (``P_perp``: the
   projector off the identified directions; the prior holds only where the data does not) over physically consistent
   bodies, each parametrised by log-Cholesky (:mod:`.bodies`), friction ``phi >= 0`` by bounds, with SciPy's
   trust-region least squares and the analytic Jacobian. The objective is convex in ``pi`` on the (convex) set of
   positive-definite pseudo-inertias, and log-Cholesky is a diffeomorphism onto that set, so a stationary point is the
   global minimum; where the data ask for an inconsistent body (a negative mass), the solution stops at the boundary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares, lsq_linear

from .accumulate import RowFactor
from .bodies import Body, log_cholesky, metric, pseudo_inertia

__all__ = ["IDENTIFIED_STD", "JACKKNIFE_BLOCKS", "PRIOR_STD", "REFERENCE_RTOL", "Directions", "ParameterSpace",
           "Solution", "Subspaces", "analyse", "solve"]

PRIOR_STD = 0.5  # the prior's standard deviation per metric coordinate: a URDF trusted to about 50 %
IDENTIFIED_STD = 0.05  # a direction the data determine to this (10x the prior's) is identified
#: Identified directions' deviations are taken at least this: a direction the (simulated) data fit exactly does not
#: make the solve ill-conditioned; its estimate moves by at most this, about 1 ppm of the body.
STD_FLOOR = 1e-6
#: Reference singular values (metric coordinates, random states) below this fraction of the largest are structural
#: zeros. Measured on the biped: the smallest physical one 3e-6, the largest zero 1e-16.
REFERENCE_RTOL = 1e-10
JACKKNIFE_BLOCKS = 10
MAX_EVALUATIONS = 400  # of the nonlinear solve (a body at the consistency boundary)


@dataclass(frozen=True)
class ParameterSpace:
    """``x = x0 + T z`` (module docstring): ``x0 (P,)``, ``T (P, Pz)``; ``bodies``, ``free`` (indices of the identified
    bodies, 10 coordinates of ``z`` each in this order), then ``2 n`` friction coordinates if ``friction``."""

    bodies: tuple[Body, ...]
    joints: tuple[str, ...]
    free: tuple[int, ...]
    friction: bool
    friction_scale: np.ndarray  # (2n,) s_j: N m (Coulomb), N m s / rad (viscous)
    G: tuple[np.ndarray, ...]  # (10, 10) metric of each free body
    x0: np.ndarray
    T: np.ndarray

    @classmethod
    def build(cls, bodies: Sequence[Body], joints: Sequence[str], friction_scale: np.ndarray | None) -> ParameterSpace:
        free = tuple(i for i, b in enumerate(bodies) if b.free)
        G = tuple(metric(bodies[i].own) for i in free)
        n_pi = 10 * len(bodies)
        n_f = 0 if friction_scale is None else len(friction_scale)
        T = np.zeros((n_pi + n_f, 10 * len(free) + n_f))
        for k, (i, g) in enumerate(zip(free, G, strict=True)):
            T[10 * i : 10 * i + 10, 10 * k : 10 * k + 10] = np.linalg.inv(g)
        if friction_scale is not None:
            T[n_pi:, 10 * len(free) :] = np.diag(friction_scale)
        x0 = np.concatenate([np.concatenate([b.prior for b in bodies]), np.zeros(n_f)])
        scale = np.zeros(0) if friction_scale is None else np.asarray(friction_scale, dtype=float)
        return cls(tuple(bodies), tuple(joints), free, friction_scale is not None, scale, G, x0, T)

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
        return np.arange(10 * len(self.free), self.n_z)

    def x(self, z: np.ndarray) -> np.ndarray:
        return self.x0 + self.T @ z

    def z_of_u(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``z`` and ``dz/du`` of the solver's variables ``u`` (log-Cholesky per free body, then friction ``phi``)."""
        nb = len(self.free)
        z = np.empty(self.n_z)
        dz = np.zeros((self.n_z, self.n_z))
        for k, i in enumerate(self.free):
            lc = pin.LogCholeskyParameters(u[10 * k : 10 * k + 10])
            own = np.asarray(lc.toDynamicParameters())
            z[10 * k : 10 * k + 10] = self.G[k] @ (own - self.bodies[i].own)
            dz[10 * k : 10 * k + 10, 10 * k : 10 * k + 10] = self.G[k] @ lc.calculateJacobian()
        if self.friction:
            z[10 * nb :] = u[10 * nb :] / self.friction_scale
            dz[10 * nb :, 10 * nb :] = np.diag(1.0 / self.friction_scale)
        return z, dz

    def u0(self) -> np.ndarray:
        """The solver's start: the prior (friction 0)."""
        parts = [log_cholesky(self.bodies[i].own) for i in self.free]
        return np.concatenate([*parts, np.zeros(len(self.friction_scale))])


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


def analyse(space: ParameterSpace, blocks: Sequence[RowFactor], flight: np.ndarray, contact: np.ndarray
            ) -> tuple[Subspaces, Directions]:
    """Steps 1 and 2 of the module docstring: the four subspaces and the data's directions, from the training
    ``blocks`` (contiguous in time) and the reference rows of random states without contact (``flight``) and in the
    log's contact sets (``contact``)."""
    width = space.T.shape[0] + 1
    structural, hidden, C = _reference_subspaces(space, flight, contact)
    train = RowFactor.merged(blocks, width)
    M = train.R[:, :-1] @ space.T @ C
    U, s, Vt = np.linalg.svd(M, full_matrices=False) if M.size else (np.zeros((0, 0)), np.zeros(0), np.eye(C.shape[1]))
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
    identified = std < IDENTIFIED_STD
    D = C @ Vt.T
    sub = Subspaces(structural, hidden, D[:, ~identified], D[:, identified])
    return sub, Directions(D, s_full, w, std, std_jk, std_white, identified, sigma)


def _jackknife(space: ParameterSpace, blocks: Sequence[RowFactor], C: np.ndarray, Vt: np.ndarray,
               width: int) -> np.ndarray:
    """Delete-one-block jackknife deviation of each direction's estimate (inf with fewer than 2 blocks of data)."""
    used = [b for b in blocks if b.rows]
    K = len(used)
    if K < 2:
        return np.full(Vt.shape[0], np.inf)
    ws = np.array([Vt @ _estimate(RowFactor.merged(used[:k] + used[k + 1 :], width).R, space, C)[0]
                   for k in range(K)])
    return np.sqrt((K - 1) / K * np.sum((ws - ws.mean(axis=0)) ** 2, axis=0))


@dataclass(frozen=True)
class Solution:
    """The consistent parameters ``x (P,)`` (``z``), their covariance ``cov_x (P, P)`` (the identified directions'
    deviations, the prior's :data:`PRIOR_STD` along the others: a posterior), and how the solver ended; ``data_misfit``: RMS of ``(u_i^T z - w_i) / std_i`` over the identified directions (about 1 or
    less: the constraint did not bind; much more: a body the data asked for is not physical)."""

    z: np.ndarray
    x: np.ndarray
    cov_x: np.ndarray
    data_misfit: float
    iterations: int
    converged: bool
    message: str


def _consistent(space: ParameterSpace, z: np.ndarray) -> bool:
    """Every free body of ``x(z)`` physically consistent (positive-definite own pseudo-inertia)."""
    P = space.x(z)[: space.n_pi].reshape(-1, 10)
    own = np.stack([P[i] - space.bodies[i].fixed for i in space.free]) if space.free else np.zeros((0, 10))
    return bool(np.all(np.linalg.eigvalsh(pseudo_inertia(own))[:, 0] > 0)) if len(own) else True


def _feasible_start(space: ParameterSpace, z: np.ndarray) -> np.ndarray:
    """The solver's variables ``u`` at ``t z`` for the largest ``t`` in [0, 1) (halving) whose bodies are consistent
    (the prior, ``t = 0``, is): the consistent set is convex, so the segment to the prior stays in it."""
    t = 0.9
    while t > 1e-6 and not _consistent(space, t * z):
        t *= 0.5
    zt = t * z if t > 1e-6 else np.zeros_like(z)
    x = space.x(zt)
    P = x[: space.n_pi].reshape(-1, 10)
    parts = [log_cholesky(P[i] - space.bodies[i].fixed) for i in space.free]
    return np.concatenate([*parts, np.maximum(x[space.n_pi :], 0.0)])


def solve(space: ParameterSpace, dirs: Directions) -> Solution:
    """Step 3 of the module docstring. The objective is linear least squares in ``z``: with friction bounded below by
    0 it is solved exactly (bounded-variable least squares); only if a body of that solution is not physically
    consistent is the log-Cholesky problem solved (trust-region reflective, from the consistent point nearest to it
    on the way to the prior)."""
    Did, w, std = dirs.D[:, dirs.identified], dirs.w[dirs.identified], dirs.std[dirs.identified]
    P_perp = np.eye(space.n_z) - Did @ Did.T
    W = np.concatenate([Did.T / std[:, None], P_perp / PRIOR_STD])
    target = np.concatenate([w / std, np.zeros(space.n_z)])
    n_f = len(space.friction_scale)
    lo = np.concatenate([np.full(space.n_z - n_f, -np.inf), np.zeros(n_f)])
    hi = np.full(space.n_z, np.inf)
    lin = lsq_linear(W, target, bounds=(lo, hi), method="bvls") if n_f else None
    z = lin.x if lin is not None else Did @ w
    iterations, converged, message = (int(lin.nit), bool(lin.status > 0), "linear (bounded) least squares") \
        if lin is not None else (0, True, "linear least squares")
    if not _consistent(space, z):
        def residual(u: np.ndarray) -> np.ndarray:
            return W @ space.z_of_u(u)[0] - target

        def jacobian(u: np.ndarray) -> np.ndarray:
            return W @ space.z_of_u(u)[1]

        res = least_squares(residual, _feasible_start(space, z), jac=jacobian, bounds=(lo, hi), method="trf",
                            x_scale="jac", ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=MAX_EVALUATIONS)
        z = space.z_of_u(res.x)[0]
        iterations, converged = int(res.nfev), bool(res.status > 0)
        message = f"log-Cholesky (a body at the consistency boundary): {res.message}"
    misfit = float(np.sqrt(np.mean(((Did.T @ z - w) / std) ** 2))) if w.size else 0.0
    cov_z = (Did * std**2) @ Did.T + PRIOR_STD**2 * P_perp  # the data's where identified, the prior's elsewhere
    cov_x = space.T @ cov_z @ space.T.T
    return Solution(z, space.x(z), cov_x, misfit, iterations, converged, message)
