"""Fixed byte layouts of ROS messages, compiled from a message definition and one message: batch decoding with
one ``numpy.frombuffer`` instead of a Python object per message.

A topic whose strings and sequence lengths never change (a ``JointState`` of the same joints, an ``Imu`` of one
frame) has one byte layout. :func:`compile_layout` walks the message definition (``rosbags``' typestore field
definitions) with a first message in hand: its strings and sequence lengths become constant bytes, its numbers
variable fields of a structured dtype. Two serializations:

- ROS 2 CDR (XCDR1, little endian): a 4-byte encapsulation header, each primitive aligned to its size relative to
  the byte after that header, ``uint32`` lengths, strings with their NUL counted; a sequence of 0 elements has no
  padding after its length (serializers align per element);
- ROS 1: no header, no alignment, strings without NUL.

:class:`TopicDecoder` decodes a batch: the messages of each known layout (same size, every constant byte checked)
at once; a message of another layout (the names reordered, a frame id changed) gets a layout of its own, up to
:data:`MAX_LAYOUTS` per topic, then the generic decoder. Measured on the biped's 16-joint ``JointState`` (3314
messages, while another job loaded both cores): 125k messages/s in CDR and 284k in ROS 1, against 8k and 22k
for ``rosbags``' generic decoder (13-15x).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import LogFormatError
from ..cdr import Layout

__all__ = ["MAX_LAYOUTS", "Group", "MessageLayout", "TopicDecoder", "compile_layout"]

#: ROS primitive -> (numpy dtype, size)
_PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "int8": ("i1", 1), "uint8": ("u1", 1),
    "int16": ("<i2", 2), "uint16": ("<u2", 2), "int32": ("<i4", 4), "uint32": ("<u4", 4), "int64": ("<i8", 8),
    "uint64": ("<u8", 8), "float32": ("<f4", 4), "float64": ("<f8", 8),
}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags' Nodetype values
MAX_LAYOUTS = 8


class MessageLayout(Layout):
    """The bytes of one message shape: constant bytes (``template`` at ``const_index``) and variable fields (a
    structured ``dtype`` whose fields are dotted paths such as ``header.stamp.sec`` or ``position``); built like
    fbid's own :class:`~pipeline.io.cdr.Layout`, for either serialization."""

    def __init__(self, cdr: bool) -> None:
        super().__init__("")
        self.cdr = cdr
        if not cdr:
            self._buf, self._labels = bytearray(), []

    def align(self, size: int) -> None:
        if self.cdr:
            self._align(size)

    def put_u32(self, value: int) -> None:
        self.align(4)
        self._const(struct.pack("<I", value), "length")

    def put_string(self, value: str) -> None:
        data = value.encode()
        if self.cdr:
            self.put_u32(len(data) + 1)
            self._const(data + b"\x00", "string")
        else:
            self.put_u32(len(data))
            self._const(data, "string")

    def var(self, path: str, typ: str, count: int, value: Any = None) -> None:
        """A primitive (``count == 0``) or ``count`` of them (nothing for an empty array)."""
        dtype, size = _PRIMITIVES[typ]
        if count == 0 and path.endswith("]"):
            return
        self.align(size)
        self._var(path.removesuffix("[]"), dtype, count, size)

    def matching(self, rows: np.ndarray) -> np.ndarray:
        """``(B,)`` which rows ``(B, size)`` of raw bytes have every constant byte of this layout."""
        return np.all(rows[:, self.const_index] == self.const_bytes, axis=1)

    def fields(self, raw: bytes, n: int) -> dict[str, np.ndarray]:
        rec = np.frombuffer(raw, dtype=self.dtype, count=n)
        return {name: rec[name].copy() for name in rec.dtype.names or ()}


class _Collector(MessageLayout):
    """The walk of :func:`compile_layout` collecting a decoded message's numbers (the generic path)."""

    def __init__(self) -> None:
        super().__init__(cdr=False)
        self.arrays: dict[str, np.ndarray] = {}

    def var(self, path: str, typ: str, count: int, value: Any = None) -> None:
        if count == 0 and path.endswith("]"):
            return
        self.arrays[path.removesuffix("[]")] = np.asarray(value, dtype=_PRIMITIVES[typ][0])[None]


def _walk(out: MessageLayout, fielddefs: Any, msgtype: str, msg: Any, path: str) -> None:
    for name, (node, desc) in fielddefs[msgtype][1]:
        value = getattr(msg, name)
        p = f"{path}{name}"
        if node == _BASE:
            typ = desc[0]
            if typ == "string":
                out.put_string(value)
            else:
                out.var(p, typ, 0, value)
        elif node == _NAME:
            _walk(out, fielddefs, desc, value, p + ".")
        else:
            (sub_node, sub_desc), _ = desc
            if node == _SEQUENCE:
                out.put_u32(len(value))
            _elements(out, fielddefs, sub_node, sub_desc, value, p)


def _elements(out: MessageLayout, fielddefs: Any, node: int, desc: Any, values: Sequence[Any], path: str) -> None:
    if node == _BASE and desc[0] != "string":
        out.var(path + "[]", desc[0], len(values), values)
    elif node == _BASE:
        for v in values:
            out.put_string(v)
    else:
        for i, v in enumerate(values):
            _walk(out, fielddefs, desc, v, f"{path}.{i}.")


def compile_layout(fielddefs: Any, msgtype: str, msg: Any, cdr: bool) -> MessageLayout:
    """The layout of messages shaped like ``msg`` (a decoded message of ``msgtype``)."""
    layout = MessageLayout(cdr)
    _walk(layout, fielddefs, msgtype, msg, "")
    layout.build()
    return layout


@dataclass(frozen=True)
class Group:
    """Messages of one layout within a batch: their positions ``index (G,)``, the message the layout was compiled
    from (``first``: its strings and lengths hold for the group) and the numeric fields by path (``(G,)`` or
    ``(G, count)``)."""

    index: np.ndarray
    first: Any
    arrays: dict[str, np.ndarray]


class TopicDecoder:
    """Decodes batches of one topic's raw messages into :class:`Group` s (see the module docstring)."""

    def __init__(self, topic: str, msgtype: str, fielddefs: Any, deserialize: Callable[[bytes], Any], cdr: bool,
                 source: str) -> None:
        self.topic, self.msgtype, self.fielddefs, self.cdr, self.source = topic, msgtype, fielddefs, cdr, source
        self._deserialize = deserialize
        self.layouts: list[tuple[MessageLayout, Any]] = []
        self.generic_messages = 0  # decoded one by one (more layouts than MAX_LAYOUTS)

    def _generic(self, raw: bytes) -> Any:
        try:
            return self._deserialize(raw)
        except Exception as err:  # rosbags raises several types for a malformed message
            raise LogFormatError(f"{self.source}: a {self.topic} message ({self.msgtype}) cannot be decoded: "
                                 f"{' '.join(str(err).split()) or type(err).__name__}") from err

    def _learn(self, raw: bytes) -> tuple[MessageLayout, Any] | None:
        """A layout compiled from ``raw`` (None if the compiled layout does not reproduce it)."""
        msg = self._generic(raw)
        try:
            layout = compile_layout(self.fielddefs, self.msgtype, msg, self.cdr)
        except (KeyError, AttributeError, TypeError, ValueError, struct.error):
            return None
        if layout.size != len(raw) or not layout.matching(np.frombuffer(raw, np.uint8)[None, :])[0]:
            return None
        return layout, msg

    def decode(self, raws: Sequence[bytes]) -> list[Group]:
        n = len(raws)
        sizes = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
        left = np.ones(n, dtype=bool)
        groups: list[Group] = []
        tried = 0
        while left.any():
            if tried < len(self.layouts):
                layout, first = self.layouts[tried]
                tried += 1
            elif len(self.layouts) < MAX_LAYOUTS:
                learned = self._learn(raws[int(np.argmax(left))])
                if learned is None:
                    break
                self.layouts.append(learned)
                continue
            else:
                break
            cand = np.flatnonzero(left & (sizes == layout.size))
            if cand.size == 0:
                continue
            raw = b"".join([raws[int(i)] for i in cand])
            rows = np.frombuffer(raw, dtype=np.uint8).reshape(cand.size, layout.size)
            ok = layout.matching(rows)
            if not ok.any():
                continue
            idx = cand[ok]
            raw_ok = raw if ok.all() else b"".join([raws[int(i)] for i in idx])
            groups.append(Group(idx, first, layout.fields(raw_ok, idx.size)))
            left[idx] = False
        for i in np.flatnonzero(left):  # one by one, by the generic decoder
            msg = self._generic(raws[int(i)])
            collector = _Collector()
            _walk(collector, self.fielddefs, self.msgtype, msg, "")
            groups.append(Group(np.array([i]), msg, collector.arrays))
            self.generic_messages += 1
        return groups
