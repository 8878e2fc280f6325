"""Reading the MCAP container of an untrusted file: the ``mcap`` library, plus a thin salvage layer of ours.

The library parses every record (``SeekingReader.get_summary()`` for the summary section,
``StreamReader(emit_chunks=True)`` for a linear scan of the data section, ``Chunk.read`` for an indexed chunk).
What is ours is what a damaged file needs, each problem a :class:`~pipeline.errors.LogDamageWarning` naming the
file, the byte offset and what was lost (:attr:`McapFile.damage` keeps the list):

- the summary is used only when the footer, the closing magic, the summary's CRC and every chunk index entry
  check out (a chunk record of the indexed length at the indexed offset); otherwise the data section is read by
  a linear scan;
- every record's declared length is checked against the file size from its 9-byte head before the library reads
  it (nothing is allocated from a declared size): a record cut by truncation ends the scan, a record of a
  finalized file running past its end is a :class:`~pipeline.errors.LogFormatError`;
- a corrupt chunk (unparsable, CRC mismatch, undecompressable, wrong size, declared size above
  :data:`MAX_CHUNK_BYTES`) is skipped with the time range lost. Decompression is ours for that guard: the
  library decompresses to the declared size, which a hostile size would allocate.

Inside a decompressed chunk, :func:`gather` collects the payloads of a few channels from the record heads, read by a
compiled pass (:func:`record_heads`): the library's ``breakup_chunk`` builds a Python object per message (measured
6.3x slower on a 512 KiB chunk of a biped log than our earlier Python loop over the heads, see ``make bench``).
Memory is bounded by one chunk.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any, NamedTuple, cast

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from ..errors import InputError, LogDamageWarning, LogFormatError
from . import _scan

__all__ = ["MAX_CHUNK_BYTES", "MCAP_MAGIC", "ChunkData", "McapFile", "RecordHeads", "gather", "record_heads",
           "reference_gather", "register_records"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
# The largest uncompressed chunk the reader accepts: LogWriter writes 512 KiB; other writers use a few MiB.
# A chunk declaring more is refused before anything is allocated (a corrupt or hostile size field).
MAX_CHUNK_BYTES = 256 * 1024 * 1024

_HEAD = struct.Struct("<BQ")  # opcode, record length
_RECORD_HEAD = struct.Struct("<BQH")  # opcode, record length, first 2 content bytes (a message's channel id)
_U64 = struct.Struct("<Q")
_FOOTER = struct.Struct("<BQQQI")  # opcode, length (20), summary_start, summary_offset_start, summary_crc
_MESSAGE_DATA_OFFSET = 9 + 2 + 4 + 8 + 8  # record head, channel id, sequence, log_time, publish_time
#: What the library may raise on a damaged record (its own errors, and struct/codec errors of its parsers).
_PARSE_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, OverflowError)
#: Top-level records the reader uses; the others (message indexes, ...) are skipped by their length.
_USED_RECORDS = {Opcode.CHUNK, Opcode.CHANNEL, Opcode.SCHEMA, Opcode.METADATA, Opcode.ATTACHMENT, Opcode.MESSAGE}

#: A decompressed chunk's records and the channel table that holds for them.
ChunkData = tuple[bytes, dict[int, Channel]]


class McapFile:
    """An MCAP file opened for reading: checked summary, preamble, decompressed chunks. Not thread-safe.

    ``complete`` is False for a file without a usable summary (truncated, a killed recorder's ``.part``);
    ``damage`` lists the :class:`LogDamageWarning` messages issued so far.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.source = str(self.path)
        try:
            self._file: IO[bytes] = open(self.path, "rb")  # closed by close()
        except OSError as err:
            raise InputError(f"{self.path}: cannot open the log: {err.strerror or err}") from err
        close_on_error(self._file, self._open)

    def _open(self) -> None:
        f = self._file
        size = f.seek(0, io.SEEK_END)
        f.seek(0)
        if size == 0:
            raise LogFormatError(f"{self.source}: empty file (0 bytes), not an MCAP log")
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFormatError(
                f"{self.source}: not an MCAP file (starts with {head!r}; an MCAP log starts with {MCAP_MAGIC!r})"
            )
        self.size_bytes = size
        self.damage: list[str] = []
        self._dctx = zstandard.ZstdDecompressor()
        self.summary = self._read_summary()
        self.complete = self.summary is not None

    def close(self) -> None:
        self._file.close()

    def damaged(self, message: str) -> None:
        """Issue a :class:`LogDamageWarning` (once per message) and remember it in :attr:`damage`."""
        text = f"{self.source}: {message}"
        if text not in self.damage:
            self.damage.append(text)
            warnings.warn(text, LogDamageWarning, stacklevel=3)

    # ------------------------------------------------------------------ the summary
    def _read_summary(self) -> Summary | None:
        """The summary section of a finalized file, checked; None (and a warning saying why) otherwise."""
        where = self._summary_bounds()
        if where is None:
            return None
        start, footer_at = where
        try:
            self._file.seek(0)
            summary = SeekingReader(self._file, record_size_limit=max(footer_at - start, _FOOTER.size)).get_summary()
        except _PARSE_ERRORS as err:
            summary, problem = None, f"is malformed ({err})"
        else:
            problem = "is malformed (no records before the footer)" if summary is None else ""
        if summary is None:
            self.damaged(f"the summary section (bytes {start}..{footer_at}) {problem}; reading by linear scan")
            return None
        return summary if self._chunk_index_ok(summary, start) else None

    def _summary_bounds(self) -> tuple[int, int] | None:
        """``(summary start, footer offset)`` when the footer, closing magic and summary CRC check out."""
        f, size, n_magic = self._file, self.size_bytes, len(MCAP_MAGIC)
        footer_at = size - n_magic - _FOOTER.size
        if footer_at < n_magic:
            self.damaged(f"no summary section (the file has only {size} bytes); reading by linear scan")
            return None
        f.seek(footer_at)
        footer = f.read(_FOOTER.size)
        tail = f.read(n_magic)
        op, length, start, _, crc = _FOOTER.unpack(footer)
        problem = _footer_problem(op == Opcode.FOOTER and length == _FOOTER.size - 9, tail, start, size, footer_at)
        if problem is None:
            f.seek(start)
            data = f.read(footer_at - start)  # bounded by the file size
            if crc != 0 and zlib.crc32(footer[:-4], zlib.crc32(data)) != crc:
                problem = f"the summary section (bytes {start}..{footer_at}) fails its CRC check"
        if problem is not None:
            self.damaged(f"{problem}; reading by linear scan")
            return None
        return start, footer_at

    def _chunk_index_ok(self, summary: Summary, summary_start: int) -> bool:
        """Every chunk index entry points at a chunk record of the indexed length, inside the data section."""
        for ci in summary.chunk_indexes:
            start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
            ok = len(MCAP_MAGIC) <= start and end <= summary_start and ci.chunk_length > 9
            if ok:
                op, length = _HEAD.unpack(os.pread(self._file.fileno(), 9, start))
                ok = op == Opcode.CHUNK and length == ci.chunk_length - 9
            if not ok:
                self.damaged(f"the summary's chunk index does not match the data section (no chunk of "
                             f"{ci.chunk_length} bytes at byte {start}); reading by linear scan")
                return False
        return True

    # ------------------------------------------------------------------ records in file order
    def records(self, f: IO[bytes]) -> Iterator[tuple[int, Any]]:
        """``(byte offset, record)`` of the top-level records the reader uses (chunks not broken up), from the
        start up to the data end, the footer or the last complete record, parsed by the library's StreamReader.

        Each record's head is checked first: a record cut by truncation ends the iteration with a warning saying
        how much was lost; a chunk record that does not parse (or whose fields run past its end) is skipped
        with one; any other unparsable record is a :class:`LogFormatError`.
        """
        pos, last_t = len(MCAP_MAGIC), None  # last_t: end time of the last complete chunk
        f.seek(pos)
        view = _RecordBounded(f)
        stream = _stream_reader(view, self.size_bytes)
        while True:
            at = f.tell()
            head = os.pread(f.fileno(), 9, at)
            if len(head) < 9:
                if head:
                    self._truncated(at, "a record header", last_t)
                return  # the end of a truncated file
            op, length = _HEAD.unpack(head)
            if op in (Opcode.DATA_END, Opcode.FOOTER) or not self._fits(at, op, length, last_t):
                return  # the data section is over, or the file was cut inside this record
            end = at + 9 + length
            if op not in _USED_RECORDS:
                f.seek(end)
                continue
            view.end = end
            try:
                record = next(stream)
                if f.tell() != end:
                    raise ValueError(f"its fields take {f.tell() - at - 9} of its {length} bytes")
            except _PARSE_ERRORS as err:
                if op != Opcode.CHUNK:
                    raise LogFormatError(
                        f"{self.source}: corrupted MCAP record at byte {at} (opcode {op:#04x}): {err}"
                    ) from err
                times = struct.unpack("<QQ", os.pread(f.fileno(), 16, at + 9)) if length >= 16 else None
                self._corrupt_chunk(at, f"unreadable chunk record: {err}", times)
                f.seek(end)
                stream = _stream_reader(view, self.size_bytes)  # its generator ended at the error: resume after it
                continue
            if isinstance(record, Chunk):
                last_t = record.message_end_time
            yield at, record

    def _fits(self, at: int, op: int, length: int, last_t: int | None) -> bool:
        """Whether the record at ``at`` ends inside the file (False: truncated, with the warning)."""
        if at + 9 + length <= self.size_bytes:
            return True
        if self.complete:
            raise LogFormatError(
                f"{self.source}: the record at byte {at} claims {length} bytes, past the end of the file "
                f"({self.size_bytes} bytes)"
            )
        kind = "chunk" if op == Opcode.CHUNK else f"record (opcode {op:#04x})"
        self._truncated(at, f"the {kind}", last_t, f" (it claims {length} bytes)")
        return False

    def _truncated(self, at: int, what: str, last_t: int | None, claim: str = "") -> None:
        kept = (f"frames up to t = {last_t * 1e-9:.3f} s are kept" if last_t is not None
                else "no complete chunk precedes it")
        self.damaged(f"truncated at byte {self.size_bytes}: {what} at byte {at}{claim} is incomplete, "
                     f"{self.size_bytes - at} bytes lost ({kept})")

    def _corrupt_chunk(self, at: int, why: str, times: tuple[int, int] | None) -> None:
        lost = (f"messages from t = {times[0] * 1e-9:.3f} s to {times[1] * 1e-9:.3f} s ({times[0]}..{times[1]} ns) "
                "lost" if times is not None else "its time range is unknown")
        self.damaged(f"corrupt chunk at byte {at} ({why}): skipped, {lost}")

    def preamble(self, metadata_name: str, attachment_name: str) -> tuple[dict[str, str] | None, bytes | None]:
        """The metadata record ``metadata_name`` and the data of attachment ``attachment_name``, written before
        the first chunk (the summary's metadata index is the fallback for the metadata)."""
        metadata: dict[str, str] | None = None
        attachment: bytes | None = None
        for _, record in self.records(self._file):
            if isinstance(record, Metadata) and record.name == metadata_name and metadata is None:
                metadata = dict(record.metadata)
            elif isinstance(record, Attachment) and record.name == attachment_name and attachment is None:
                attachment = record.data
            elif isinstance(record, Chunk):
                break
        if metadata is None and self.summary is not None:
            metadata = self._indexed_metadata(metadata_name)
        return metadata, attachment

    def _indexed_metadata(self, name: str) -> dict[str, str] | None:
        assert self.summary is not None
        for mi in self.summary.metadata_indexes:
            if mi.name != name or not 9 < mi.length <= self.size_bytes - mi.offset:
                continue
            body = os.pread(self._file.fileno(), mi.length, mi.offset)[9:]  # bounded by the file size (checked)
            try:
                return dict(Metadata.read(ReadDataStream(io.BytesIO(body))).metadata)
            except _PARSE_ERRORS as err:
                raise LogFormatError(f"{self.source}: corrupted metadata record at byte {mi.offset}: {err}") from err
        return None

    # ------------------------------------------------------------------ chunks
    def chunks(self, channel_ids: set[int] | None = None) -> Iterator[ChunkData]:
        """Decompressed chunks (file order) that may hold messages of ``channel_ids`` (None: all), each with the
        channel table; corrupt chunks are skipped (a :class:`LogDamageWarning` each).

        Finalized files: the chunk index (checked when the file was opened) says which chunks hold the channels.
        Others: a linear scan up to the last complete record, learning schemas and channels on the way.
        """
        if self.summary is None:
            yield from self._scanned_chunks()
            return
        if not self.summary.chunk_indexes:
            st = self.summary.statistics
            if st is not None and st.message_count:
                raise LogFormatError(f"{self.source}: unchunked messages are not supported (LogWriter always "
                                     "writes chunks)")
            return  # finalized, no chunks: no messages
        for ci in sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            offsets = ci.message_index_offsets
            if channel_ids is not None and offsets and not channel_ids.intersection(offsets):
                continue
            body = os.pread(self._file.fileno(), ci.chunk_length - 9, ci.chunk_start_offset + 9)  # checked
            try:
                chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            except _PARSE_ERRORS as err:
                times = (ci.message_start_time, ci.message_end_time)
                self._corrupt_chunk(ci.chunk_start_offset, f"unreadable chunk record: {err}", times)
                continue
            data = self._decompress(chunk, ci.chunk_start_offset)
            if data is not None:
                yield data, self.summary.channels

    def _scanned_chunks(self) -> Iterator[ChunkData]:
        channels: dict[int, Channel] = {}
        with open(self.path, "rb") as f:  # own handle: several scans may be interleaved
            for at, record in self.records(f):
                if isinstance(record, Chunk):
                    data = self._decompress(record, at)
                    if data is not None:
                        yield data, channels
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif not isinstance(record, (Schema, Metadata, Attachment)):  # a Message outside any chunk
                    raise LogFormatError(f"{self.source}: unchunked messages are not supported (LogWriter always "
                                         "writes chunks)")

    def _decompress(self, chunk: Chunk, at: int) -> bytes | None:
        """The chunk's records, or None (with a warning naming the time range lost) if the chunk is corrupt: it
        does not decompress, has the wrong size or fails its CRC check. A declared size above
        :data:`MAX_CHUNK_BYTES` or one the compressed frame contradicts is refused before anything is allocated."""
        times = (chunk.message_start_time, chunk.message_end_time)
        size = chunk.uncompressed_size
        data, problem = self._inflate(chunk)
        if problem is None and len(data) != size:
            problem = f"decompressed to {len(data)} bytes; its record says {size}"
        if problem is None and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            problem = "CRC mismatch"
        if problem is not None:
            self._corrupt_chunk(at, problem, times)
            return None
        return data

    def _inflate(self, chunk: Chunk) -> tuple[bytes, str | None]:
        size = chunk.uncompressed_size
        if size > MAX_CHUNK_BYTES:
            return b"", f"declares {size} bytes uncompressed, above the {MAX_CHUNK_BYTES} bytes this reader accepts"
        if chunk.compression == "":
            return chunk.data, None
        if chunk.compression != "zstd":
            return b"", f"unsupported compression {chunk.compression!r}"
        try:
            declared = zstandard.frame_content_size(chunk.data)
            if declared not in (-1, size):
                return b"", f"its zstd frame declares {declared} bytes, the chunk record {size}"
            return self._dctx.decompress(chunk.data, max_output_size=size), None
        except zstandard.ZstdError as err:
            return b"", f"cannot be decompressed: {err}"


def close_on_error(resource: IO[bytes] | McapFile, setup: Callable[[], None]) -> None:
    """``setup()``; on any error close ``resource`` (opened just before) and re-raise."""
    try:
        setup()
    except BaseException:
        resource.close()
        raise


def _footer_problem(is_footer: bool, tail: bytes, start: int, size: int, footer_at: int) -> str | None:
    """Why the file end gives no usable summary (None: it does)."""
    n_magic = len(MCAP_MAGIC)
    if tail != MCAP_MAGIC:
        if is_footer:
            return (f"bad magic at the end (bytes {size - n_magic}..{size}: {tail!r}); the footer before it is "
                    "intact")
        return (f"no summary section (the file ends at byte {size} without the closing MCAP magic: truncated, or "
                "the recording did not finish)")
    if not is_footer:
        return f"the closing magic is not preceded by a footer record (byte {footer_at})"
    if start == 0:
        return "the footer says the file has no summary section"
    if not n_magic <= start <= footer_at:
        return f"the footer puts the summary at byte {start}, outside the file's {size} bytes"
    return None


class _RecordBounded:
    """A view of a file whose reads stop at ``end``, the end of the record being parsed: a length field inside a
    record that its damage made huge (a chunk's data length, checked by no record-size limit) then reads short and
    fails to parse, instead of the library asking for that many bytes at once (the fuzzer's 83 GB: MemoryError)."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.end = 0

    def read(self, n: int | None = -1) -> bytes:
        left = max(self.end - self._f.tell(), 0)
        return self._f.read(left if n is None or n < 0 else min(n, left))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def _stream_reader(f: _RecordBounded, limit: int) -> Iterator[Any]:
    """The library's record parser from ``f``'s position (records read one by one: its position stays ours).

    ``validate_crcs`` is off: with ``emit_chunks`` the library checks no chunk CRC (ours is in ``_decompress``),
    only the data-section CRC of DataEnd, which the writer leaves 0 and a scan from the middle cannot compute.
    """
    return iter(StreamReader(cast(IO[bytes], f), skip_magic=True, emit_chunks=True, validate_crcs=False,
                             record_size_limit=limit).records)


class RecordHeads(NamedTuple):
    """The records of a decompressed chunk, in file order: opcode, start and end byte, the first two content bytes
    (a message's channel id) and a message's log time (0 for other records); ``problem`` says why the records do not
    tile the chunk (None: they do), the records before the damaged one being those listed."""

    op: np.ndarray
    start: np.ndarray
    end: np.ndarray
    cid: np.ndarray
    t: np.ndarray
    problem: str | None


def record_heads(buf: bytes) -> RecordHeads:
    """The record heads of one decompressed chunk in one compiled pass (``_scan.c``; a Python loop cost ~1 us a
    record). A record cut short before its head (or a message before its log time) ends the list with
    ``problem`` set; a record running past the chunk's end is listed with its end clipped, then ``problem``. (A
    last message shorter than a message's header is a problem too; the Python loop passed it when its channel was
    not asked for, and the message counts refused it.)"""
    cap = len(buf) // 9 + 1  # a record takes 9 bytes at least; the pages of the unused room are never touched
    op = np.empty(cap, dtype=np.uint8)
    start, end, cid = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    t = np.empty(cap, dtype=np.uint64)
    k, status, at = _scan.record_heads(buf, op, start, end, cid, t)
    problem = None
    if status == 1:
        problem = f"a chunk ends inside a record (the record at byte {at} of its {len(buf)} is cut short)"
    elif status == 2:
        problem = "a chunk's last record runs past the chunk's end"
    elif status == 3:
        problem = f"a chunk's last record, a message at byte {at}, is shorter than a message's 23-byte header"
    return RecordHeads(op[:k], start[:k], end[:k], cid[:k], t[:k], problem)


def register_records(buf: bytes, heads: RecordHeads, source: str, register: Callable[[int, bytes], None]) -> None:
    """Pass the chunk's Schema and Channel records to ``register(opcode, record bytes)`` in file order, then raise
    :class:`LogFormatError` if its records do not tile it."""
    op = heads.op
    for i in np.flatnonzero((op == Opcode.CHANNEL) | (op == Opcode.SCHEMA)).tolist():
        register(int(op[i]), buf[int(heads.start[i]) + 9 : int(heads.end[i])])
    if heads.problem is not None:
        raise LogFormatError(f"{source}: {heads.problem}")


def gather(buf: bytes, channel_ids: set[int], source: str,
           register: Callable[[int, bytes], None]) -> dict[int, tuple[list[int], list[bytes]]]:
    """The log times and payloads of the messages of ``channel_ids`` in one decompressed chunk, in file order.

    Scans the record heads (:func:`record_heads`); Schema and Channel records inside the chunk are passed
    to ``register(opcode, record bytes)``. A chunk whose records do not tile it is a :class:`LogFormatError`.
    """
    heads = record_heads(buf)
    register_records(buf, heads, source, register)
    out: dict[int, tuple[list[int], list[bytes]]] = {}
    message = heads.op == Opcode.MESSAGE
    for c in channel_ids:
        idx = np.flatnonzero(message & (heads.cid == c))
        starts = (heads.start[idx] + _MESSAGE_DATA_OFFSET).tolist()
        out[c] = (heads.t[idx].tolist(), [buf[a:b] for a, b in zip(starts, heads.end[idx].tolist(), strict=True)])
    return out


def reference_gather(buf: bytes, channel_ids: set[int], source: str,
                     register: Callable[[int, bytes], None]) -> dict[int, tuple[list[int], list[bytes]]]:
    """:func:`gather` as the Python loop over the record heads that it ran before the compiled scan (the reference of
    ``tests/pipeline/io/test_scan.py`` and ``make bench``; its error for a record cut before its head quotes
    ``struct``'s)."""
    out: dict[int, tuple[list[int], list[bytes]]] = {cid: ([], []) for cid in channel_ids}
    unpack, unpack_t = _RECORD_HEAD.unpack_from, _U64.unpack_from
    pos, end = 0, len(buf)
    try:
        while pos < end:
            op, length, cid = unpack(buf, pos)
            nxt = pos + 9 + length
            if op == Opcode.MESSAGE:
                lists = out.get(cid)
                if lists is not None:
                    lists[0].append(unpack_t(buf, pos + 15)[0])
                    lists[1].append(buf[pos + _MESSAGE_DATA_OFFSET : nxt])
            elif op == Opcode.CHANNEL or op == Opcode.SCHEMA:
                register(op, buf[pos + 9 : nxt])
            pos = nxt
    except struct.error as err:
        raise LogFormatError(f"{source}: a chunk ends inside a record: {err}") from err
    if pos != end:
        raise LogFormatError(f"{source}: a chunk's last record runs past the chunk's end")
    return out
