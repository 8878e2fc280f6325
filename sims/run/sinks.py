"""Where a run goes: :class:`McapSink` records it to an MCAP log, :class:`MemorySink` keeps it in memory."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from pipeline import LogWriter
from pipeline.io.fbid_source import log_has_feedforward
from pipeline.robot.wrench import FootWrenches

from ..control.controller import ControlOutput, Reference

__all__ = ["McapSink", "MemorySink", "Sink"]


class Sink(Protocol):
    """Where a run goes (the MCAP recorder, or memory for tests).

    ``wants_predicted_forces`` is False for a sink that ignores ``out.contact_forces``: a PD-only
    controller then skips the inverse dynamics it needs only for them (see :meth:`Controller.compute`).
    """

    wants_predicted_forces: bool

    def frame(self, t_ns: int, q: np.ndarray, v: np.ndarray, ref: Reference, out: ControlOutput,
              contact_active: np.ndarray) -> None: ...

    def truth(self, t_ns: int, force: np.ndarray, position: np.ndarray, in_contact: np.ndarray) -> None: ...

    def event(self, t_ns: int, kind: str, detail: dict[str, Any]) -> None: ...


@dataclass
class MemorySink:
    """Keeps everything in lists of arrays (short runs, tests)."""

    wants_predicted_forces: ClassVar[bool] = True  # the controller's eq-17 forces, compared in tests

    t_ns: list[int] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    q_des: list[np.ndarray] = field(default_factory=list)
    v_des: list[np.ndarray] = field(default_factory=list)
    qdd_des: list[np.ndarray] = field(default_factory=list)
    tau: list[np.ndarray] = field(default_factory=list)
    tau_ff: list[np.ndarray] = field(default_factory=list)
    tau_fb: list[np.ndarray] = field(default_factory=list)
    predicted_forces: list[np.ndarray] = field(default_factory=list)
    contacts: list[tuple[str, ...]] = field(default_factory=list)
    truth_force: list[np.ndarray] = field(default_factory=list)
    truth_position: list[np.ndarray] = field(default_factory=list)
    events: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)

    def frame(self, t_ns, q, v, ref, out, contact_active) -> None:
        self.t_ns.append(t_ns)
        self.q.append(q)
        self.v.append(v)
        self.q_des.append(out.reference.q_des)
        self.v_des.append(out.reference.v_des)
        self.qdd_des.append(out.qdd_des)
        self.tau.append(out.tau)
        self.tau_ff.append(out.tau_ff)
        self.tau_fb.append(out.tau_fb)
        self.predicted_forces.append(out.contact_forces)
        self.contacts.append(out.contacts)

    def truth(self, t_ns, force, position, in_contact) -> None:
        self.truth_force.append(force)
        self.truth_position.append(position)

    def event(self, t_ns, kind, detail) -> None:
        self.events.append((t_ns, kind, detail))

    def array(self, name: str) -> np.ndarray:
        return np.array(getattr(self, name))


class McapSink:
    """Records a run to an MCAP log with :class:`pipeline.LogWriter`, with the foot wrenches as standard messages:
    the ground truth and, for a feedforward controller, its eq-17 prediction (each foot's wrench frame)."""

    wants_predicted_forces: ClassVar[bool] = False  # a PD-only controller predicts nothing (a replay recomputes it)

    def __init__(self, writer: LogWriter) -> None:
        self.writer = writer
        header = writer.header
        self.feet = FootWrenches(header.robot_spec)
        self.points = header.truth_point_names
        self.predicts = log_has_feedforward(header)  # its eq-17 forces are the model's (PD only: none)
        self._t_ns = -1
        self._q = np.zeros(header.nq)

    def frame(self, t_ns, q, v, ref, out, contact_active) -> None:
        self.writer.write_frame(t_ns, q, v, out.qdd_des, out.reference.q_des, out.reference.v_des, out.tau_ff,
                                out.tau_fb, out.tau,
                                contact_active)
        self._t_ns, self._q = t_ns, q
        if self.predicts:
            self.writer.write_wrenches(t_ns, "pred", self.feet.from_contacts(q, out.contacts, out.contact_forces))

    def truth(self, t_ns, force, position, in_contact) -> None:
        self.writer.write_truth(t_ns, force, position, in_contact)
        if t_ns == self._t_ns:  # the truth of this control frame: its wrench frames at the frame's q
            self.writer.write_wrenches(t_ns, "truth", self.feet.from_points(self._q, self.points, force, position))

    def event(self, t_ns, kind, detail) -> None:
        self.writer.write_event(t_ns, kind, detail)
