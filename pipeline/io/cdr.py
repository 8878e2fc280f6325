"""The fixed-layout CDR codec of the log's messages (``ros2msg`` schemas, ``cdr`` encoding).

Messages are CDR (XCDR1, little endian): the 4-byte encapsulation header ``00 01 00 00``, then the fields,
each primitive aligned to its size *relative to the byte after that header*, ``uint32`` length prefixes for
sequences and strings (a string's length counts its trailing NUL), no padding after the last field. Within one
log every string and sequence length is fixed by the header (names, n, nq, nv, contacts, truth points), so each
per-frame message has one byte layout (:class:`Layout`): the writer fills a template in place (2.3 us per
ControlFrame against 77 us for ``mcap_ros2``'s generic serializer, same bytes) and the reader decodes a whole
batch with one ``numpy.frombuffer`` on a structured dtype (1.7 us per message against 47 us), after checking
every constant byte (lengths, strings, padding) against the template: the measured reason this codec is ours.
A float64 sequence of length 0 has no alignment padding after its length (the serializer aligns per element):
:class:`Layout` does the same.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from ..errors import LogFormatError
from .schema import LogHeader, Topic

__all__ = [
    "CDR_LE_HEADER",
    "NS_PER_S",
    "Encoder",
    "Layout",
    "cdr_string",
    "decode_event",
    "encode_event",
    "encode_string_message",
    "layouts",
]

CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation kind CDR_LE, options 0
NS_PER_S = 1_000_000_000
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_FEW_STAMPS = 8  # up to this many stamps in a message, one struct call each; beyond, one numpy assignment


class Layout:
    """Byte layout of a CDR message whose strings and sequence lengths are fixed for a whole log.

    Build it field by field in definition order; offsets are absolute (from the encapsulation
    header), alignment is relative to the byte after it. The constant bytes (header, lengths,
    strings, padding) form :attr:`template`; the variable fields are fields of :attr:`dtype`.
    """

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self._buf = bytearray(CDR_LE_HEADER)
        self._labels: list[str] = ["encapsulation header"] * 4  # per constant byte, for error messages
        self._fields: list[tuple[str, int, str, int]] = []  # name, offset, base dtype, count (0 = scalar)
        self._variable: list[tuple[int, int]] = []
        self.empty: dict[str, tuple[str, int]] = {}  # zero-length array fields: name -> (dtype, 0)
        self.stamp_offsets: list[int] = []  # every builtin_interfaces/Time field (the Encoder writes them all)

    # ------------------------------------------------------------------ building
    def _align(self, size: int) -> None:
        pad = -(len(self._buf) - 4) % size
        self._buf += bytes(pad)
        self._labels += ["padding"] * pad

    def _const(self, data: bytes, label: str) -> None:
        self._buf += data
        self._labels += [label] * len(data)

    def _var(self, name: str, base: str, count: int, size: int) -> None:
        start = len(self._buf)
        self._fields.append((name, start, base, count))
        nbytes = size * max(count, 1)
        self._variable.append((start, start + nbytes))
        self._buf += bytes(nbytes)
        self._labels += [""] * nbytes

    def u32(self, value: int, label: str) -> Layout:
        self._align(4)
        self._const(struct.pack("<I", value), label)
        return self

    def string(self, value: str, label: str) -> Layout:
        data = value.encode()
        self.u32(len(data) + 1, f"length of {label}")
        self._const(data + b"\x00", label)
        return self

    def strings(self, values: Sequence[str], label: str) -> Layout:
        self.u32(len(values), f"length of {label}")
        for v in values:
            self.string(v, label)
        return self

    def stamp(self) -> Layout:
        """A ``builtin_interfaces/Time``; fields ``sec``, ``nanosec`` (the i-th later one ``sec_<i>``,
        ``nanosec_<i>``: a TFMessage has one per transform). :meth:`Encoder.pack` writes every stamp."""
        self._align(4)
        suffix = f"_{len(self.stamp_offsets)}" if self.stamp_offsets else ""
        self.stamp_offsets.append(len(self._buf))
        self.stamp_offset = self.stamp_offsets[0]
        self._var("sec" + suffix, "<i4", 0, 4)
        self._var("nanosec" + suffix, "<u4", 0, 4)
        return self

    def const(self, fmt: str, values: Sequence[float] | Sequence[int], label: str) -> Layout:
        """Constant primitives (``struct`` format ``fmt`` of one type: ``<i``, ``<I``, ``<f``, ``<d``, ``<B``),
        aligned to their size: fields of a message that never change within a log (a marker's type and colour)."""
        size = struct.calcsize(fmt)
        self._align(size)
        self._const(struct.pack(fmt[0] + fmt[1:] * len(values), *values), label)
        return self

    def f64_slots(self, names: Sequence[str]) -> np.ndarray:
        """Indices of the float64 fields ``names`` (concatenated, in order) in :attr:`Encoder.f64`, the float64 view
        of a message from byte 4: one fancy-indexed assignment fills many fields."""
        offsets = {name: (offset, count) for name, offset, base, count in self._fields if base == "<f8"}
        return np.concatenate([(offsets[n][0] - 4) // 8 + np.arange(max(offsets[n][1], 1)) for n in names]).astype(
            np.intp)

    def f64_array(self, name: str, count: int) -> Layout:
        """``count`` float64 without a length prefix (fixed-size fields such as a Vector3)."""
        if count == 0:
            self.empty[name] = ("<f8", 0)
            return self
        self._align(8)
        self._var(name, "<f8", count, 8)
        return self

    def f64_seq(self, name: str, count: int) -> Layout:
        self.u32(count, f"length of {name}")
        return self.f64_array(name, count)

    def u8_seq(self, name: str, count: int) -> Layout:
        self.u32(count, f"length of {name}")
        if count == 0:
            self.empty[name] = ("u1", 0)
            return self
        self._var(name, "u1", count, 1)
        return self

    def build(self) -> Layout:
        self.size = len(self._buf)
        self.template = bytes(self._buf)
        self.dtype = np.dtype(
            {
                "names": [f[0] for f in self._fields],
                "formats": [(f[2], (f[3],)) if f[3] else f[2] for f in self._fields],
                "offsets": [f[1] for f in self._fields],
                "itemsize": self.size,
            }
        )
        mask = np.ones(self.size, dtype=bool)
        for a, b in self._variable:
            mask[a:b] = False
        self.const_index = np.flatnonzero(mask)
        self.const_bytes = np.frombuffer(self.template, dtype=np.uint8)[self.const_index]
        return self

    # ------------------------------------------------------------------ decoding
    def decode(self, payloads: Sequence[bytes], log_times: Sequence[int], source: str) -> dict[str, np.ndarray]:
        """Fields of ``B`` messages as arrays ``(B,)`` or ``(B, count)``, after checking every constant byte."""
        n = len(payloads)
        for i, p in enumerate(payloads):
            if len(p) != self.size:
                raise LogFormatError(
                    f"{source}: {self.topic} message {i} of the batch (log_time {log_times[i]} ns) has {len(p)} "
                    f"bytes; the log header's sizes give {self.size}"
                )
        raw = b"".join(payloads)
        rows = np.frombuffer(raw, dtype=np.uint8).reshape(n, self.size)
        const = rows[:, self.const_index]
        bad = const != self.const_bytes
        if bad.any():
            i, j = (int(k[0]) for k in np.nonzero(bad))
            label = self._labels[int(self.const_index[j])]
            raise LogFormatError(
                f"{source}: {self.topic} message {i} of the batch (log_time {log_times[i]} ns) does not match "
                f"the layout the log header gives: {label} differs at byte {int(self.const_index[j])}"
            )
        rec = np.frombuffer(raw, dtype=self.dtype)
        out = {name: rec[name].copy() for name in rec.dtype.names or ()}  # contiguous, aligned, native order
        for name, (base, _) in self.empty.items():
            out[name] = np.zeros((n, 0), dtype=base)
        return out


class Encoder:
    """One message buffer filled in place: views for the variable fields, a snapshot per message."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self.buf = bytearray(layout.template)
        rec = np.frombuffer(self.buf, dtype=layout.dtype)
        self.views: dict[str, np.ndarray] = {
            name: rec[name][0] for name in (layout.dtype.names or ()) if name not in ("sec", "nanosec")
        }
        self._stamp_offset = layout.stamp_offsets[0] if layout.stamp_offsets else None  # (an empty TFMessage: none)
        self.f64 = np.frombuffer(self.buf, dtype="<f8", offset=4, count=(len(self.buf) - 4) // 8)  # see f64_slots
        stamps = np.asarray(layout.stamp_offsets, dtype=np.intp) // 4
        self._offsets = layout.stamp_offsets if len(stamps) <= _FEW_STAMPS else []  # struct calls: cheaper for few
        many = len(stamps) > _FEW_STAMPS
        self._u32 = np.frombuffer(self.buf, dtype="<u4", count=len(self.buf) // 4) if many else None
        self._sec_index, self._nanosec_index = stamps, stamps + 1

    def pack(self, sec: int, nanosec: int) -> bytes:
        """The message with every stamp set to ``(sec, nanosec)``, as bytes (the buffer stays for the next one)."""
        if self._u32 is None:
            for offset in self._offsets:
                _STAMP.pack_into(self.buf, offset, sec, nanosec)
        else:
            self._u32[self._sec_index] = sec  # sec >= 0 (the writer's t_ns >= 0): the same bytes as int32
            self._u32[self._nanosec_index] = nanosec
        return bytes(self.buf)


def layouts(header: LogHeader) -> dict[Topic, Layout]:
    """The byte layout of every fixed-layout channel of :mod:`.schema` for this header's sizes (``/tf``, which
    depends on the robot's tree, and the standard topics: :mod:`.standard`)."""
    n, nq, nv, nc, p = header.n_joints, header.nq, header.nv, header.n_contacts, header.n_truth_points
    base = header.base_link

    def joint_state(topic: Topic) -> Layout:
        return (
            Layout(topic)
            .stamp()
            .string("", "header.frame_id")
            .strings(header.joint_names, "name")
            .f64_seq("position", n)
            .f64_seq("velocity", n)
            .f64_seq("effort", n)
            .build()
        )

    return {
        Topic.JOINT_STATES: joint_state(Topic.JOINT_STATES),
        Topic.JOINT_STATES_DESIRED: joint_state(Topic.JOINT_STATES_DESIRED),
        Topic.BASE_TWIST: (
            Layout(Topic.BASE_TWIST)
            .stamp()
            .string(base, "header.frame_id")
            .f64_array("linear", 3)
            .f64_array("angular", 3)
            .build()
        ),
        Topic.CONTROL: (
            Layout(Topic.CONTROL)
            .stamp()
            .f64_seq("q", nq)
            .f64_seq("v", nv)
            .f64_seq("qdd_des", nv)
            .f64_seq("q_des", n)
            .f64_seq("v_des", n)
            .f64_seq("tau_ff", n)
            .f64_seq("tau_fb", n)
            .f64_seq("tau", n)
            .u8_seq("contact_active", nc)
            .build()
        ),
        Topic.CONTACT_TRUTH: (
            Layout(Topic.CONTACT_TRUTH)
            .stamp()
            .f64_seq("force", 3 * p)
            .f64_seq("position", 3 * p)
            .u8_seq("in_contact", p)
            .build()
        ),
    }


def cdr_string(value: str) -> bytes:
    """A CDR ``string`` field at an offset that is a multiple of 4: uint32 length (with NUL), bytes, NUL."""
    data = value.encode()
    return struct.pack("<I", len(data) + 1) + data + b"\x00"


def encode_string_message(text: str) -> bytes:
    """``std_msgs/msg/String`` in CDR."""
    return CDR_LE_HEADER + cdr_string(text)


def encode_event(t_ns: int, kind: str, detail_json: str) -> bytes:
    """``fbid_msgs/msg/Event`` in CDR (stamp, kind, detail)."""
    sec, nsec = divmod(t_ns, NS_PER_S)
    out = bytearray(CDR_LE_HEADER + _STAMP.pack(sec, nsec) + cdr_string(kind))
    out += bytes(-(len(out) - 4) % 4)
    out += cdr_string(detail_json)
    return bytes(out)


def _decode_string(data: bytes, pos: int, what: str) -> tuple[str, int]:
    pos += -(pos - 4) % 4
    if pos + 4 > len(data):
        raise ValueError(f"{what}: length runs past the end of the message")
    (length,) = struct.unpack_from("<I", data, pos)
    pos += 4
    if length == 0 or pos + length > len(data) or data[pos + length - 1] != 0:
        raise ValueError(f"{what}: bad string length {length}")
    return data[pos : pos + length - 1].decode(), pos + length


def decode_event(data: bytes) -> tuple[int, str, str]:
    """``(t_ns, kind, detail_json)`` of an ``fbid_msgs/msg/Event``; ValueError if malformed."""
    if len(data) < 12 or data[:4] != CDR_LE_HEADER:
        raise ValueError("not a little-endian CDR message of at least 12 bytes")
    sec, nsec = _STAMP.unpack_from(data, 4)
    kind, pos = _decode_string(data, 12, "kind")
    detail, pos = _decode_string(data, pos, "detail")
    return sec * NS_PER_S + nsec, kind, detail

