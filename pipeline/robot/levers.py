"""Contact Jacobians and drifts by lever arm from one Pinocchio pass per frame, batched over frames in numpy.

Pinocchio's per-contact getters (``getFrameJacobian``, ``getFrameClassicalAcceleration``) cost a Python call each,
per contact and frame, after an ``updateFramePlacements``: 17 calls a frame for the biped's 8 sole points. Every
contact rides on a joint, and what a frame needs from Pinocchio is, once:

- the joint Jacobians ``data.J`` ``(6, nv)``, WORLD: the spatial velocity at the world origin, ``[v_o; omega]``;
- per contact-carrying joint ``j``, its placement ``oMi[j] = (R, p_j)`` and its drift ``data.a[j]`` (the spatial
  acceleration at zero ``qdd``, in the joint frame).

With a contact at ``p = p_j + r``, ``r = R r_l`` (``r_l`` its constant offset in the joint frame), all in world
axes (``LOCAL_WORLD_ALIGNED``):

- ``J_lin(p) = J_lin(p_j) - [r]_x J_ang``, ``J_lin(p_j) = J_o,lin - [p_j]_x J_ang`` (the point's velocity
  ``v_p = v_o + omega x p``), ``J_ang`` unchanged, on the columns of the joints that support ``j`` (the others
  are zero);
- the classical drift ``a_p = R a_lin + alpha x r + omega x v_p``, with ``alpha = R a_ang`` (the angular drift,
  also the angular rows of a 6-D contact frame), ``omega = J_ang v`` and ``v_p = J_lin(p) v``.

These are the formulas behind Pinocchio's getters; the results agree with them to rounding (``|p| eps``), which
``tests/pipeline/robot/test_levers.py`` checks on robots of several shapes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["JointRows", "lever_rows"]


def _cross_columns(a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``a x B[..., :, j]`` for every column ``j``: ``a (..., 3)``, ``B (..., 3, n)`` -> ``(..., 3, n)`` (the same
    values as ``np.cross`` with axis arguments, which measured 4.4x slower on a batch's ``(F, 3, n)``)."""
    a0, a1, a2 = a[..., 0, None], a[..., 1, None], a[..., 2, None]
    b0, b1, b2 = B[..., 0, :], B[..., 1, :], B[..., 2, :]
    out = np.empty(np.broadcast_shapes((*a.shape[:-1], 3, 1), B.shape))
    out[..., 0, :] = a1 * b2 - a2 * b1
    out[..., 1, :] = a2 * b0 - a0 * b2
    out[..., 2, :] = a0 * b1 - a1 * b0
    return out


class JointRows(NamedTuple):
    """The contact rows of the contacts on one joint, over frames, on that joint's supporting columns ``cols``."""

    cols: np.ndarray  # (n,) the velocity columns of the joint and its ancestors (the others are zero)
    J_lin: np.ndarray  # (F, c, 3, n) each contact point's linear rows
    J_ang: np.ndarray  # (F, 3, n) the joint's angular rows (a 6-D contact frame's last 3)
    d_lin: np.ndarray  # (F, c, 3) each point's classical drift, m/s^2
    d_ang: np.ndarray  # (F, 3) the angular drift, rad/s^2


def lever_rows(J_world: np.ndarray, H: np.ndarray, A: np.ndarray, v: np.ndarray, cols: np.ndarray,
               offsets: np.ndarray) -> JointRows:
    """:class:`JointRows` of contacts at ``offsets (c, 3)`` (m, the joint's frame) on one joint, from ``J_world (F,
    6, nv)`` (``data.J``), the joint's ``H (F, 4, 4)`` (its ``oMi``) and ``A (F, 6)`` (its ``data.a``, joint frame),
    ``v (F, nv)`` and ``cols`` (its supporting columns: the joints of ``model.supports``)."""
    J_ang = J_world[:, 3:][:, :, cols]  # (F, 3, n)
    R, p_j = H[:, :3, :3], H[:, :3, 3]
    J_lin_j = J_world[:, :3][:, :, cols] - _cross_columns(p_j, J_ang)  # at the joint origin
    vc = v[:, cols]
    omega = np.einsum("fkn,fn->fk", J_ang, vc)
    v_j = np.einsum("fkn,fn->fk", J_lin_j, vc)
    alpha = np.einsum("fik,fk->fi", R, A[:, 3:])
    a_lin = np.einsum("fik,fk->fi", R, A[:, :3])
    r = np.einsum("fik,ck->fci", R, offsets)  # (F, c, 3) lever arms, world axes
    J_lin = J_lin_j[:, None] - _cross_columns(r, J_ang[:, None])
    v_p = v_j[:, None] + np.cross(omega[:, None], r)
    d_lin = a_lin[:, None] + np.cross(alpha[:, None], r) + np.cross(omega[:, None], v_p)
    return JointRows(cols, J_lin, J_ang, d_lin, alpha)
