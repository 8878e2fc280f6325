"""What the replay computes per frame: :class:`FrameResult`, arrays with names (turned into table columns only by
:mod:`.columns`). ``F`` frames, ``n`` joints, ``n_feet`` feet of the robot spec."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Self, overload

import numpy as np

__all__ = ["JUMP_NAMES", "EventArrays", "Feasibility", "FeasibilityEvent", "FrameResult", "JumpEvent", "JumpEvents",
           "Jumps"]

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


class EventArrays(Sequence[tuple[int, str, dict[str, Any]]]):
    """Events kept as arrays (:class:`JumpEvents`, :class:`~.feasibility.FeasibilityEvents`): a ``Sequence`` whose
    items (``(t_ns, kind, detail)``) are built when read; equal to the list of the same events."""

    __slots__ = ()

    def _event(self, i: int) -> tuple[int, str, dict[str, Any]]:
        raise NotImplementedError

    def _select(self, s: slice) -> Self:
        raise NotImplementedError

    @overload
    def __getitem__(self, i: int) -> tuple[int, str, dict[str, Any]]: ...

    @overload
    def __getitem__(self, i: slice) -> Self: ...

    def __getitem__(self, i: int | slice) -> tuple[int, str, dict[str, Any]] | Self:
        return self._select(i) if isinstance(i, slice) else self._event(i)

    def __iter__(self) -> Iterator[tuple[int, str, dict[str, Any]]]:
        for i in range(len(self)):
            yield self[i]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, EventArrays | list | tuple):
            return list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({len(self)} events)"


class JumpEvents(EventArrays):
    """The jump events of a replay, kept as arrays: the stamp, the class and the :data:`JUMP_NAMES` values (NaN
    stored as 0, as the events report them) of each frame whose jump is classified, 56 B an event (the class
    names are shared); a :data:`JumpEvent` is built only when one is read.

    A stepping log has about one event in 14 frames; as tuples of a dict and five floats they cost ~130 B each
    in Python objects, scattered over the heap between the batches' arrays (a 10-minute log: ~20k events).
    """

    __slots__ = ("classes", "t_ns", "values")

    def __init__(self, t_ns: np.ndarray, classes: np.ndarray, values: np.ndarray) -> None:
        self.t_ns, self.classes, self.values = t_ns, classes, values

    @classmethod
    def of(cls, t_ns: np.ndarray, jumps: Jumps) -> JumpEvents:
        """The events of a batch: its frames with a class."""
        i = np.flatnonzero(jumps.classes != "")
        values = np.nan_to_num(np.stack([getattr(jumps, name)[i] for name in JUMP_NAMES], axis=1))
        return cls(np.asarray(t_ns, dtype=np.int64)[i], np.asarray(jumps.classes[i], dtype=object), values)

    @classmethod
    def empty(cls) -> JumpEvents:
        return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=object), np.zeros((0, len(JUMP_NAMES))))

    @classmethod
    def concat(cls, parts: Sequence[JumpEvents]) -> JumpEvents:
        if not parts:
            return cls.empty()
        return cls(np.concatenate([p.t_ns for p in parts]), np.concatenate([p.classes for p in parts]),
                   np.concatenate([p.values for p in parts]))

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def _select(self, s: slice) -> JumpEvents:
        return JumpEvents(self.t_ns[s], self.classes[s], self.values[s])

    def _event(self, i: int) -> JumpEvent:
        row = self.values[i].tolist()
        return (int(self.t_ns[i]), str(self.classes[i]),
                {f"jump_{name}": value for name, value in zip(JUMP_NAMES, row, strict=True)})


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
    feet (only with truth); on a robot's log with efforts, ``tau_residual_Nm = tau - tau_id`` and its part
    ``tau_model_residual_Nm`` that no torque consistent with the dynamics has
    (:func:`~pipeline.replay.steps.torque_residuals`).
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
    jump_events: JumpEvents = field(default_factory=JumpEvents.empty)
    moments_Nm: dict[str, np.ndarray] = field(default_factory=dict)
    tau_residual_Nm: np.ndarray | None = None  # (F, n) tau - tau_id (a robot's log with efforts)
    tau_model_residual_Nm: np.ndarray | None = None  # (F, n) the part of tau no dynamics-consistent torque has
    feasibility: Feasibility | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # (F,) per-frame outputs of sources: feasible_shift_N
    estimator_s: dict[str, float] = field(default_factory=dict)  # wall time of each source on this batch, s

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])
