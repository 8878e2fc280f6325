"""The compiled scan of a chunk's record heads (:func:`pipeline.io.container.record_heads`, ``_scan.c``) behind
:func:`~pipeline.io.container.gather` and the reader's message counts, against the Python loop over the heads that it
replaced (:func:`~pipeline.io.container.reference_gather`) and against the mcap library's own parser of a chunk
(``breakup_chunk``): on every chunk of a recorded log, and on chunks cut or damaged at every kind of place."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.opcode import Opcode
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from pipeline.errors import LogFormatError
from pipeline.io import open_log
from pipeline.io.container import McapFile, gather, record_heads, reference_gather


@pytest.fixture(scope="module")
def log(short_log) -> Path:
    return short_log("biped_stepping", "pdff", 0.6, chunk_size=64 * 1024)


@pytest.fixture(scope="module")
def chunks(log) -> list[tuple[bytes, set[int]]]:
    mf = McapFile(log)
    try:
        out = [(buf, set(channels)) for buf, channels in mf.chunks(None)]
    finally:
        mf.close()
    assert len(out) >= 5
    return out


def _recorder():
    """A list and a ``register(opcode, record)`` that appends to it."""
    seen: list[tuple[int, bytes]] = []
    return seen, lambda op, rec: seen.append((op, rec))


def _with_schema_and_channel(buf: bytes) -> bytes:
    """The chunk with a Schema and a Channel record in front (the reader registers those found inside chunks)."""
    schema = bytes([Opcode.SCHEMA]) + struct.pack("<Q", 12) + b"\x07\x00" + b"s" * 10
    channel = bytes([Opcode.CHANNEL]) + struct.pack("<Q", 5) + b"\x09\x00abc"
    return schema + channel + buf


def test_gather_equals_the_python_loop_and_the_librarys_parser_on_every_chunk(chunks):
    for raw, ids in chunks:
        buf = _with_schema_and_channel(raw)
        (seen, register), (seen_ref, register_ref) = _recorder(), _recorder()
        got = gather(buf, ids, "log", register)
        ref = reference_gather(buf, ids, "log", register_ref)
        assert got == ref
        assert seen == seen_ref and [op for op, _ in seen[:2]] == [Opcode.SCHEMA, Opcode.CHANNEL]
        assert all(type(t) is int for times, _ in got.values() for t in times)
        lib = [r for r in breakup_chunk(Chunk(compression="", data=raw, message_start_time=0, message_end_time=0,
                                                uncompressed_crc=0, uncompressed_size=len(raw)))
               if isinstance(r, Message)]
        for cid, (times, payloads) in got.items():
            mine = [m for m in lib if m.channel_id == cid]
            assert times == [m.log_time for m in mine] and payloads == [m.data for m in mine]
        heads = record_heads(buf)
        assert heads.problem is None and heads.end[-1] == len(buf)
        assert np.array_equal(heads.start[1:], heads.end[:-1])  # the records tile the chunk


def test_a_cut_or_damaged_chunk_raises_as_the_python_loop_did(chunks):
    buf, ids = chunks[0]
    buf = _with_schema_and_channel(buf[:4000])
    full = record_heads(buf + b"")
    # cut at every byte of the first records (heads, message times, payloads), then at record boundaries
    cuts = list(range(0, 120)) + [int(s) + k for s in full.start[:40] for k in (0, 1, 10, 11, 22, 23, 24)]
    for cut in sorted(set(cuts)):
        part = buf[:cut]
        (seen, register), (seen_ref, register_ref) = _recorder(), _recorder()
        try:
            ref = reference_gather(part, ids, "log", register_ref)
        except LogFormatError:
            ref = None
        if ref is None:
            with pytest.raises(LogFormatError, match=r"^log: a chunk"):
                gather(part, ids, "log", register)
        else:
            assert gather(part, ids, "log", register) == ref
        assert seen == seen_ref, cut  # the records before the damage are registered, as before
    # a length field made huge (the u64 would overflow a C sum) runs past the end
    huge = bytearray(buf)
    at = int(full.start[5])
    huge[at + 1 : at + 9] = struct.pack("<Q", 2**64 - 5)
    with pytest.raises(LogFormatError, match="runs past the chunk's end"):
        gather(bytes(huge), ids, "log", lambda op, rec: None)
    heads = record_heads(bytes(huge))
    assert len(heads.op) == 6 and heads.end[-1] == len(huge)
    with pytest.raises(LogFormatError, match="runs past the chunk's end"):
        reference_gather(bytes(huge), ids, "log", lambda op, rec: None)
    assert record_heads(b"").op.size == 0 and record_heads(b"").problem is None
    # the last record a message shorter than a message's header (13 bytes of content): refused, and said so
    short = buf[: int(full.start[3])] + bytes([Opcode.MESSAGE]) + struct.pack("<Q", 4) + b"\x09\x00\x00\x00"
    with pytest.raises(LogFormatError, match="is shorter than a message's 23-byte header"):
        gather(short, ids, "log", lambda op, rec: None)


def test_message_counts_of_a_scanned_log_equal_the_summarys(log, tmp_path):
    path = log
    with open_log(path) as whole:
        summary = dict(whole.summary.statistics.channel_message_counts)
    data = path.read_bytes()
    cut = tmp_path / "no_summary.mcap"
    cut.write_bytes(data[: int(len(data) * 0.999)])  # no summary: the reader counts by scanning the chunks
    with pytest.warns(Warning), open_log(cut) as damaged:
        counts = damaged._full_scan().counts
    for cid, (n, first, last) in counts.items():
        assert 0 < n <= summary[cid] and first <= last
    assert sum(c[0] for c in counts.values()) > 0.9 * sum(summary.values())
