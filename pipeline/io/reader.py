"""Reading a log: :func:`open_log` gives a :class:`LogReader`, which streams channels in decoded batches.

The container is read by :class:`~pipeline.io.container.McapFile` (the ``mcap`` library plus the salvage of
damaged files); messages are decoded by the fixed-layout CDR codec (:mod:`pipeline.io.cdr`). The file is
untrusted: every declared length is checked before it is read, the summary is used only if it checks out, and a
corrupt chunk is skipped with a :class:`~pipeline.errors.LogDamageWarning`; what is intact is read.

:meth:`LogReader.scan` gathers several channels in one pass over the chunks (what the replay's source uses);
:meth:`LogReader.iter_control`, :meth:`LogReader.iter_truth` and :meth:`LogReader.events` read one channel each.
Memory is bounded by one chunk plus one batch.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple, TypeVar

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Schema
from mcap.summary import Summary

from ..errors import InputError, LogFormatError, MissingChannelError
from .cdr import NS_PER_S, Layout, decode_event, layouts
from .container import McapFile, close_on_error, gather, record_heads, register_records
from .schema import CHANNELS, MESSAGE_ENCODING, METADATA_NAME, URDF_ATTACHMENT, LogHeader, Topic

__all__ = ["ChannelInfo", "ControlBatch", "Event", "LogReader", "StampedDecoder", "TruthBatch", "open_log"]


class ControlBatch(NamedTuple):
    """Consecutive control frames of ``/fbid/control`` (``B`` frames)."""

    t_ns: np.ndarray  # (B,) int64, simulated time
    q: np.ndarray  # (B, nq): base xyz (world, m), quaternion xyzw, joints (rad)
    v: np.ndarray  # (B, nv): base linear, angular (base frame), joints
    qdd_des: np.ndarray  # (B, nv)
    q_des: np.ndarray  # (B, n)
    v_des: np.ndarray  # (B, n)
    tau_ff: np.ndarray  # (B, n) N m, feedforward (ID)
    tau_fb: np.ndarray  # (B, n) N m, feedback
    tau: np.ndarray  # (B, n) N m, applied
    contact_active: np.ndarray  # (B, n_contacts) bool, order of header.contact_names

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])


class TruthBatch(NamedTuple):
    """Consecutive messages of ``/fbid/contact_truth`` (``B`` frames, ``P`` truth points)."""

    t_ns: np.ndarray  # (B,) int64
    force: np.ndarray  # (B, P, 3) N, force on the robot, world frame
    position: np.ndarray  # (B, P, 3) m, world frame
    in_contact: np.ndarray  # (B, P) bool

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])


class Event(NamedTuple):
    """One ``/fbid/events`` message: simulated time, kind, and the parsed JSON detail."""

    t_ns: int
    kind: str
    detail: dict[str, Any]


class ChannelInfo(NamedTuple):
    """A channel of a log: topic, schema (message type) name, number of messages."""

    topic: str
    schema_name: str
    message_count: int


@dataclass
class _Scan:
    """What a full linear scan of a summary-less file found."""

    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    counts: dict[int, list[int]] = field(default_factory=dict)  # id -> [message count, first, last log_time]


#: Per chunk, the log times and payloads gathered for each topic asked for.
Gathered = dict[Topic, tuple[list[int], list[bytes]]]


class StampedDecoder:
    """Decodes batches of one fixed-layout channel, with ``t_ns`` from the stamps checked to increase strictly
    across all the batches it decodes (:class:`LogFormatError` naming both stamps)."""

    def __init__(self, layout: Layout, topic: Topic, source: str) -> None:
        self.layout, self.topic, self.source = layout, topic, source
        self.last = -1

    def __call__(self, datas: list[bytes], times: list[int]) -> dict[str, np.ndarray]:
        fields = self.layout.decode(datas, times, self.source)
        t_ns = fields["sec"].astype(np.int64) * NS_PER_S + fields["nanosec"].astype(np.int64)
        steps = np.diff(t_ns, prepend=self.last)
        if np.any(steps <= 0):
            i = int(np.argmax(steps <= 0))
            raise LogFormatError(
                f"{self.source}: {self.topic} stamps do not increase: {int(t_ns[i])} ns follows "
                f"{int(t_ns[i - 1]) if i else self.last} ns"
            )
        self.last = int(t_ns[-1])
        fields["t_ns"] = t_ns
        return fields


def control_batch(b: dict[str, np.ndarray]) -> ControlBatch:
    """A decoded ``/fbid/control`` batch as a :class:`ControlBatch`."""
    return ControlBatch(b["t_ns"], b["q"], b["v"], b["qdd_des"], b["q_des"], b["v_des"], b["tau_ff"], b["tau_fb"],
                        b["tau"], b["contact_active"] != 0)


def truth_batch(b: dict[str, np.ndarray], n_points: int) -> TruthBatch:
    """A decoded ``/fbid/contact_truth`` batch as a :class:`TruthBatch` (``(B, P, 3)`` force and position)."""
    n = len(b["t_ns"])
    return TruthBatch(b["t_ns"], b["force"].reshape(n, n_points, 3), b["position"].reshape(n, n_points, 3),
                      b["in_contact"] != 0)


class LogReader:
    """A log opened by :func:`open_log`. Streams batches with bounded memory (one chunk plus one batch).

    Attributes: ``path``; ``header`` (:class:`LogHeader`); ``complete`` (the file has a valid summary:
    False for a truncated file or a killed recorder's ``.part``); ``size_bytes``; ``damage`` (the
    :class:`~pipeline.errors.LogDamageWarning` messages issued so far, one line each).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._file = McapFile(self.path)
        close_on_error(self._file, self._open)

    def _open(self) -> None:
        mf = self._file
        self.size_bytes = mf.size_bytes
        self.damage = mf.damage  # one line per LogDamageWarning issued (the replay summary lists them)
        self.complete = mf.complete
        self._scan_result: _Scan | None = None
        self._ids: dict[Topic, int] = {}
        metadata, urdf = mf.preamble(METADATA_NAME, URDF_ATTACHMENT)
        if metadata is None:
            why = (
                "it is an MCAP file but not a log written by pipeline.io"
                if self.complete
                else f"the file is truncated (no summary) and ends at byte {mf.size_bytes} before the metadata "
                "record is complete, or it is not a log written by pipeline.io"
            )
            raise LogFormatError(f"{self.source}: no {METADATA_NAME!r} metadata record; {why}")
        try:
            self._urdf = None if urdf is None else urdf.decode()
        except UnicodeDecodeError as err:
            raise LogFormatError(f"{self.source}: attachment {URDF_ATTACHMENT!r} is not UTF-8 text: {err}") from err
        self.header = LogHeader.from_metadata(metadata, self.source)
        self._layouts = layouts(self.header)

    # ------------------------------------------------------------------ context manager
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ channels
    def _register(self, channels: dict[int, Channel], schemas: dict[int, Schema]) -> Callable[[int, bytes], None]:
        """A callback parsing a Schema or Channel record found inside a chunk into the tables."""

        def register(op: int, record: bytes) -> None:
            stream = ReadDataStream(io.BytesIO(record))
            try:
                if op == Opcode.CHANNEL:
                    ch = Channel.read(stream)
                    channels[ch.id] = ch
                else:
                    sc = Schema.read(stream)
                    schemas[sc.id] = sc
            except (McapError, struct.error, UnicodeDecodeError) as err:
                raise LogFormatError(f"{self.source}: corrupted schema or channel record: {err}") from err

        return register

    def _full_scan(self) -> _Scan:
        """Channels, message counts and time range by a linear scan (files without a summary); cached."""
        if self._scan_result is None:
            scan = _Scan()
            for buf, channels in self._file.chunks(None):
                _count(buf, scan.counts, self._register(channels, scan.schemas), self.source)
                scan.channels.update(channels)
            self._scan_result = scan
        return self._scan_result

    def _channel_table(self) -> tuple[dict[int, Channel], dict[int, Schema]]:
        if self._file.summary is not None:
            return self._file.summary.channels, self._file.summary.schemas
        scan = self._full_scan()
        return scan.channels, scan.schemas

    def _find_channels(self, topic: Topic) -> tuple[dict[int, Channel], dict[int, Schema]]:
        """The channel tables, scanning a summary-less file only until ``topic``'s channel record turns up (the
        writer registers every channel in the first chunk)."""
        if self._file.summary is not None or self._scan_result is not None:
            return self._channel_table()
        channels: dict[int, Channel] = {}
        schemas: dict[int, Schema] = {}
        for buf, found in self._file.chunks(None):
            gather(buf, set(), self.source, self._register(found, schemas))
            channels.update(found)
            if any(ch.topic == topic for ch in channels.values()):
                break
        return channels, schemas

    def channel_id(self, topic: Topic) -> int:
        """The id of ``topic``'s channel, checked to carry the schema's message type.

        :class:`MissingChannelError` lists the channels present.
        """
        if topic in self._ids:
            return self._ids[topic]
        channels, schemas = self._find_channels(topic)
        expected = next(c.message.name for c in CHANNELS if c.topic == topic)
        for ch in channels.values():
            if ch.topic == topic:
                name = schemas[ch.schema_id].name if ch.schema_id in schemas else None
                if name != expected or ch.message_encoding != MESSAGE_ENCODING:
                    raise LogFormatError(
                        f"{self.source}: channel {str(topic)!r} has schema {name!r} with encoding "
                        f"{ch.message_encoding!r}; expected {expected!r} with {MESSAGE_ENCODING!r}"
                    )
                self._ids[topic] = ch.id
                return ch.id
        present = sorted(ch.topic for ch in channels.values())
        raise MissingChannelError(
            f"{self.source}: no channel {str(topic)!r}; the log has {present if present else 'no channels'}"
        )

    def has_channel(self, topic: Topic) -> bool:
        """Whether the log has ``topic`` (with the right message type; a wrong one raises)."""
        try:
            self.channel_id(topic)
        except MissingChannelError:
            return False
        return True

    def channels(self) -> dict[str, ChannelInfo]:
        """Topics present, with schema names and message counts (a linear scan if the file has no summary)."""
        channels, schemas = self._channel_table()
        summary = self._file.summary
        if summary is not None and summary.statistics is not None:
            counts = dict(summary.statistics.channel_message_counts)
        else:
            counts = {cid: c[0] for cid, c in self._full_scan().counts.items()}
        return {
            ch.topic: ChannelInfo(
                ch.topic, schemas[ch.schema_id].name if ch.schema_id in schemas else "", counts.get(ch.id, 0)
            )
            for ch in sorted(channels.values(), key=lambda c: c.id)
        }

    def message_count(self, topic: Topic) -> int | None:
        """Messages on ``topic`` from the summary's statistics (None without a summary: unknown before a scan)."""
        summary = self._file.summary
        if summary is None or summary.statistics is None:
            return None
        cid = self._ids.get(topic)
        return summary.statistics.channel_message_counts.get(cid, 0) if cid is not None else None

    @property
    def summary(self) -> Summary | None:
        """The file's summary section when it checked out (None: read by linear scan)."""
        return self._file.summary

    @property
    def source(self) -> str:
        """The log's path as given (for messages)."""
        return self._file.source

    @property
    def urdf(self) -> str:
        """The URDF text (attachment ``robot.urdf``; the robot spec's copy if the attachment is absent)."""
        return self._urdf if self._urdf is not None else self.header.robot_spec.urdf_xml

    @property
    def duration_ns(self) -> int:
        """Last minus first message stamp (0 for a log without messages)."""
        summary = self._file.summary
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            return int(st.message_end_time - st.message_start_time) if st.message_count else 0
        counts = self._full_scan().counts.values()
        return max(c[2] for c in counts) - min(c[1] for c in counts) if counts else 0

    # ------------------------------------------------------------------ one pass over the chunks
    def scan(self, topics: tuple[Topic, ...]) -> Iterator[Gathered]:
        """Per chunk (file order), the log times and payloads of the messages on each of ``topics``: one pass
        over the chunks for all of them. The topics must be present (:meth:`channel_id`)."""
        ids = {self.channel_id(t): t for t in topics}
        schemas: dict[int, Schema] = {}
        for buf, channels in self._file.chunks(set(ids)):
            found = gather(buf, set(ids), self.source, self._register(channels, schemas))
            yield {ids[cid]: lists for cid, lists in found.items()}

    def decoder(self, topic: Topic) -> StampedDecoder:
        """A decoder of ``topic``'s fixed-layout messages (stamps checked across the batches it decodes)."""
        return StampedDecoder(self._layouts[topic], topic, self.source)

    def _batches(self, topic: Topic, batch_frames: int) -> Iterator[dict[str, np.ndarray]]:
        """Decoded fields of ``topic`` in batches of ``batch_frames`` messages (the last one shorter)."""
        decode = self.decoder(topic)
        times: list[int] = []
        datas: list[bytes] = []
        for gathered in self.scan((topic,)):
            t, d = gathered[topic]
            times += t
            datas += d
            while len(datas) >= batch_frames:
                yield decode(datas[:batch_frames], times[:batch_frames])
                del datas[:batch_frames], times[:batch_frames]
        if datas:
            yield decode(datas, times)

    def iter_control(self, batch_frames: int = 4096) -> Iterator[ControlBatch]:
        """``/fbid/control`` in batches of ``batch_frames`` frames (the last one shorter), in time order.

        Stamps must increase strictly through the log (the writer guarantees it), else :class:`LogFormatError`.

        Raises :class:`MissingChannelError` (listing the channels present) at the call if the log has none.
        """
        check_batch_frames(batch_frames)
        self.channel_id(Topic.CONTROL)
        return (control_batch(b) for b in self._batches(Topic.CONTROL, batch_frames))

    def iter_truth(self, batch_frames: int = 4096) -> Iterator[TruthBatch]:
        """``/fbid/contact_truth`` in batches; :class:`MissingChannelError` at the call if the log has none."""
        check_batch_frames(batch_frames)
        self.channel_id(Topic.CONTACT_TRUTH)
        p = self.header.n_truth_points
        return (truth_batch(b, p) for b in self._batches(Topic.CONTACT_TRUTH, batch_frames))

    def read_control(self) -> ControlBatch:
        """Every control frame at once (small logs and tests; replay should stream :meth:`iter_control`)."""
        return concat(list(self.iter_control()), self.empty_control)

    def read_truth(self) -> TruthBatch:
        """Every ground-truth message at once."""
        return concat(list(self.iter_truth()), self.empty_truth)

    def empty_control(self) -> ControlBatch:
        h = self.header
        n = h.n_joints
        z = np.zeros
        return ControlBatch(z(0, np.int64), z((0, h.nq)), z((0, h.nv)), z((0, h.nv)), z((0, n)), z((0, n)),
                            z((0, n)), z((0, n)), z((0, n)), z((0, h.n_contacts), bool))

    def empty_truth(self) -> TruthBatch:
        p = self.header.n_truth_points
        return TruthBatch(np.zeros(0, np.int64), np.zeros((0, p, 3)), np.zeros((0, p, 3)), np.zeros((0, p), bool))

    def decode_events(self, times: list[int], datas: list[bytes]) -> list[Event]:
        """``/fbid/events`` messages (log times, payloads) as :class:`Event`, ``detail`` parsed from JSON."""
        out: list[Event] = []
        for lt, data in zip(times, datas, strict=True):
            where = f"{self.source}: {Topic.EVENTS} message at log_time {lt}"
            try:
                t, kind, text = decode_event(data)
                detail = json.loads(text)
            except (ValueError, UnicodeDecodeError, RecursionError) as err:
                raise LogFormatError(f"{where} is malformed: {err}") from err
            if not isinstance(detail, dict):
                raise LogFormatError(f"{where}: detail is not a JSON object")
            out.append(Event(t, kind, detail))
        return out

    def events(self) -> list[Event]:
        """Every event, in file (= time) order, ``detail`` parsed from JSON."""
        out: list[Event] = []
        for gathered in self.scan((Topic.EVENTS,)):
            out += self.decode_events(*gathered[Topic.EVENTS])
        return out


def _count(buf: bytes, counts: dict[int, list[int]], register: Callable[[int, bytes], None], source: str) -> None:
    """Count the messages per channel of a chunk (``counts[id] = [count, first log_time, last log_time]``)."""
    heads = record_heads(buf)
    register_records(buf, heads, source, register)
    message = heads.op == Opcode.MESSAGE
    cid, t = heads.cid[message], heads.t[message]
    for c in np.unique(cid).tolist():
        tc = t[cid == c]
        n, lo, hi = int(tc.size), int(tc.min()), int(tc.max())
        old = counts.get(c)
        counts[c] = [n, lo, hi] if old is None else [old[0] + n, min(old[1], lo), max(old[2], hi)]


def check_batch_frames(batch_frames: int) -> None:
    """:class:`InputError` unless ``batch_frames`` is a positive int."""
    if isinstance(batch_frames, bool) or not isinstance(batch_frames, int) or batch_frames < 1:
        raise InputError(f"batch_frames must be a positive int, got {batch_frames!r}")


_Batch = TypeVar("_Batch", ControlBatch, TruthBatch)


def concat(batches: list[_Batch], empty: Callable[[], _Batch]) -> _Batch:
    """Batches joined along the frame axis (``empty()`` for none)."""
    if not batches:
        return empty()
    if len(batches) == 1:
        return batches[0]
    cls = type(batches[0])
    return cls(*(np.concatenate(cols) for cols in zip(*batches, strict=True)))


def open_log(path: str | os.PathLike[str]) -> LogReader:
    """Open a log for reading (a context manager).

    :class:`InputError` if the file cannot be opened; :class:`LogFormatError` naming the file if it is
    empty, not MCAP, or has no valid ``fbid`` metadata. Truncated files (a killed recorder's ``.part``)
    open fine and read up to their last complete chunk (``reader.complete`` is False), with a
    :class:`~pipeline.errors.LogDamageWarning` saying what was lost.
    """
    return LogReader(path)
