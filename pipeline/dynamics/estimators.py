"""Contact forces from a log without force sensors: the generalized contact force ``J_C^T lambda`` from the
logged motion and torques, projected by the orthogonal decomposition (eq 17). Plain functions on arrays,
batched over frames (``F`` frames, ``nv`` velocities, ``n = nv - 6`` joints; N, N m, s).

Every estimator below solves the same equation of motion for the contact term,

    J_C^T lambda = M(q) qdd + h(q, v) - S^T tau                                         (eq 1 of the paper)

and differs in where ``qdd`` comes from (the one quantity a log does not measure). Each gives the generalized
contact force ``r (F, nv)``; :func:`project_contact_forces` turns it into ``lambda`` (eq 17:
``lambda = R^-1 S_c Q^T r``, the minimum-norm ``lambda`` with ``J_C^T lambda = Q_c Q_c^T r``), dropping the
part of ``r`` that no contact force can produce (model error, noise, a wrong contact set).

- :func:`forward_difference_acceleration` (``eq17-diff``, the paper's): ``qdd_j = (v_{j+1} - v_j) / dt_j``.
  Exact for a simulator's semi-implicit step (the applied torque held over the control period); velocity
  noise ``sigma_v`` becomes ``sqrt(2) sigma_v / dt`` of acceleration (5e-3 rad/s at 500 Hz: 3.5 rad/s^2,
  hundreds of N). Fails on any real log.
- :func:`smoothed_acceleration` (``eq17-smooth``): ``qdd`` from the zero-phase smoothing differentiator
  (:class:`~pipeline.state.differentiate.SmoothingDifferentiator`, biweight local cubic, -3 dB at
  ``cutoff_hz``). Velocity noise is filtered; the torque enters as logged (torque noise passes one to one);
  impacts and contact switches are blurred over the window ``+-h``.
- :func:`momentum_residual` (``momentum``): never differentiates a measured velocity pointwise. The
  generalized momentum ``p = M(q) v`` obeys (with ``h = C v + g`` and ``Mdot = C + C^T``)

      dp/dt = S^T tau + J_C^T lambda - g(q) + C(q, v)^T v

  so over any interval ``p(t_b) - p(t_a) - int_a^b (S^T tau - g + C^T v) dt = int_a^b J_C^T lambda dt``: the
  contact impulse is the momentum change less the known impulses. With ``P(t) = p(t) - int_0^t beta``,
  ``beta = S^T tau - g + C^T v``, the contact force is ``dP/dt``; it is estimated by the same local-polynomial
  filter as ``eq17-smooth`` (a weighted sum ``sum_j L_ij P_j`` with ``sum_j L_ij = 0``: integrating by
  parts, the derivative falls on the window's weights, never on the data - an FIR momentum observer without
  phase lag). Compared with ``eq17-smooth`` at the same bandwidth it also filters the torque and needs no
  ``M qdd`` product of a filtered signal; it needs ``C(q, v)`` (Pinocchio's Coriolis matrix). The torque's
  impulse is ``tau_j dt_j`` (the command held over the control period, as fbid's plant applies it), ``g``
  and ``C^T v`` are integrated by the trapezoid rule. Fails like ``eq17-smooth`` at impacts (blurred over
  ``+-h``) and where the contact set is wrong (the projection then keeps the wrong part of ``r``).
- eq 6 (:func:`pipeline.dynamics.baselines.constrained_contact_forces`, ``eq6``): no measured acceleration at
  all, the rigid constrained dynamics under the applied torque; it assumes the contacts hold exactly (no
  slip, no compliance, the contact set right) and is blind to what the measured motion says.
- :mod:`pipeline.dynamics.feasibility` (``feasible``): any of the above projected onto the friction cones
  and sole polygons.
"""

from __future__ import annotations

import numpy as np

from ..state.differentiate import SmoothingDifferentiator
from .decomposition import contact_forces
from .grouped import ContactFactorization
from .svd import ContactDecomposition

__all__ = [
    "forward_difference_acceleration",
    "generalized_contact_force",
    "momentum_residual",
    "project_contact_forces",
    "smoothed_acceleration",
]

NS_PER_S = 1_000_000_000


def generalized_contact_force(M: np.ndarray, h: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``r = M qdd + h - S^T tau`` ``(F, nv)`` from ``M (F, nv, nv)``, ``h, qdd (F, nv)``, ``tau (F, n)``."""
    r = (M @ qdd[:, :, None])[:, :, 0] + h
    r[:, 6:] -= tau
    return r


def project_contact_forces(dec: ContactDecomposition | ContactFactorization, r: np.ndarray) -> np.ndarray:
    """eq 17: ``lambda (F, m)``, the minimum-norm solution of ``J_C^T lambda = Q_c Q_c^T r``."""
    return contact_forces(dec, r)[0]


def forward_difference_acceleration(t_ns: np.ndarray, v: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``qdd_j = (v_{j+1} - v_j) / (t_{j+1} - t_j)`` at the samples ``at (M,)`` of ``t_ns (N,)``, ``v (N, nv)``;
    NaN where ``j + 1`` is not in the arrays (the log's last frame)."""
    at = np.asarray(at, dtype=int)
    qdd = np.full((at.size, v.shape[1]), np.nan)
    ok = at + 1 < len(t_ns)
    j = at[ok]
    dt = (t_ns[j + 1] - t_ns[j]).astype(float) / NS_PER_S
    qdd[ok] = (v[j + 1] - v[j]) / dt[:, None]
    return qdd


def smoothed_acceleration(t_ns: np.ndarray, v: np.ndarray, differentiator: SmoothingDifferentiator,
                          at: np.ndarray) -> np.ndarray:
    """``qdd (M, nv)`` at the samples ``at`` as the first derivative of the smoothed velocities (the window's
    samples outside ``at`` are context); NaN where the window holds too few samples."""
    return differentiator(t_ns, v, orders=(1,), at=at)[0]


def momentum_impulses(t_ns: np.ndarray, tau: np.ndarray, g: np.ndarray, CTv: np.ndarray) -> np.ndarray:
    """``B (N, nv)``: ``int_{t_0}^{t_j} beta dt`` with ``beta = S^T tau - g + C^T v``, the torque held over each
    interval (``tau_j (t_{j+1} - t_j)``), ``-g + C^T v`` by the trapezoid rule; ``B_0 = 0``."""
    dt = np.diff(t_ns).astype(float) / NS_PER_S  # (N-1,)
    known = CTv - g  # (N, nv)
    step = 0.5 * (known[:-1] + known[1:]) * dt[:, None]
    step[:, 6:] += tau[:-1] * dt[:, None]
    B = np.zeros_like(known)
    np.cumsum(step, axis=0, out=B[1:])
    return B


def momentum_residual(t_ns: np.ndarray, p: np.ndarray, tau: np.ndarray, g: np.ndarray, CTv: np.ndarray,
                      differentiator: SmoothingDifferentiator, at: np.ndarray) -> np.ndarray:
    """The generalized contact force ``J_C^T lambda (M, nv)`` at the samples ``at`` from the momentum balance
    (see the module docstring): ``d/dt [p - int beta]`` by the smoothing differentiator's weights.

    Args:
        t_ns: ``(N,)`` strictly increasing stamps, integer ns (a batch with its context on both sides).
        p: ``(N, nv)`` generalized momentum ``M(q) v``.
        tau: ``(N, n)`` applied joint torques, N m (held over the interval that follows each stamp).
        g: ``(N, nv)`` generalized gravity; ``CTv``: ``(N, nv)`` ``C(q, v)^T v``.
        differentiator: the window (bandwidth) of the estimate.
        at: ``(M,)`` indices of the samples to estimate at.

    Returns:
        ``(M, nv)``; NaN where the window holds too few samples.
    """
    B = momentum_impulses(t_ns, tau, g, CTv)
    # The impulse grows with the window's length (gravity alone: m g per second), and the derivative weights
    # amplify its rounding: the same frame would differ with the window's start (a batch's) by ~1e-9 N. Its mean
    # rate over the window is taken out before the derivative and added back after (a local polynomial of degree
    # >= 1 differentiates a line exactly): the same value, differentiated from a small signal.
    span_s = (float(t_ns[-1] - t_ns[0]) / NS_PER_S) if len(t_ns) > 1 else 0.0
    rate = B[-1] / span_s if span_s > 0 else np.zeros(B.shape[1])
    line = np.outer((t_ns - t_ns[0]).astype(float) / NS_PER_S, rate)
    return differentiator(t_ns, p - (B - line), orders=(1,), at=at)[0] - rate
