"""The standard messages a log carries for viewers (Foxglove, RViz, PlotJuggler, ``rerun mcap convert``), written by
:class:`StandardMessages` into any MCAP writer: the TF tree, foot wrenches and their arrows, log lines.

Per control frame, on the fast path of :mod:`.cdr` (one fixed layout per topic and log, filled in place):

- ``/tf``: ``world -> base link`` and every moving joint's ``parent -> child`` link
  (:class:`~pipeline.robot.tf.TransformTree`), one TFMessage;
- per force source (``truth``, ``pred``, ``est``, ``eq6``, ...) and foot, a ``geometry_msgs/msg/WrenchStamped`` in
  the foot's wrench frame (:func:`~pipeline.robot.wrench.wrench_frames`), and one
  ``visualization_msgs/msg/MarkerArray`` with an arrow per foot from the frame origin along the force,
  ``arrow_scale_m_per_N`` long per newton (the robot's weight drawn as its standing height: the arrow of a foot
  carrying the whole robot reaches about the base);

once, at the first stamp: ``/tf_static`` (fixed joints, and the wrench frames that are not links); at any stamp:
``rcl_interfaces/msg/Log`` lines. MCAP has no latching: ``/tf_static`` and ``/robot_description`` are written at the
first stamp and their channels carry rosbag2's ``offered_qos_profiles`` of a transient-local publisher
(:data:`~.msgdefs.LATCHED_QOS`), so ``ros2 bag play`` latches them for RViz; Foxglove reads ``/tf_static`` as static
transforms and keeps the last ``/robot_description`` for its URDF layer whatever the playback time.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from mcap.writer import Writer

from ..robot.tf import TransformTree
from .cdr import CDR_LE_HEADER, NS_PER_S, Encoder, Layout, cdr_string
from .msgdefs import LATCHED_QOS, LOG, MARKER_ARRAY, WRENCH_STAMPED, MessageDefinition
from .schema import (
    FBID_NAMESPACE,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    TF_MESSAGE,
    Topic,
    wrench_markers_topic,
    wrench_topic,
)

__all__ = ["ARROW_COLORS", "ChannelTable", "StandardMessages", "arrow_geometry", "encode_log", "marker_array_layout",
           "tf_layout", "wrench_layout"]

#: Arrow colour per force source (RGBA 0-1; the colours of pipeline.viz.series.FORCE_SOURCES), others orange.
ARROW_COLORS: Mapping[str, tuple[float, float, float, float]] = {
    "truth": (0.35, 0.35, 0.35, 1.0),
    "pred": (0.12, 0.47, 0.71, 1.0),
    "est": (0.84, 0.15, 0.16, 1.0),
    "eq6": (0.58, 0.40, 0.74, 1.0),
}
_OTHER_COLOR = (1.0, 0.5, 0.05, 1.0)

#: ``add(topic, message type, t_ns, data, channel metadata)``: how StandardMessages hands a message to its writer.
AddMessage = Callable[[str, MessageDefinition, int, bytes, Mapping[str, str]], None]


class ChannelTable:
    """The channels of one ``mcap.writer.Writer``: registered up front (:meth:`register`, each schema once) or at
    their first message (:meth:`add_new`, :data:`AddMessage`); a sequence number per channel; ``log_time`` =
    ``publish_time`` = the stamp."""

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._schemas: dict[str, int] = {}
        self.ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}

    def register(self, topic: str, message: MessageDefinition, metadata: Mapping[str, str] | None = None) -> int:
        if message.name not in self._schemas:
            self._schemas[message.name] = self._writer.register_schema(message.name, SCHEMA_ENCODING, message.data)
        cid = self.ids[str(topic)] = self._writer.register_channel(str(topic), MESSAGE_ENCODING,
                                                                   self._schemas[message.name], dict(metadata or {}))
        self._sequence[str(topic)] = 0
        return cid

    def add(self, topic: str, t_ns: int, data: bytes) -> None:
        """A message on a registered channel."""
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(self.ids[topic], t_ns, data, t_ns, seq)

    def add_new(self, topic: str, message: MessageDefinition, t_ns: int, data: bytes,
                metadata: Mapping[str, str]) -> None:
        """A message; its channel is registered (with ``metadata``) at its first message."""
        if topic not in self.ids:
            self.register(topic, message, metadata)
        self.add(topic, t_ns, data)


def arrow_geometry(standing_height_m: float, weight_N: float) -> tuple[float, float]:
    """Marker arrows of a robot: (length per newton, shaft diameter) = (its height per its weight, 2 % of its height;
    0.5 m when the height is unknown)."""
    height = standing_height_m if np.isfinite(standing_height_m) and standing_height_m > 0 else 0.5
    scale = height / weight_N if np.isfinite(weight_N) and weight_N > 0 else 1e-3
    return scale, 0.02 * height


def tf_layout(topic: str, pairs: Sequence[tuple[str, str]]) -> Layout:
    """A TFMessage of ``(parent, child)`` transforms: fields ``translation_<i>`` (3), ``rotation_<i>`` (4, x y z w)
    and a stamp per transform (all set to the message's)."""
    lay = Layout(topic).u32(len(pairs), "length of transforms")
    for i, (parent, child) in enumerate(pairs):
        lay.stamp().string(parent, f"transforms[{i}].header.frame_id").string(child, f"transforms[{i}].child_frame_id")
        lay.f64_array(f"translation_{i}", 3).f64_array(f"rotation_{i}", 4)
    return lay.build()


def wrench_layout(topic: str, frame_id: str) -> Layout:
    """A WrenchStamped in ``frame_id``: fields ``force`` (3, N), ``torque`` (3, N m)."""
    lay = Layout(topic).stamp().string(frame_id, "header.frame_id")
    return lay.f64_array("force", 3).f64_array("torque", 3).build()


def marker_array_layout(topic: str, ns: str, frame_ids: Sequence[str], color: Sequence[float],
                        shaft_diameter_m: float) -> Layout:
    """A MarkerArray of one ARROW marker per frame (``ns``, id = index), from ``start_<i>`` to ``end_<i>`` (3 each,
    in that frame); every other field constant (identity pose, the colour, lifetime 0 = until replaced)."""
    lay = Layout(topic).u32(len(frame_ids), "length of markers")
    scale = (shaft_diameter_m, 2.0 * shaft_diameter_m, 3.0 * shaft_diameter_m)  # shaft, head diameter, head length
    for i, frame in enumerate(frame_ids):
        m = f"markers[{i}]"
        lay.stamp().string(frame, f"{m}.header.frame_id").string(ns, f"{m}.ns")
        lay.const("<i", (i, 0, 0), f"{m}.id, type ARROW, action ADD")
        lay.const("<d", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), f"{m}.pose").const("<d", scale, f"{m}.scale")
        lay.const("<f", tuple(color), f"{m}.color").const("<i", (0,), f"{m}.lifetime.sec")
        lay.const("<I", (0,), f"{m}.lifetime.nanosec").const("<B", (0,), f"{m}.frame_locked")
        lay.u32(2, f"length of {m}.points").f64_array(f"start_{i}", 3).f64_array(f"end_{i}", 3)
        lay.u32(0, f"length of {m}.colors").string("", f"{m}.texture_resource")
        lay.const("<i", (0,), f"{m}.texture.header.stamp.sec").const("<I", (0,), f"{m}.texture.header.stamp.nanosec")
        lay.string("", f"{m}.texture.header.frame_id").string("", f"{m}.texture.format")
        lay.u32(0, f"length of {m}.texture.data").u32(0, f"length of {m}.uv_coordinates").string("", f"{m}.text")
        lay.string("", f"{m}.mesh_resource").string("", f"{m}.mesh_file.filename")
        lay.u32(0, f"length of {m}.mesh_file.data").const("<B", (0,), f"{m}.mesh_use_embedded_materials")
    return lay.build()


def encode_log(t_ns: int, level: int, name: str, msg: str) -> bytes:
    """``rcl_interfaces/msg/Log`` in CDR (stamp, level, name, msg; file and function empty, line 0)."""
    sec, nsec = divmod(t_ns, NS_PER_S)
    out = bytearray(CDR_LE_HEADER + struct.pack("<iIB", sec, nsec, level))
    for text in (name, msg, "", ""):
        out += bytes(-(len(out) - 4) % 4)
        out += cdr_string(text)
    out += bytes(-(len(out) - 4) % 4)
    out += struct.pack("<I", 0)
    return bytes(out)


class _Wrenches:
    """The encoders of one force source: a WrenchStamped per foot and the MarkerArray."""

    def __init__(self, source: str, namespace: str, feet: Sequence[str], frames: Sequence[str], scale: float,
                 shaft_m: float) -> None:
        self.topics = [wrench_topic(source, foot, namespace) for foot in feet]
        layouts = [wrench_layout(topic, frame) for topic, frame in zip(self.topics, frames, strict=True)]
        self.encoders = [Encoder(lay) for lay in layouts]
        first = [int(lay.f64_slots(["force"])[0]) for lay in layouts]  # force then torque: 6 float64 in a row
        self.slots = [slice(i, i + 6) for i in first]
        self.markers_topic = wrench_markers_topic(source, namespace)
        markers = marker_array_layout(self.markers_topic, source, frames, ARROW_COLORS.get(source, _OTHER_COLOR),
                                      shaft_m)
        self.markers = Encoder(markers)
        self.end_slots = markers.f64_slots([f"end_{i}" for i in range(len(feet))])
        self.scale = scale
        self.metadata = {"arrow_scale_m_per_N": repr(scale)}


class StandardMessages:
    """The standard topics of one robot (see the module docstring), handed to ``add`` as CDR bytes.

    ``tree``: the robot's TF tree; ``feet``/``frames``: the feet and their wrench frames (``frame_id`` of each
    WrenchStamped); ``arrows``: marker arrow length per newton and shaft diameter (:func:`arrow_geometry`);
    ``namespace``: of the wrench topics (:data:`~.schema.FBID_NAMESPACE` for a log,
    :data:`~.schema.REPLAY_NAMESPACE` for a replay's results); ``log_name``: the Log messages' logger name.
    """

    def __init__(self, add: AddMessage, tree: TransformTree, feet: Sequence[str], frames: Sequence[str],
                 arrows: tuple[float, float], namespace: str = FBID_NAMESPACE, log_name: str = "fbid") -> None:
        self._add, self.tree = add, tree
        self.feet, self.frames = tuple(feet), tuple(frames)
        self.arrow_scale, self.shaft_m = arrows
        self.namespace, self.log_name = namespace, log_name
        tf = tf_layout(Topic.TF, list(zip(tree.parents, tree.children, strict=True)))
        self._tf = Encoder(tf)
        k = len(tree.children)
        self._tf_slots = tf.f64_slots([f"{f}_{i}" for i in range(k) for f in ("translation", "rotation")])
        self._tf_values = np.empty((k, 7))  # [translation, rotation] per transform, the order of the slots
        self._tf_out = (self._tf_values[:, :3], self._tf_values[:, 3:])
        self._wrenches: dict[str, _Wrenches] = {}
        self._static_written = False

    def tf(self, t_ns: int, q: np.ndarray, transforms: np.ndarray | None = None) -> None:
        """``/tf`` at ``q (nq,)``; ``transforms``: ``(1 + k, 7)`` [translation, quaternion] rows of
        :meth:`TransformTree.moving` already computed for it (a batch of frames at once)."""
        if transforms is None:
            self.tree.moving(q, self._tf_out)
            transforms = self._tf_values
        e = self._tf
        e.f64[self._tf_slots] = transforms.reshape(-1)
        self._add(Topic.TF, TF_MESSAGE, t_ns, e.pack(*divmod(t_ns, NS_PER_S)), {})

    def tf_static(self, t_ns: int) -> None:
        """``/tf_static`` (once; later calls do nothing)."""
        if self._static_written:
            return
        self._static_written = True
        static = self.tree.static
        lay = tf_layout(Topic.TF_STATIC, [(s.parent, s.child) for s in static])
        e = Encoder(lay)
        if static:
            e.f64[lay.f64_slots([f"{f}_{i}" for i in range(len(static)) for f in ("translation", "rotation")])] = (
                np.array([[*s.translation, *s.rotation] for s in static]).reshape(-1))
        self._add(Topic.TF_STATIC, TF_MESSAGE, t_ns, e.pack(*divmod(t_ns, NS_PER_S)),
                  {"offered_qos_profiles": LATCHED_QOS})

    def wrenches(self, t_ns: int, source: str, wrench: np.ndarray) -> None:
        """Per foot, ``wrench (n_feet, 6)`` = force (N), torque (N m) in its wrench frame, and the arrows."""
        w = self._wrenches.get(source)
        if w is None:
            w = self._wrenches[source] = _Wrenches(source, self.namespace, self.feet, self.frames, self.arrow_scale,
                                                   self.shaft_m)
        stamp = divmod(t_ns, NS_PER_S)
        for topic, e, slots, row in zip(w.topics, w.encoders, w.slots, wrench, strict=True):
            e.f64[slots] = row
            self._add(topic, WRENCH_STAMPED, t_ns, e.pack(*stamp), {})
        m = w.markers
        ends = w.scale * wrench[:, :3]
        if not math.isfinite(ends.sum()):
            ends = np.nan_to_num(ends, nan=0.0, posinf=0.0, neginf=0.0)  # no arrow where the force is undefined
        m.f64[w.end_slots] = ends.reshape(-1)
        self._add(w.markers_topic, MARKER_ARRAY, t_ns, m.pack(*stamp), w.metadata)

    def log(self, t_ns: int, level: int, msg: str, name: str | None = None) -> None:
        """An ``rcl_interfaces/msg/Log`` line on ``/rosout`` (``<namespace>/rosout`` for a replay's results)."""
        topic = Topic.ROSOUT if self.namespace == FBID_NAMESPACE else f"{self.namespace}/rosout"
        self._add(topic, LOG, t_ns, encode_log(t_ns, level, name or self.log_name, msg), {})
