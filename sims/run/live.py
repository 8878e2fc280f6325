"""A simulation streamed live to a Rerun viewer while it runs (``fbid-sim run --connect``), batch by batch.

:class:`LiveSink` buffers ``batch_frames`` control frames and sends them as one batch (``send_columns``, never per
frame): the robot (joint transforms and base, from the URDF), the ground-truth contact-force arrows, the torques
per joint (``tau_ff`` feedforward, ``tau`` applied), the per-foot forces (``truth``, and ``pred`` the controller's
eq-17 prediction when it has a feedforward), the events as they happen; the entities and layout of a replay's
recording (:mod:`pipeline.viz.rerun`). :class:`TeeSink` feeds it beside the MCAP recorder.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline import LogHeader
from pipeline.io.fbid_source import log_has_feedforward
from pipeline.replay.columns import AXES, TRUTH, force_column, torque_column
from pipeline.robot.wrench import FootWrenches
from pipeline.viz.live import LiveViewer, LiveWriter
from pipeline.viz.series import series_from_columns

from .sinks import Sink

__all__ = ["DEFAULT_BATCH_FRAMES", "LiveSink", "TeeSink"]

DEFAULT_BATCH_FRAMES = 100  # 0.2 s of simulated time at 500 Hz: a smooth view, a few Rerun calls per batch


class LiveSink:
    """Sends a run to a :class:`~pipeline.viz.live.LiveViewer` every ``batch_frames`` frames (a :class:`Sink`)."""

    wants_predicted_forces = False  # a PD-only controller predicts nothing worth showing

    def __init__(self, header: LogHeader, viewer: LiveViewer, batch_frames: int = DEFAULT_BATCH_FRAMES) -> None:
        self.header = header
        self.writer = LiveWriter(viewer, header)
        self.feet = FootWrenches(header.robot_spec)
        self.batch_frames = batch_frames
        self.predicts = log_has_feedforward(header)
        self._points = [[i for i, p in enumerate(header.truth_point_names) if p in pts]
                        for pts in header.robot_spec.feet.values()]
        self._rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._truth: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._events: list[tuple[int, str, dict[str, Any]]] = []

    def frame(self, t_ns, q, v, ref, out, contact_active) -> None:
        if len(self._rows) >= self.batch_frames:
            self.flush()
        pred = self.feet.world_forces(out.contacts, out.contact_forces) if self.predicts else None
        self._rows.append((t_ns, q.copy(), out.tau_ff.copy(), out.tau.copy(), pred))

    def truth(self, t_ns, force, position, in_contact) -> None:
        self._truth[t_ns] = (np.array(force, dtype=float), np.array(position, dtype=float))

    def event(self, t_ns, kind, detail) -> None:
        self._events.append((t_ns, kind, dict(detail)))

    def flush(self) -> None:
        """Send the buffered frames and events (the viewer shows them at once)."""
        if not self._rows:
            return
        h = self.header
        t = np.array([r[0] for r in self._rows], dtype=np.int64)
        nan = np.full((h.n_truth_points, 3), np.nan)  # a frame without its truth (the run ended between): no arrow
        truth = [self._truth.pop(int(k), (nan, nan)) for k in t]
        force, position = np.stack([f for f, _ in truth]), np.stack([p for _, p in truth])
        columns: dict[str, np.ndarray] = {}
        for name, col in (("tau_ff", 2), ("tau", 3)):
            values = np.stack([r[col] for r in self._rows])
            for j, joint in enumerate(h.joint_names):
                columns[torque_column(name, joint)] = values[:, j]
        per_foot = {TRUTH: np.stack([force[:, idx].sum(axis=1) for idx in self._points], axis=1)}
        if self.predicts:
            per_foot["pred"] = np.stack([r[4] for r in self._rows])
        for source, f in per_foot.items():
            for i, foot in enumerate(h.robot_spec.feet):
                for a, axis in enumerate(AXES):
                    columns[force_column(source, foot, axis)] = f[:, i, a]
        q = np.stack([r[1] for r in self._rows])
        self.writer.add_series(t, q, series_from_columns(h, columns, list(per_foot)), position, force)
        self.writer.send_events(self._events)
        self._rows.clear()
        self._events.clear()

    def close(self) -> None:
        self.flush()
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


class TeeSink:
    """Every call to each of ``sinks`` (a recording to MCAP and a live view of it); predicted forces if one wants
    them."""

    def __init__(self, *sinks: Sink) -> None:
        self.sinks = sinks
        self.wants_predicted_forces = any(s.wants_predicted_forces for s in sinks)

    def frame(self, *args: Any) -> None:
        for s in self.sinks:
            s.frame(*args)

    def truth(self, *args: Any) -> None:
        for s in self.sinks:
            s.truth(*args)

    def event(self, *args: Any) -> None:
        for s in self.sinks:
            s.event(*args)
