"""Offline zero-phase smoothing differentiation of logged signals, on uneven stamps.

A robot's log holds positions and (noisy) velocities at 100-1000 Hz with jittery stamps. Inverse dynamics
needs accelerations; a forward difference of measured velocities amplifies their noise by ``1 / dt``
(5e-3 rad/s of noise at 500 Hz is 2.5 rad/s^2 - hundreds of newtons of contact force). This module gives the
standard offline alternative: **local polynomial regression** (Savitzky-Golay generalised to uneven stamps,
with a smooth kernel), evaluated at every sample with a window centred on it, so the estimate has no phase
lag (zero-phase) and its bandwidth is set in hertz.

At sample ``i`` with time ``t_i``, the samples ``j`` with ``|t_j - t_i| <= h`` are fitted by a polynomial of
degree ``p`` in ``u = (t_j - t_i) / h`` by weighted least squares with the biweight kernel
``w(u) = (1 - u^2)^2``::

    c = argmin sum_j w(u_j) (x_j - sum_k c_k u_j^k)^2,        d^k x / dt^k (t_i) = k! c_k / h^k

The estimate of each derivative is a linear filter of the samples, ``sum_j L_ij x_j``, whose weights
depend only on the stamps: they are computed once per frame and applied to every channel. On uniform
stamps and away from the ends this is a symmetric FIR filter (a Savitzky-Golay filter with a biweight
window): exact for polynomials up to degree ``p``, with the 0th-derivative response falling to -3 dB at
``f_c = K_p / h`` (``K_p`` from :func:`cutoff_constant`: 0.705 for ``p = 2, 3``) and its sidelobes below
-23 dB (a uniform window, the classic Savitzky-Golay, has -12 dB: more noise passes). Near the ends of
the log, and at gaps, the window is one-sided: the fit still holds, with more variance.

Assumptions and failure modes: the signal is smooth on the scale of the window (impacts and contact
switches are blurred over ``+-h``); the window holds at least ``2 p + 1`` samples (otherwise the result
is NaN for that frame); the stamps increase strictly. Units: ``t`` in seconds (or integer ns through
:class:`SmoothingDifferentiator`), derivatives in the signal's units per second^k.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "BaseMotion",
    "SmoothingDifferentiator",
    "base_motion_from_poses",
    "cutoff_constant",
    "local_polynomial_derivatives",
]

NS_PER_S = 1_000_000_000


def _biweight(u: np.ndarray) -> np.ndarray:
    return np.clip(1.0 - u * u, 0.0, None) ** 2


@functools.cache
def cutoff_constant(degree: int) -> float:
    """``K_p = f_c h``: the -3 dB frequency (Hz) of the smoother of degree ``p`` with half-width ``h = 1 s``.

    Computed from the continuous-time equivalent kernel of the biweight local polynomial (uniform stamps,
    interior): ``K_1 = 0.344``, ``K_2 = K_3 = 0.705``, ``K_4 = K_5 = 1.043``.
    """
    if degree < 1:
        raise ValueError(f"degree must be >= 1, got {degree}")
    u = np.linspace(-1.0, 1.0, 2001)
    du = u[1] - u[0]
    w = _biweight(u)
    A = np.vander(u, degree + 1, increasing=True)
    G = (A * w[:, None]).T @ A * du
    kernel = np.linalg.solve(G, (A * w[:, None]).T * du)[0]  # the 0th-derivative kernel on [-1, 1]

    def gain(f: float) -> float:
        return float(np.cos(2.0 * np.pi * f * u) @ kernel)

    lo, hi = 0.0, 0.1
    while gain(hi) > 1.0 / math.sqrt(2.0):  # the gain falls monotonically up to the first zero
        lo, hi = hi, hi + 0.1
    for _ in range(50):  # bisection to 1e-15
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gain(mid) > 1.0 / math.sqrt(2.0) else (lo, mid)
    return 0.5 * (lo + hi)


def _filter_rows(
    t: np.ndarray, idx: np.ndarray, half_width_s: float, degree: int, orders: tuple[int, ...],
    t_ns: np.ndarray | None = None,
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """The linear filters of the fit at the samples ``idx``: neighbour indices ``cols (M, W)``, one weight
    row ``(M, W)`` per order (``sum_w L[m, w] x[cols[m, w]]`` is that derivative at ``t[idx[m]]``), and
    ``ok (M,)``: the window holds at least ``2 p + 1`` samples.

    A filter depends only on its window's stamps relative to its centre, so it is computed once per run of samples
    with the same pattern of them (on a log of constant rate: one for the interior, a few for the ends and gaps)
    and shared by the run. With the integer stamps ``t_ns`` the offsets are exact integers (``u`` their
    value in seconds over ``h``), so every sample of one pattern shares its filter whatever the batch; without,
    the patterns are the float offsets ``t[j] - t[i]``, bit for bit.
    """
    lo = np.searchsorted(t, t[idx] - half_width_s, side="left")
    hi = np.searchsorted(t, t[idx] + half_width_s, side="right")
    W = int(np.max(hi - lo)) if idx.size else 0
    cols = lo[:, None] + np.arange(W)[None, :]  # (M, W) candidate neighbours
    valid = cols < hi[:, None]
    cols = np.minimum(cols, t.size - 1)
    if t_ns is None:
        offsets = t[cols] - t[idx][:, None]  # (M, W) s
        key = np.where(valid, offsets, np.inf).view(np.int64)
    else:
        off_ns = t_ns[cols] - t_ns[idx][:, None]  # exact
        key = np.where(valid, off_ns, np.iinfo(np.int64).min)
        offsets = off_ns.astype(float) / NS_PER_S
    # runs of samples with the pattern of the sample before (a constant-rate stretch is one run)
    starts = np.ones(idx.size, dtype=bool)
    starts[1:] = np.any(key[1:] != key[:-1], axis=1)
    first, inverse = np.flatnonzero(starts), np.cumsum(starts) - 1
    u = offsets[first] / half_width_s  # (P, W) the distinct patterns, in [-1, 1]
    w = np.where(valid[first], _biweight(u), 0.0)
    ok = np.count_nonzero(w > 0, axis=1) >= 2 * degree + 1
    A = u[:, :, None] ** np.arange(degree + 1)  # (P, W, p+1)
    AwT = np.swapaxes(A * w[:, :, None], 1, 2)  # (P, p+1, W)
    G = AwT @ A  # (P, p+1, p+1), positive definite where ok
    G[~ok] = np.eye(degree + 1)
    rows = np.linalg.solve(G, AwT)  # (P, p+1, W): the coefficients c = rows @ x
    L = [(rows[:, k, :] * (math.factorial(k) / half_width_s**k))[inverse] for k in orders]
    return cols, L, ok[inverse]


def _check(t: np.ndarray, n: int, half_width_s: float, degree: int, orders: tuple[int, ...]) -> None:
    if t.ndim != 1 or n != t.size:
        raise ValueError(f"t_s must be (N,) and the samples (N, ...); got {t.shape} and {n} samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t_s must increase strictly")
    if not (math.isfinite(half_width_s) and half_width_s > 0):
        raise ValueError(f"half_width_s must be > 0, got {half_width_s!r}")
    if any(k < 0 or k > degree for k in orders):
        raise ValueError(f"orders {orders} must lie in 0..degree={degree}")


def local_polynomial_derivatives(
    t_s: np.ndarray,
    x: np.ndarray,
    half_width_s: float,
    degree: int = 3,
    orders: tuple[int, ...] = (0, 1, 2),
    at: np.ndarray | None = None,
) -> tuple[np.ndarray, ...]:
    """Derivatives of ``x`` at the samples ``at`` by biweight local polynomial regression (see the module).

    Args:
        t_s: ``(N,)`` strictly increasing sample times, s.
        x: ``(N, ...)`` samples (any trailing shape: channels).
        half_width_s: window half-width ``h``, s.
        degree: polynomial degree ``p``; every order must be ``<= p``.
        orders: which derivatives to return (0 = the smoothed signal).
        at: ``(M,)`` indices of the samples to evaluate at (default: all). Samples outside ``at`` are
            context: a batch can be evaluated with its neighbours' samples for its window.

    Returns:
        one ``(M, ...)`` array per entry of ``orders``; NaN where the window holds fewer than ``2 p + 1``
        samples.
    """
    return _derivatives(np.asarray(t_s, dtype=float), None, x, half_width_s, degree, orders, at)


def _derivatives(t: np.ndarray, t_ns: np.ndarray | None, x: np.ndarray, half_width_s: float, degree: int,
                 orders: tuple[int, ...], at: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """:func:`local_polynomial_derivatives` on ``t`` (s), with the same stamps as integers ``t_ns`` if known."""
    X = np.asarray(x, dtype=float)
    _check(t, X.shape[0] if X.ndim else -1, half_width_s, degree, orders)
    idx = np.arange(t.size) if at is None else np.asarray(at, dtype=int)
    if idx.size == 0:
        return tuple(np.zeros((0, *X.shape[1:])) for _ in orders)
    cols, L, ok = _filter_rows(t, idx, half_width_s, degree, orders, t_ns)
    flat = X.reshape(t.size, -1)[cols]  # (M, W, C)
    out = []
    for Lk in L:
        val = np.einsum("mw,mwc->mc", Lk, flat)
        val[~ok] = np.nan
        out.append(val.reshape(idx.size, *X.shape[1:]))
    return tuple(out)


@dataclass(frozen=True)
class SmoothingDifferentiator:
    """The zero-phase smoothing differentiator, configured by its bandwidth.

    ``cutoff_hz`` is the -3 dB frequency of the smoothed signal; the window half-width is
    ``cutoff_constant(degree) / cutoff_hz`` (for ``p = 3``: 35 ms at 20 Hz, 25 samples at 500 Hz, each side).
    """

    cutoff_hz: float = 20.0
    degree: int = 3

    def __post_init__(self) -> None:
        if not (isinstance(self.cutoff_hz, int | float) and math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be a positive number, got {self.cutoff_hz!r}")
        if not (isinstance(self.degree, int) and 2 <= self.degree <= 5):
            raise ValueError(f"degree must be an int in 2..5 (2 for accelerations), got {self.degree!r}")

    @property
    def half_width_s(self) -> float:
        return cutoff_constant(self.degree) / self.cutoff_hz

    def __call__(self, t_ns: np.ndarray, x: np.ndarray, orders: tuple[int, ...] = (0, 1, 2),
                 at: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """:func:`local_polynomial_derivatives` on integer-ns stamps (times taken relative to the first; the window
        offsets exact, so one filter serves every sample of a constant-rate stretch)."""
        t = np.asarray(t_ns, dtype=np.int64)
        t_s = (t - t[0]).astype(float) / NS_PER_S if t.size else t.astype(float)
        return _derivatives(t_s, t, x, self.half_width_s, self.degree, orders, at)


class BaseMotion(NamedTuple):
    """Base velocity and acceleration in Pinocchio's convention (both in the base frame)."""

    linear_mps: np.ndarray  # (M, 3) R^T pdot
    angular_radps: np.ndarray  # (M, 3) omega (base frame)
    linear_acc_mps2: np.ndarray  # (M, 3) d/dt of linear_mps = R^T pddot - omega x (R^T pdot)
    angular_acc_radps2: np.ndarray  # (M, 3) d/dt of omega


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``x y z w`` (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], -1)


def _quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of unit quaternions ``x y z w`` (``angle * axis``, angle in [0, pi]), accurate at
    every angle: ``2 atan2(|v|, |w|)`` (an arccos of the trace loses accuracy near 0 and pi)."""
    q = np.where(q[..., 3:4] < 0, -q, q)  # the same rotation, w >= 0: the angle is at most pi
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = s < 1e-12
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, s))  # 2 atan2(s, w) / s -> 2 / w, w -> 1
    return v * scale[..., None]


def _rotate_inverse(q: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``R(q)^T vec`` for quaternions ``q (M, 4)`` (x y z w) and vectors ``vec (M, 3)``."""
    conj = q * np.array([-1.0, -1.0, -1.0, 1.0])
    vq = np.concatenate([vec, np.zeros((vec.shape[0], 1))], axis=1)
    return _quat_mul(_quat_mul(conj, vq), q)[:, :3]


def base_motion_from_poses(
    t_s: np.ndarray,
    position_world_m: np.ndarray,
    quat_xyzw: np.ndarray,
    half_width_s: float,
    degree: int = 3,
    at: np.ndarray | None = None,
) -> BaseMotion:
    """Base velocity and acceleration (Pinocchio's base-frame convention) from logged poses.

    Position: the world-frame polynomial derivatives ``pdot``, ``pddot``, rotated into the base frame
    (``v = R^T pdot``, ``vdot = R^T pddot - omega x v``). Orientation: at each evaluated sample ``i`` the
    window's rotations relative to it, ``r_j = log(q_i^-1 q_j)``, are fitted with the same filter; at
    ``u = 0`` ``dr/dt = omega`` (base frame) and ``d^2 r/dt^2 = omegadot`` exactly (the Jacobian of
    ``log`` near the identity is ``I + [r]/2 + O(r^2)``, and ``omega x omega = 0``).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(position_world_m, dtype=float)
    quat = np.asarray(quat_xyzw, dtype=float)
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    _check(t, p.shape[0], half_width_s, degree, (0, 1, 2))
    idx = np.arange(t.size) if at is None else np.asarray(at, dtype=int)
    cols, (L1, L2), ok = _filter_rows(t, idx, half_width_s, degree, (1, 2))
    pd = np.einsum("mw,mwc->mc", L1, p[cols])
    pdd = np.einsum("mw,mwc->mc", L2, p[cols])
    conj = quat[idx] * np.array([-1.0, -1.0, -1.0, 1.0])
    rel = _quat_log(_quat_mul(conj[:, None, :], quat[cols]))  # (M, W, 3): window relative to sample i
    omega = np.einsum("mw,mwc->mc", L1, rel)
    omegad = np.einsum("mw,mwc->mc", L2, rel)
    qi = quat[idx]
    v_lin = _rotate_inverse(qi, pd)
    a_lin = _rotate_inverse(qi, pdd) - np.cross(omega, v_lin)
    for arr in (v_lin, omega, a_lin, omegad):
        arr[~ok] = np.nan
    return BaseMotion(v_lin, omega, a_lin, omegad)
