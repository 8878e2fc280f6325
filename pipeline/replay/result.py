"""What the replay computes per frame: :class:`FrameResult`, arrays with names (turned into table columns only by
:mod:`.columns`). ``F`` frames, ``n`` joints, ``n_feet`` feet of the robot spec."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["JUMP_NAMES", "Feasibility", "FeasibilityEvent", "FrameResult", "JumpEvent", "Jumps"]

#: (t_ns, class, detail): a classified jump between two frames.
JumpEvent = tuple[int, str, dict[str, Any]]

#: (t_ns, "infeasible:<check>", detail): one violation episode (start, end, frames, worst value, where, source).
FeasibilityEvent = tuple[int, str, dict[str, Any]]

#: The continuity quantities, in column order (``jump_<name>``).
JUMP_NAMES = ("Q_raw", "Q_canonical", "P", "tau_Nm", "lambda_N")


@dataclass(frozen=True)
class Jumps:
    """Max absolute change between consecutive frames (``(F,)``; NaN where undefined) and its class per frame
    (``""`` or one of :data:`pipeline.dynamics.checks.JUMP_CLASSES`)."""

    Q_raw: np.ndarray  # raw Householder Q (independent rows only)
    Q_canonical: np.ndarray  # canonical_qr's range basis
    P: np.ndarray  # eq-15 projector
    tau_Nm: np.ndarray  # eq-15 torque, N m
    lambda_N: np.ndarray  # J_C^T lambda (eq 17, pred), N
    classes: np.ndarray  # (F,) object: "", contact_switch, rank_change, q_only, unexplained


@dataclass(frozen=True)
class Feasibility:
    """The feasibility checks of a batch (:mod:`pipeline.replay.feasibility`), ``(F,)`` arrays.

    ``margins[(check, source)]``: the worst margin over the feet in contact (``unilateral`` and ``cone`` in N,
    ``cop`` in m; negative: violated; NaN: no foot to check); ``where[(check, source)]``: that foot's index;
    ``torque_ratio``/``velocity_ratio``: the worst ``|x| / limit`` over the joints and ``*_joint`` its index;
    ``violated[key]`` per check (``"<check>:<source>"``, ``"torque"``, ``"velocity"``): beyond its tolerance.
    """

    margins: dict[tuple[str, str], np.ndarray]
    where: dict[tuple[str, str], np.ndarray]
    torque_ratio: np.ndarray
    torque_joint: np.ndarray
    velocity_ratio: np.ndarray
    velocity_joint: np.ndarray
    violated: dict[str, np.ndarray]


@dataclass(frozen=True)
class FrameResult:
    """The replay of one :class:`~pipeline.io.source.FrameBatch`.

    Scalars per frame ``(F,)``; ``tau_id_Nm (F, n)`` eq 15/16; ``forces_N[source] (F, n_feet, 3)`` the force
    on each foot (world, N) per source in order (``truth`` first when the log has it, then every registered
    selected source: ``pred``, then the ``--force-estimator`` names);
    ``force_error_N[source] (F,)`` ``||f_source - f_truth||`` over the
    feet (only with truth).
    """

    t_ns: np.ndarray  # int64 ns
    n_contacts: np.ndarray  # int64, active contacts
    rows_J: np.ndarray  # int64, non-zero rows of J_C
    rank_J: np.ndarray  # int64
    rank_A: np.ndarray  # int64, rank of S_u Q^T S^T
    cond_J: np.ndarray  # condition of J_C on its independent rows
    cond_A: np.ndarray  # condition of S_u Q^T S^T (inf: singular)
    underactuated: np.ndarray  # bool
    residual_eq15: np.ndarray  # || S_u Q^T (M qdd + h - S^T tau) ||
    tau_ff_error_Nm: np.ndarray  # max |tau_id - tau_ff| (NaN without a feedforward)
    Jv_norm_mps: np.ndarray  # ||J_C v||
    constraint_acc_mps2: np.ndarray  # ||J_C qdd_des + Jdot_C v||
    tau_id_Nm: np.ndarray  # (F, n)
    forces_N: dict[str, np.ndarray] = field(default_factory=dict)
    force_error_N: dict[str, np.ndarray] = field(default_factory=dict)
    jumps: Jumps | None = None
    jump_events: list[JumpEvent] = field(default_factory=list)
    moments_Nm: dict[str, np.ndarray] = field(default_factory=dict)
    tau_residual_Nm: np.ndarray | None = None
    feasibility: Feasibility | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # (F,) per-frame outputs of sources: feasible_shift_N
    estimator_s: dict[str, float] = field(default_factory=dict)  # wall time of each source on this batch, s

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])
