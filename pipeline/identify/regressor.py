"""The regressor of a batch of frames projected onto the constraint-free equations (Mistry, Schaal & Yamane 2009).

The rigid-body dynamics are linear in the standard parameters ``pi`` (:mod:`.bodies`): ``M qdd + h = Y(q, v, qdd) pi``
(Pinocchio's ``computeJointTorqueRegressor``, ``(nv, 10 n_bodies)``). With joint friction ``tau_f = F_c tanh(qd /
v_s) + F_v qd`` (Coulomb, smoothed over ``v_s`` = :data:`FRICTION_SMOOTHING_RADPS`, and viscous; ``F >= 0`` per
joint) the floating-base dynamics are ``Y pi + S^T B_f(qd) phi = S^T tau + J_C^T lambda`` with ``phi = [F_c; F_v]``
and ``B_f = [diag tanh(qd / v_s), diag qd]`` ``(n, 2n)``. The rows ``S_u Q^T`` of eq 15's decomposition (``J_C^T =
Q [R; 0]``) annihilate ``J_C^T``, so

    S_u Q^T [Y, S^T B_f] x = S_u Q^T S^T tau,        x = [pi; phi]                                    (eq 15's rows)

holds without the contact forces: no force sensing, only kinematics, torques and accelerations. Per joint, the
torque error of a model is the residual ``r = A x - b`` of these equations carried to the joints by eq 15's
projector, ``e = (S_u Q^T S^T)^# r = P [Y, S^T B_f] x - P S^T tau`` with ``P = (S_u Q^T S^T)^# S_u Q^T``: the joint
torques' error in the part the model determines (with two feet down the torque is not unique: the part in the null
space of ``S_u Q^T S^T``, internal forces between the feet, is no model's to predict). In single support ``e =
tau_pred - tau`` with ``tau_pred`` the replay's ``tau_id`` plus friction.

Shapes: ``F`` frames, ``nv = n + 6``, ``P = 10 n_bodies (+ 2 n)`` parameters.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..dynamics.grouped import ContactFactorization
from ..dynamics.svd import ContactDecomposition, contact_decomposition
from ..robot.model import RobotModel

__all__ = ["FRICTION_SMOOTHING_RADPS", "ProjectedRows", "friction_columns", "null_space_rows", "projected_rows",
           "reference_rows", "torque_regressor"]

#: Velocity (rad/s) over which the Coulomb term's sign is smoothed (tanh): below it a joint is taken as sticking, where
#: the friction torque is any value in +-F_c (stiction) and no sign can be regressed on.
FRICTION_SMOOTHING_RADPS = 0.02


def torque_regressor(model: pin.Model, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """``(F, nv, 10 n_bodies)``: Pinocchio's joint-torque regressor of each frame (``Y pi = M qdd + h``)."""
    data = model.createData()
    out = np.empty((len(q), model.nv, 10 * (model.njoints - 1)))
    for i in range(len(q)):
        out[i] = pin.computeJointTorqueRegressor(model, data, q[i], v[i], qdd[i])
    return out


def friction_columns(qd: np.ndarray) -> np.ndarray:
    """``(F, n, 2n)`` ``B_f(qd) = [diag tanh(qd / v_s), diag qd]`` (module docstring) of joint velocities ``(F, n)``."""
    F, n = qd.shape
    out = np.zeros((F, n, 2 * n))
    idx = np.arange(n)
    out[:, idx, idx] = np.tanh(qd / FRICTION_SMOOTHING_RADPS)
    out[:, idx, n + idx] = qd
    return out


def null_space_rows(dec: ContactFactorization | ContactDecomposition) -> np.ndarray:
    """``(F, nv, nv)``: eq 15's ``S_u Q^T`` of each frame as its first ``nv - k`` rows (an orthonormal basis of the
    null space of ``J_C``, transposed), zero rows after them; from the decomposition the inverse dynamics used."""
    if isinstance(dec, ContactDecomposition):
        Q, rank = dec.Q.reshape(-1, *dec.Q.shape[-2:]), dec.rank.reshape(-1)
        nv = Q.shape[-1]
        out = np.zeros_like(Q)
        for k in np.unique(rank):
            sel = np.flatnonzero(rank == k)
            out[sel, : nv - k] = np.swapaxes(Q[sel][:, :, k:], -1, -2)
        return out
    out = np.zeros((int(np.prod(dec.lead)), dec.nv, dec.nv))
    for g in dec.groups:
        out[g.idx, : dec.nv - g.k] = np.swapaxes(g.N, -1, -2)
    if dec.rest.size:
        out[dec.rest] = null_space_rows(dec.rest_dec)
    return out


@dataclass(frozen=True)
class ProjectedRows:
    """A batch's constraint-free equations (module docstring): ``A (F, nv, P)`` and ``b (F, nv)`` with ``A x = b``
    (zero rows past each frame's ``nv - k``); when asked for, ``C (F, n, P)`` and ``d (F, n)`` with the joint torque
    error ``e = C x - d``."""

    A: np.ndarray
    b: np.ndarray
    C: np.ndarray | None = None
    d: np.ndarray | None = None

    def stacked(self) -> np.ndarray:
        """``(rows, P + 1)`` the non-zero rows ``[A | b]`` of every frame (``N^T`` rows are unit vectors)."""
        keep = np.any(self.A != 0.0, axis=-1) | (self.b != 0.0)
        return np.concatenate([self.A[keep], self.b[keep][:, None]], axis=1)


def projected_rows(model: pin.Model, dec: ContactFactorization | ContactDecomposition, P: np.ndarray | None,
                   q: np.ndarray, v: np.ndarray, qdd: np.ndarray, tau: np.ndarray, friction: bool) -> ProjectedRows:
    """The rows of eq 15's constraint-free equations of ``F`` frames (module docstring); ``P (F, n, nv)``: eq 15's
    projector, for the per-joint prediction rows ``C`` (None: not needed)."""
    Y = torque_regressor(model, q, v, qdd)  # (F, nv, 10 nb)
    NT = null_space_rows(dec)  # (F, nv, nv)
    A_rb = NT @ Y
    NT_j = NT[:, :, 6:]  # S_u Q^T S^T
    b = (NT_j @ tau[:, :, None])[:, :, 0]
    Bf = friction_columns(v[:, 6:]) if friction else None
    A = A_rb if Bf is None else np.concatenate([A_rb, NT_j @ Bf], axis=2)
    C = d = None
    if P is not None:
        C = P @ Y if Bf is None else np.concatenate([P @ Y, P[:, :, 6:] @ Bf], axis=2)
        d = (P[:, :, 6:] @ tau[:, :, None])[:, :, 0]
    return ProjectedRows(A, b, C, d)


def reference_rows(model: RobotModel, contact_sets: Sequence[tuple[str, ...]], friction: bool, n_states: int,
                   seed: int = 0) -> np.ndarray:
    """``(rows, P)``: the constraint-free regressor rows of ``n_states`` random states (joints uniform in their
    limits, a random base orientation, velocities and accelerations N(0, 1)) in each contact set: what any motion in
    these contacts could identify (its null space: what none can). Seeded, so the same model gives the same rows."""
    rng = np.random.default_rng(seed)
    pm = model.model
    lo = np.clip(pm.lowerPositionLimit[7:], -np.pi, np.pi)
    hi = np.clip(pm.upperPositionLimit[7:], -np.pi, np.pi)
    rows = []
    for names in contact_sets:
        q = np.zeros((n_states, pm.nq))
        q[:, :3] = rng.normal(size=(n_states, 3))
        quat = rng.normal(size=(n_states, 4))
        q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        q[:, 7:] = rng.uniform(lo, hi, size=(n_states, pm.nq - 7))
        v = rng.normal(size=(n_states, pm.nv))
        a = rng.normal(size=(n_states, pm.nv))
        fd = model.batch_dynamics(q, v, list(names))
        dec = contact_decomposition(fd.J_c)
        pr = projected_rows(pm, dec, None, q, v, a, np.zeros((n_states, pm.nv - 6)), friction)
        rows.append(pr.stacked()[:, :-1])
    return np.concatenate(rows)
