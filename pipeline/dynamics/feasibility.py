"""What a robot can do: the contact-wrench geometry (unilateral force, friction cone, centre of pressure in the
sole) and the actuator limits, as margins on arrays. The feasibility checks of a replay and the ``feasible``
force estimator (:mod:`.projection`) share this one description.

Per foot and frame, the foot's resultant wrench ``w = (f, m)`` (N, N m) is expressed in the foot's contact frame
(*local* axes: origin on the sole, ``z`` along the sole's normal; a point foot without a frame uses world axes
at its point). With ``n`` the ground's normal in the same axes (world ``+z``, the log gives no terrain normal)
and ``mu`` the Coulomb friction coefficient:

- **unilateral**: ``f_n = n . f >= 0`` - the ground pushes, never pulls;
- **friction cone** (the exact second-order Coulomb cone, not a pyramid): ``||f - f_n n|| <= mu f_n``, margin
  ``mu f_n - ||f_t||`` (N);
- **centre of pressure** of a flat foot (a sole polygon of ``K >= 3`` vertices, counter-clockwise, in the frame's
  ``x-y`` plane): ``cop = (-m_y, m_x) / f_z`` must lie in the polygon. With each edge's outward unit normal ``a_e``
  and offset ``b_e`` (``a_e . x <= b_e`` inside), the constraint ``a_e . (-m_y, m_x) <= b_e f_z`` is linear and
  homogeneous in the wrench (valid at any load, so the projection can use it); the reported margin is the signed
  distance of the CoP from the nearest edge (m, positive inside) for a foot carrying at least ``min_load_N``,
  and the moment excess divided by ``min_load_N`` below that (a lightly loaded foot with a moment is still caught);
- **limits**: ``|tau_j| <= tau_max_j`` and ``|v_j| <= v_max_j`` as the worst ratio ``max_j |x_j| / x_max_j``.

Shapes: ``F`` frames, ``k`` feet, ``K`` sole vertices. A foot not in contact carries no force: its margins are
``+inf`` (nothing to violate), so the minimum over feet is the frame's worst.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FeasibilityTolerances",
    "cop_margin",
    "friction_margin",
    "limit_ratio",
    "normal_force",
    "sole_constraints",
    "sole_halfplanes",
    "tangent_basis",
]


@dataclass(frozen=True)
class FeasibilityTolerances:
    """When a margin counts as a violation (named after their reasons; the defaults scale with the robot).

    - ``force_N``: unilateral and cone margins below ``-force_N``: far above rounding (1e-10 N) and below what a
      force sensor resolves; the replay uses 0.1 % of the robot's weight.
    - ``cop_m``: a CoP more than ``cop_m`` outside its sole (1 mm: below any sole's manufacturing tolerance).
    - ``min_load_N``: the load below which a foot's CoP is not resolved (the replay uses 1 % of the weight).
    - ``limit_ratio``: a torque or velocity above ``limit * (1 + limit_ratio)`` (a clamp at the limit itself
      passes; 1e-6 covers a float32 round trip).
    """

    force_N: float = 0.5
    cop_m: float = 1e-3
    min_load_N: float = 5.0
    limit_ratio: float = 1e-6

    @classmethod
    def for_weight(cls, weight_N: float) -> FeasibilityTolerances:
        return cls(force_N=1e-3 * weight_N, min_load_N=1e-2 * weight_N)


def normal_force(f: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``f_n = n . f`` ``(...)`` of forces ``f (..., 3)`` on normals ``n (..., 3)`` (unit)."""
    return np.einsum("...i,...i->...", f, n)


def friction_margin(f: np.ndarray, n: np.ndarray, mu: float) -> np.ndarray:
    """``mu f_n - ||f - f_n n||`` ``(...)`` (N): positive inside the Coulomb cone."""
    fn = normal_force(f, n)
    ft = f - fn[..., None] * n
    return mu * fn - np.linalg.norm(ft, axis=-1)


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """``(..., 3, 2)`` orthonormal tangent vectors of unit normals ``n (..., 3)`` (continuous near ``+-z``)."""
    helper = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    t1 = helper - normal_force(helper, n)[..., None] * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2], axis=-1)


def sole_halfplanes(sole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals ``a (K, 2)`` and offsets ``b (K,)`` of a counter-clockwise convex polygon
    ``sole (K, 2)``: a point ``x`` is inside iff ``a x <= b``."""
    sole = np.asarray(sole, dtype=float)
    edge = np.roll(sole, -1, axis=0) - sole
    a = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.einsum("ki,ki->k", a, sole)


def sole_constraints(sole: np.ndarray) -> np.ndarray:
    """Rows ``G (K + 1, 6)`` with ``G w <= 0`` for a local wrench ``w = (f, m)``: ``-f_z <= 0`` (the sole is
    pressed) and, per edge, ``a_e . (-m_y, m_x) - b_e f_z <= 0`` (the CoP inside the edge)."""
    a, b = sole_halfplanes(sole)
    G = np.zeros((len(b) + 1, 6))
    G[0, 2] = -1.0
    G[1:, 2] = -b
    G[1:, 3] = a[:, 1]  # a_y m_x
    G[1:, 4] = -a[:, 0]  # -a_x m_y
    return G


def cop_margin(w: np.ndarray, sole: np.ndarray, min_load_N: float) -> np.ndarray:
    """Signed distance ``(...)`` (m, positive inside) of the CoP of local wrenches ``w (..., 6)`` from the edges of
    ``sole (K, 2)``; the moment excess over ``max(f_z, min_load_N)`` (see the module docstring)."""
    a, b = sole_halfplanes(sole)
    moment = np.stack([-w[..., 4], w[..., 3]], axis=-1)  # cop * f_z
    load = np.maximum(w[..., 2], min_load_N)
    excess = np.einsum("ki,...i->...k", a, moment) - b * w[..., 2:3]  # (..., K): a.cop f_z - b f_z
    return -np.max(excess, axis=-1) / load


def limit_ratio(x: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Worst ``|x_j| / limit_j`` per frame ``(F,)`` of ``x (F, n)`` and the joint index ``(F,)`` it occurs at
    (``limit`` ``inf``: no limit, ratio 0)."""
    ratio = np.abs(x) / np.asarray(limit, dtype=float)
    worst = np.argmax(ratio, axis=1) if ratio.shape[1] else np.zeros(len(x), dtype=int)
    vals = np.take_along_axis(ratio, worst[:, None], axis=1)[:, 0] if ratio.shape[1] else np.zeros(len(x))
    return vals, worst
