"""``fbid replay LOG --mcap OUT.mcap``: the replay's results as standard ROS 2 messages, time-aligned with the log.

``OUT.mcap`` opened together with the input log (Foxglove, PlotJuggler, ``rerun mcap convert``) shows both: every
result topic is under :data:`~pipeline.io.schema.REPLAY_NAMESPACE`, at the stamps of the control frames::

    /fbid/replay/joint_states/tau_id        sensor_msgs/msg/JointState       efforts = the eq-15/16 torques (N m)
    /fbid/replay/wrench/<source>/<foot>     geometry_msgs/msg/WrenchStamped  per force source of the replay (truth,
                                            pred, and each estimator by name: momentum, eq6, ...), foot frame
    /fbid/replay/wrench_markers/<source>    visualization_msgs/msg/MarkerArray  the same as arrows
    /fbid/replay/rosout                     rcl_interfaces/msg/Log           jump events (jump:<class>) at their
                                            stamps, the summary's key numbers at the last frame

and, so that ``OUT.mcap`` draws the robot on its own (a robot's log may have only a base pose), ``/tf`` (the base and
every moving joint, from the replayed ``q``), ``/tf_static`` and ``/robot_description``: opened with an fbid log
these hold the same transforms at the same stamps as the log's own. The replay's forces are 3-D per foot (the sum
over its contacts): the WrenchStamped torque is the moment about the frame origin where the replay knows it (the
ground truth, from its points) and NaN where it does not (the estimators' per-foot moments are not in
:class:`~.result.FrameResult`). The summary is also the metadata record ``fbid_replay`` (JSON under ``summary``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from ..io.cdr import NS_PER_S, Encoder, Layout, encode_string_message
from ..io.files import part_path, publish, remove, writing
from ..io.msgdefs import LATCHED_QOS
from ..io.schema import (
    JOINT_STATE,
    LOG_INFO,
    LOG_WARN,
    PROFILE,
    REPLAY_NAMESPACE,
    STRING,
    TF_MESSAGE,
    Topic,
)
from ..io.source import FrameBatch
from ..io.standard import ChannelTable, StandardMessages, arrow_geometry
from ..io.writer import DEFAULT_CHUNK_SIZE, LIBRARY, STANDARD_GRAVITY
from ..robot.tf import TransformTree
from ..robot.wrench import FootWrenches, wrench_frames
from .columns import TRUTH
from .context import ReplayContext
from .result import FrameResult
from .summary import ReplayEnd, json_default

__all__ = ["TAU_ID_TOPIC", "McapResultsSink"]

TAU_ID_TOPIC = f"{REPLAY_NAMESPACE}/joint_states/tau_id"
METADATA_NAME = "fbid_replay"
_JUMP_LEVELS = {"unexplained": LOG_WARN}


class McapResultsSink:
    """The replay's results as an MCAP file of standard messages (a :class:`~.sinks.Sink`; see the module)."""

    def __init__(self, ctx: ReplayContext, path: Path) -> None:
        self.ctx, self.path, self.part = ctx, path, part_path(path)
        log = ctx.log
        with writing(path):
            self._file: IO[bytes] | None = open(self.part, "wb")  # closed by close() or abort()
        try:
            w = Writer(self._file, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
            w.start(profile=PROFILE, library=LIBRARY)
            self._mcap = w
            self._channels = channels = ChannelTable(w)
            latched = {"offered_qos_profiles": LATCHED_QOS}
            channels.register(Topic.ROBOT_DESCRIPTION, STRING, latched)
            channels.register(Topic.TF, TF_MESSAGE)
            channels.register(Topic.TF_STATIC, TF_MESSAGE, latched)
            channels.register(TAU_ID_TOPIC, JOINT_STATE)
            frames = wrench_frames(log.robot)
            self._tree = TransformTree.from_model(ctx.model, {c.name: (c.link, c.offset_m) for c in frames.values()})
            self._feet = FootWrenches(log.robot, ctx.model)
            arrows = arrow_geometry(log.robot.nominal_base_height_m, ctx.model.total_mass_kg / ctx.mass_scale
                                    * STANDARD_GRAVITY)
            self._std = StandardMessages(channels.add_new, self._tree, list(frames), [c.name for c in frames.values()],
                                         arrows, namespace=REPLAY_NAMESPACE, log_name="fbid.replay")
            self._tau = Encoder(Layout(TAU_ID_TOPIC).stamp().string("", "header.frame_id")
                                .strings(log.joint_names, "name").f64_seq("position", 0).f64_seq("velocity", 0)
                                .f64_seq("effort", log.n_joints).build())
            self._last_t: int | None = None
        except BaseException:
            self.abort()
            raise

    def add(self, batch: FrameBatch, result: FrameResult) -> None:
        t_ns = result.t_ns.tolist()
        if not t_ns:
            return
        with writing(self.path):
            if self._last_t is None:
                urdf = encode_string_message(self.ctx.log.robot.urdf_xml)
                self._channels.add(Topic.ROBOT_DESCRIPTION, t_ns[0], urdf)
                self._std.tf_static(t_ns[0])
            self._frames(batch, result, t_ns)
            for t, cls, detail in result.jump_events:
                self._std.log(t, _JUMP_LEVELS.get(cls, LOG_INFO), f"jump:{cls} {json.dumps(detail, default=str)}")
        self._last_t = t_ns[-1]

    def _frames(self, batch: FrameBatch, result: FrameResult, t_ns: list[int]) -> None:
        transforms = np.concatenate(self._tree.moving(batch.q), axis=2)  # (F, 1 + k, 7)
        rotations = self._feet.rotations(batch.q)
        wrenches = {source: self._wrenches(batch, source, forces, rotations)
                    for source, forces in result.forces_N.items()}
        e, tau, std = self._tau, self._tau.views["effort"], self._std
        for k, t in enumerate(t_ns):
            stamp = divmod(t, NS_PER_S)
            std.tf(t, batch.q[k], transforms[k])
            tau[:] = result.tau_id_Nm[k]
            self._channels.add(TAU_ID_TOPIC, t, e.pack(*stamp))
            for source, w in wrenches.items():
                std.wrenches(t, source, w[k])

    def _wrenches(self, batch: FrameBatch, source: str, forces: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """``(F, n_feet, 6)``: the source's per-foot world forces in the feet's frames; the moment where known."""
        F = batch.n_frames
        out = np.full((F, forces.shape[1], 6), np.nan)
        if source == TRUTH and batch.truth_force is not None and batch.truth_position is not None:
            names = self.ctx.log.truth_point_names
            for k in range(F):
                if np.all(np.isfinite(batch.truth_force[k])):
                    out[k] = self._feet.from_points(batch.q[k], names, batch.truth_force[k], batch.truth_position[k])
            return out
        out[:, :, :3] = self._feet.forces_in_frames(batch.q, forces, rotations)
        return out

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None:
        if self._file is None:
            return
        with writing(self.path):
            if self._last_t is not None:
                err = summary.get("contact_force_error_rms_N", {})
                self._std.log(self._last_t, LOG_INFO, f"replay of {summary.get('frames')} frames: max |tau_id - "
                              f"tau_ff| {summary.get('tau_ff_max_error_Nm')} N m, per-foot force error RMS (N) "
                              + ", ".join(f"{k} {v}" for k, v in err.items()))
            self._mcap.add_metadata(METADATA_NAME, {"summary": json.dumps(summary, default=json_default)})
            self._mcap.finish()
            self._file.close()
            self._file = None
        publish(self.part, self.path)

    def abort(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            finally:
                self._file = None
        remove(self.part)
