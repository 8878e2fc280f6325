"""Inverse dynamics within the robot's limits: eq 15 where it is feasible, a small QP where it is not.

With ``k = rank J_C`` the decomposition (Mistry, Buchli & Schaal 2010; :mod:`.decomposition`) leaves the
``nv - k`` unconstrained equations ``A tau = b_u`` (``A = S_u Q^T S^T``, ``b_u = S_u Q^T (M qdd_d + h)``) and,
for any ``tau`` satisfying them, the contact forces of eq 17, affine in ``tau``:
``lambda(tau) = R^-1 S_c Q^T (M qdd_d + h - S^T tau) = lambda_b - G tau``. In double support ``A`` has fewer rows
than columns: eq 15/16 picks the (weighted) minimum-norm ``tau`` and the remaining freedom (the internal forces
between the feet) is what a bound-aware solution redistributes. :func:`bounded_inverse_dynamics` solves, in order
until one is feasible (``status``)::

    "eq15"            eq 15/16 itself, when it is within the bounds and the force limits (bit for bit);
    "redistributed"   min 1/2 tau^T W^-1 tau  s.t.  A tau = b_u,  lo <= tau <= hi,  C lambda(tau) <= d;
    "no_force_limits" the same without C lambda <= d (the torque bounds hold, a force limit does not); when A
                      tau = b_u has one solution (a single flat foot: ``rank A = n``) it is eq 15's, kept if it
                      is within the bounds: only a different ``qdd_des`` could change the forces;
    "clamped"         min 1/2 |A tau - b_u|^2 + eps/2 tau^T W^-1 tau  s.t.  lo <= tau <= hi:
                      no torque within the bounds realises qdd_d (single support at a hard touch-down), the
                      nearest one is applied and the acceleration it gives differs from qdd_d.

``W^-1 = diag(weights)`` as in eq 16 here (a small weight gives a small torque). ``C lambda <= d`` are linear
limits on the eq-17 forces, e.g. :func:`wrench_cone_rows` (unilateral normal force, friction pyramid, centre of
pressure inside the sole). The QPs are solved by proxsuite (``proxqp.dense``, box constraints).

Shapes: ``M (nv, nv)``, ``h (nv,)``, ``J_c (m, nv)``, ``qdd_des (nv,)``, bounds ``(n,)`` (N m), ``C (p, m)``,
``d (p,)``; one frame (a controller's call).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from types import ModuleType
from typing import Protocol

import numpy as np

from ..errors import InputError
from .decomposition import InverseDynamicsResult, frame_subspaces, inverse_dynamics
from .svd import DEFAULT_RANK_RTOL

__all__ = ["BOUND_TOL", "STATUSES", "BoundedResult", "ForceLimits", "LinearForceLimits", "bounded_inverse_dynamics",
           "point_cone_rows", "wrench_cone_rows"]

STATUSES = ("eq15", "redistributed", "no_force_limits", "clamped")
#: slack on the bounds and force limits when accepting eq 15 or a QP solution (N m, N): the QPs are solved to
#: 1e-9 absolute; 1e-6 keeps a solution exactly at a bound from being rejected for rounding
BOUND_TOL = 1e-6
_CLAMP_REG = 1e-8  # eps of the "clamped" least squares: picks the minimum-norm torque among equally near ones
_EPS_ABS = 1e-10  # proxsuite's absolute accuracy
_MAX_ITER = 300  # measured: the biped's feasible problems take 7-9 iterations; far more means an infeasible one

#: proxsuite's builds for a CPU's vector instructions, which its package prefers when the CPU has them
_PROXSUITE_VECTOR_BUILDS = ("proxsuite.proxsuite_pywrap_avx2", "proxsuite.proxsuite_pywrap_avx512")
_PROXSUITE_PORTABLE = "proxsuite.proxsuite_pywrap"


def _import_proxsuite() -> ModuleType:
    """proxsuite with its portable build, not the AVX2 / AVX-512 one its package picks by CPU.

    The vector builds' solutions depend on where their work buffers fall in memory: one QP of the quadruped's
    controller, solved 500 times from the same arrays between other allocations, gave 2 solutions 8e-17 apart with
    the AVX2 build and 1 with the portable one, as fast (151 against 148-255 us a solve). A simulation through the
    bounded inverse dynamics then differed from run to run of the same seed (the quadruped on terrain from 2.3 s on);
    with the portable build it is the same bit for bit. The package's pick also differs between machines with and
    without AVX-512, and the builds round differently (the portable and AVX2 solutions of that QP: 8e-17 apart).

    The vector builds are marked absent in ``sys.modules`` (``None``: an import of them raises
    ModuleNotFoundError, which proxsuite's loader takes as "not built" and tries the next; a second build loaded
    later would abort the process, nanobind refuses to register its types twice). A proxsuite imported before this
    module keeps the build it loaded, with a warning.
    """
    if "proxsuite" not in sys.modules:
        for name in _PROXSUITE_VECTOR_BUILDS:
            sys.modules.setdefault(name, None)  # type: ignore[arg-type]
    import proxsuite as loaded

    build = getattr(getattr(loaded, "_submodule", None), "__name__", _PROXSUITE_PORTABLE)
    if build != _PROXSUITE_PORTABLE:
        warnings.warn(f"proxsuite was imported before pipeline with its build {build}: the bounded inverse dynamics' "
                      "QP solutions then depend at rounding level on memory layout (import pipeline first for "
                      "results that are the same bit for bit)", RuntimeWarning, stacklevel=2)
    return loaded


proxsuite = _import_proxsuite()


@dataclass(frozen=True)
class ForceLimits:
    """Linear limits ``C lambda <= d`` on the eq-17 forces ``lambda (m,)`` of a contact set (``C (p, m)``)."""

    C: np.ndarray
    d: np.ndarray

    def __post_init__(self) -> None:
        C, d = np.asarray(self.C, dtype=float), np.asarray(self.d, dtype=float)
        if C.ndim != 2 or d.shape != (C.shape[0],):
            raise InputError(f"force limits need C (p, m) and d (p,); got {C.shape} and {d.shape}")
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "d", d)

    @property
    def n_forces(self) -> int:
        """``m``: how many eq-17 forces the rows act on."""
        return int(self.C.shape[1])

    def violation(self, forces: np.ndarray) -> float:
        """``max(C lambda - d)`` (<= 0: within the limits; 0 without rows)."""
        return float(np.max(self.C @ forces - self.d)) if self.C.shape[0] else 0.0


class LinearForceLimits(Protocol):
    """What :func:`bounded_inverse_dynamics` reads of its force limits (:class:`ForceLimits`, or one that builds
    ``C`` only when a QP needs it): ``d (p,)``, ``n_forces`` (``m``), ``violation(lambda)`` = ``max(C lambda -
    d)`` and ``C (p, m)``."""

    @property
    def C(self) -> np.ndarray: ...

    @property
    def d(self) -> np.ndarray: ...

    @property
    def n_forces(self) -> int: ...

    def violation(self, forces: np.ndarray) -> float: ...


@dataclass(frozen=True)
class BoundedResult:
    """:func:`bounded_inverse_dynamics`' solution: ``tau (n,)`` N m within the bounds, its eq-17 forces
    ``contact_forces (m,)``, which problem gave it (``status``, one of :data:`STATUSES`), the unbounded eq-15
    solution (``eq15``), ``residual`` = ``|A tau - b_u|`` (0 but for ``clamped``: how far the acceleration is
    from ``qdd_des`` in the unconstrained equations) and ``force_violation`` = ``max(C lambda - d, 0)``."""

    tau: np.ndarray
    contact_forces: np.ndarray
    status: str
    eq15: InverseDynamicsResult
    residual: float
    force_violation: float


def _within(tau: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(tau >= lo - BOUND_TOL) and np.all(tau <= hi + BOUND_TOL))


def _solve(H: np.ndarray, g: np.ndarray, A: np.ndarray | None, b: np.ndarray | None, C: np.ndarray | None,
           u: np.ndarray | None, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """proxsuite's dense QP ``min 1/2 x^T H x + g^T x  s.t.  A x = b, C x <= u, lo <= x <= hi``; None if infeasible."""
    n = H.shape[0]
    n_eq = 0 if A is None else A.shape[0]
    n_in = 0 if C is None else C.shape[0]
    qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in, box_constraints=True)
    qp.settings.eps_abs = _EPS_ABS
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = _MAX_ITER
    qp.settings.verbose = False
    l_in = None if C is None else np.full(n_in, -1e20)
    qp.init(H, g, A, b, C, l_in, u, lo, hi)
    qp.solve()
    if qp.results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
        return None
    return np.array(qp.results.x)


def bounded_inverse_dynamics(
    M: np.ndarray,
    h: np.ndarray,
    J_c: np.ndarray,
    qdd_des: np.ndarray,
    tau_lower: np.ndarray,
    tau_upper: np.ndarray,
    weights: np.ndarray | None = None,
    force_limits: LinearForceLimits | None = None,
    *,
    rtol: float = DEFAULT_RANK_RTOL,
) -> BoundedResult:
    """eq 15/16 within ``tau_lower <= tau <= tau_upper`` and ``force_limits`` (see the module docstring)."""
    lo, hi = np.asarray(tau_lower, dtype=float), np.asarray(tau_upper, dtype=float)
    res = inverse_dynamics(M, h, J_c, qdd_des, weights, rtol=rtol)
    n = res.tau.shape[0]
    if lo.shape != (n,) or hi.shape != (n,) or np.any(lo > hi) or np.isnan(lo).any() or np.isnan(hi).any():
        raise InputError(f"torque bounds must be two ({n},) vectors with lower <= upper")
    limits = force_limits if force_limits is not None and force_limits.d.shape[0] else None
    if limits is not None and limits.n_forces != J_c.shape[0]:
        raise InputError(f"force limits act on {limits.n_forces} forces, J_c has {J_c.shape[0]} rows")
    viol = 0.0 if limits is None else limits.violation(res.contact_forces)
    if _within(res.tau, lo, hi) and viol <= BOUND_TOL:
        return BoundedResult(res.tau, res.contact_forces, "eq15", res, 0.0, max(viol, 0.0))

    b = M @ qdd_des + h
    k, Vt, L, _ = frame_subspaces(np.asarray(J_c, dtype=float), rtol)  # the decomposition eq 15 used
    A, b_u = Vt[k:, 6:], Vt[k:] @ b  # the unconstrained equations A tau = b_u; lambda(tau) = L Vt_k (b - S^T tau)
    lam_b, G = L @ (Vt[:k] @ b), L @ Vt[:k, 6:]
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    H = np.diag(1.0 / w)
    g = np.zeros(n)

    tau, status = None, "clamped"
    free = n - int(res.rank_A)  # dimensions of the torques that satisfy A tau = b_u (0: eq 15 is the only one)
    if not bool(res.underactuated) and free > 0:
        if limits is not None:
            tau = _solve(H, g, A, b_u, -limits.C @ G, limits.d - limits.C @ lam_b, lo, hi)
            status = "redistributed"
        if tau is None:
            tau = _solve(H, g, A, b_u, None, None, lo, hi)
            status = "redistributed" if limits is None else "no_force_limits"
    elif not bool(res.underactuated) and _within(res.tau, lo, hi):
        tau, status = res.tau, "no_force_limits"  # nothing to redistribute (single support): eq 15 as it is
    if tau is None:
        tau = _solve(A.T @ A + _CLAMP_REG * H, -A.T @ b_u, None, None, None, None, lo, hi)
        status = "clamped"
        if tau is None:  # (a box-constrained least squares is always feasible: only a solver failure lands here)
            tau = np.clip(res.tau, lo, hi)
    tau = np.clip(tau, lo, hi)  # the solver's 1e-10 outside a bound, removed
    forces = lam_b - G @ tau
    residual = float(np.linalg.norm(A @ tau - b_u)) if status == "clamped" else 0.0
    viol = 0.0 if limits is None else max(limits.violation(forces), 0.0)
    return BoundedResult(tau, forces, status, res, residual, viol)


# ------------------------------------------------------------------------------------------------ force limits
def wrench_cone_rows(R_world_foot: np.ndarray, sole_polygon_m: np.ndarray, mu: float,
                     min_normal_N: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Limits ``C w <= d`` on a flat foot's wrench ``w = [f; m]`` (6,) at its contact frame's origin, world axes.

    In the foot frame (``f_l = R^T f``, ``m_l = R^T m``; z the sole's normal, the sole polygon ``(K, 2)``
    counter-clockwise in its x-y plane): ``f_lz >= min_normal_N`` (unilateral), ``|f_lx|, |f_ly| <= mu f_lz``
    (friction pyramid; pass ``mu / sqrt 2`` for the pyramid inside the Coulomb cone) and the centre of pressure
    ``p = (-m_ly, m_lx) / f_lz`` inside the polygon: for each edge ``a -> b``,
    ``(b - a) x (p - a) >= 0``, i.e. ``(ex ay - ey ax) f_lz - ex m_lx - ey m_ly <= 0`` with ``e = b - a``.
    Returns ``C (5 + K, 6)``, ``d (5 + K,)``.
    """
    poly = np.asarray(sole_polygon_m, dtype=float).reshape(-1, 2)
    rows = [[0, 0, -1, 0, 0, 0], [1, 0, -mu, 0, 0, 0], [-1, 0, -mu, 0, 0, 0], [0, 1, -mu, 0, 0, 0],
            [0, -1, -mu, 0, 0, 0]]
    for a, bb in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        ex, ey = bb - a
        rows.append([0, 0, ex * a[1] - ey * a[0], -ex, -ey, 0])
    C_local = np.array(rows, dtype=float)
    d = np.zeros(len(rows))
    d[0] = -min_normal_N
    Rt = np.asarray(R_world_foot, dtype=float).T
    T = np.zeros((6, 6))  # local wrench = T world wrench
    T[:3, :3] = Rt
    T[3:, 3:] = Rt
    return C_local @ T, d


def point_cone_rows(mu: float, min_normal_N: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Limits ``C f <= d`` on a point contact's force ``f`` (3,), world axes, on level ground: ``f_z >=
    min_normal_N`` and ``|f_x|, |f_y| <= mu f_z``. Returns ``C (5, 3)``, ``d (5,)``."""
    C = np.array([[0, 0, -1], [1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], dtype=float)
    d = np.zeros(5)
    d[0] = -min_normal_N
    return C, d
