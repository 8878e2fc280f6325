"""Reliability: hostile and broken logs, interrupted recordings and degenerate frames never crash or hang.

Each case of issue 7 is one test (or one parametrized case): the bad-log ladder (each with its own error
class, message and exit code, or a LogDamageWarning and a partial replay), untrusted content, degenerate
numerics, recording faults (real subprocesses and real signals), closed output pipes, and a property-based
fuzzer (hypothesis) that mutates a small valid log. ``FBID_FUZZ_EXAMPLES`` sets the fuzzer's example count
(50 in ``make test``, 2000 in ``make fuzz``).
"""

from __future__ import annotations

import io
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
import warnings
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from helpers import log_header
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

import pipeline.io.schema as schema
import sims.cli
import sims.robots
from pipeline import LogHeader, LogWriter, RobotSpec, open_log
from pipeline.cli import main
from pipeline.cli.common import EXIT_BROKEN_PIPE
from pipeline.errors import (
    FbidError,
    InputError,
    LogDamageWarning,
    LogFormatError,
    MissingChannelError,
    ModelMismatchError,
    OutputError,
    OutputExistsError,
)
from pipeline.io.cdr import Encoder, layouts
from pipeline.io.schema import MetaKey, Topic
from pipeline.replay import ReplayConfig, replay_frames, run_replay
from sims.run import MemorySink, prepare, simulate
from sims.scenarios import get_scenario

ROOT = Path(__file__).resolve().parents[2]
FUZZ_EXAMPLES = int(os.environ.get("FBID_FUZZ_EXAMPLES", "50"))
# make test's fuzzing is the same examples every run (a test's outcome must not change between runs of one commit);
# make fuzz (FBID_FUZZ_EXAMPLES set) explores new ones each time
FUZZ_DERANDOMIZE = "FBID_FUZZ_EXAMPLES" not in os.environ
DT_NS = 2_000_000
SMALL_CHUNK = 16 * 1024  # several chunks from a 0.2 s log, so chunk shuffles and mid-chunk cuts exist
FOOTER_SIZE = 29  # opcode, length, summary_start, summary_offset_start, summary_crc
MAGIC = b"\x89MCAP0\r\n"


# ---------------------------------------------------------------------------------------------
# Fixtures and helpers
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def small_log(short_log: Any) -> Path:
    """A real 0.2 s biped_stand PD+FF recording (101 frames, ground truth, events) in 16 KiB chunks."""
    return short_log("biped_stand", "pdff", 0.2, SMALL_CHUNK)


@pytest.fixture(scope="session")
def layout(small_log: Path) -> dict[str, Any]:
    """Where things are in the small log: chunk blocks (chunk record + its message indexes), summary, footer."""
    data = small_log.read_bytes()
    with open_log(small_log) as r:
        assert r.complete
        summary = r.summary
        frames = r.read_control().n_frames
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    footer_at = len(data) - len(MAGIC) - FOOTER_SIZE
    _, _, summary_start, _, _ = struct.unpack_from("<BQQQI", data, footer_at)
    return {
        "chunks": chunks,
        "blocks": [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length + c.message_index_length)
                   for c in chunks],
        "summary_start": summary_start,
        "footer_at": footer_at,
        "frames": frames,
    }


def write_bytes(tmp_path: Path, data: bytes, name: str = "bad.mcap") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``fbid`` in-process: exit code and stderr (every line checked to be no traceback)."""
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str], code: int, match: str) -> str:
    got, err = cli(argv, capsys)
    assert got == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fbid: ") and match in lines[0], err
    return lines[0]


def biped_header(spec: RobotSpec | None = None, contacts: tuple[str, ...] | None = None,
                 truth: tuple[str, ...] = (), controller: str = "pdff") -> LogHeader:
    return log_header(spec, contacts=contacts, truth=truth, controller=controller, control_dt_ns=DT_NS)


def nominal_q(spec: RobotSpec, model: Any) -> np.ndarray:
    q = model.neutral()
    q[2] = spec.nominal_base_height_m
    q[7:] = model.joint_vector(spec.nominal_q)
    return q


def raw_log(path: Path, metadata: dict[str, str], topics: dict[str, tuple[Any, list[tuple[int, bytes]]]]) -> Path:
    """An MCAP written by the mcap library itself (another writer): metadata plus messages per topic."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        w.start("ros2", "test")
        w.add_metadata("fbid", metadata)
        for topic, (message, msgs) in topics.items():
            sid = w.register_schema(message.name, "ros2msg", message.data)
            cid = w.register_channel(topic, "cdr", sid)
            for t, data in msgs:
                w.add_message(cid, t, data, t)
        w.finish()
    return path


def control_messages(header: LogHeader, stamps: list[int]) -> list[tuple[int, bytes]]:
    enc = Encoder(layouts(header)[Topic.CONTROL])
    return [(t, enc.pack(t // 10**9, t % 10**9)) for t in stamps]


def meta_with_spec(header: LogHeader, **changes: Any) -> dict[str, str]:
    """The header's metadata with robot spec fields replaced (None deletes the key)."""
    meta = header.to_metadata()
    spec = json.loads(meta[MetaKey.ROBOT_SPEC])
    for k, v in changes.items():
        if v is None:
            spec.pop(k, None)
        else:
            spec[k] = v
    meta[MetaKey.ROBOT_SPEC] = json.dumps(spec)
    return meta


# ---------------------------------------------------------------------------------------------
# 1. The bad-log ladder
# ---------------------------------------------------------------------------------------------
def test_empty_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An empty file: LogFormatError naming the file; exit 4, one line."""
    path = write_bytes(tmp_path, b"")
    with pytest.raises(LogFormatError, match=r"bad\.mcap: empty file \(0 bytes\), not an MCAP log"):
        open_log(path)
    one_line_error(["replay", str(path)], capsys, 4, "empty file")


def test_not_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A text file is not MCAP: the message shows how it starts; exit 4."""
    path = write_bytes(tmp_path, b"time,q0,q1\n0,1,2\n")
    with pytest.raises(LogFormatError, match=r"not an MCAP file \(starts with b'time,q0,'"):
        open_log(path)
    one_line_error(["inspect", str(path)], capsys, 4, "not an MCAP file")


def test_bad_magic_at_start(tmp_path: Path, small_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A valid log whose first magic byte is damaged is refused (nothing says it is MCAP); exit 4."""
    data = bytearray(small_log.read_bytes())
    data[1] ^= 0x20
    path = write_bytes(tmp_path, bytes(data))
    with pytest.raises(LogFormatError, match=r"not an MCAP file \(starts with b'\\x89mCAP"):
        open_log(path)
    one_line_error(["replay", str(path)], capsys, 4, "not an MCAP file")


def test_bad_magic_at_end(tmp_path: Path, small_log: Path, layout: dict[str, Any],
                          capsys: pytest.CaptureFixture[str]) -> None:
    """A damaged closing magic behind an intact footer: a warning, a linear scan, every frame replayed (exit 0)."""
    data = bytearray(small_log.read_bytes())
    data[-1] ^= 0xFF
    path = write_bytes(tmp_path, bytes(data))
    with pytest.warns(LogDamageWarning, match=r"bad\.mcap: bad magic at the end .* footer before it is intact"):
        s = run_replay(path)
    assert s["frames"] == layout["frames"] and len(s["log_damage"]) == 1
    code, err = cli(["replay", str(path), "--quiet"], capsys)
    assert code == 0 and err.startswith("fbid: warning: ") and "bad magic at the end" in err


def test_truncated_mid_chunk(tmp_path: Path, small_log: Path, layout: dict[str, Any],
                             capsys: pytest.CaptureFixture[str]) -> None:
    """Cut in the middle of the third chunk: the frames of the two complete chunks replay, and a warning says
    where the file was cut, how many bytes were lost and up to which time frames are kept (exit 0)."""
    c2 = layout["chunks"][2]
    cut = c2.chunk_start_offset + c2.chunk_length // 2
    path = write_bytes(tmp_path, small_log.read_bytes()[:cut])
    with pytest.warns(LogDamageWarning) as record:
        s = run_replay(path)
    messages = [str(w.message) for w in record]
    end_t = layout["chunks"][1].message_end_time * 1e-9
    assert any(f"truncated at byte {cut}: the chunk at byte {c2.chunk_start_offset}" in m
               and f"{cut - c2.chunk_start_offset} bytes lost (frames up to t = {end_t:.3f} s are kept)" in m
               for m in messages), messages
    with open_log(small_log) as r:
        full = r.read_control().t_ns
    kept = full[full <= layout["chunks"][1].message_end_time]
    assert 0 < s["frames"] <= len(kept) and s["frames"] >= len(kept) - 1  # the frame straddling the cut may go
    code, err = cli(["replay", str(path), "--quiet"], capsys)
    assert code == 0 and "fbid: warning: " in err and "truncated at byte" in err


def _summary_variant(data: bytearray, layout: dict[str, Any], variant: str) -> bytes:
    footer_at, start = layout["footer_at"], layout["summary_start"]
    if variant == "no summary, no footer":
        return bytes(data[:start])  # data section and DataEnd only
    if variant == "footer says no summary":
        footer = struct.pack("<BQQQI", 0x02, 20, 0, 0, 0)
        return bytes(data[:start]) + footer + MAGIC
    if variant == "summary fails its CRC":
        data[start + 20] ^= 0x01
        return bytes(data)
    assert variant == "chunk index points elsewhere"
    # a summary without CRC (crc 0 is allowed) whose first chunk index is shifted by one byte
    ci = layout["chunks"][0]
    needle = struct.pack("<QQQ", ci.message_start_time, ci.message_end_time, ci.chunk_start_offset)
    at = bytes(data).index(needle, start)
    struct.pack_into("<Q", data, at + 16, ci.chunk_start_offset + 1)
    struct.pack_into("<I", data, footer_at + 25, 0)
    return bytes(data)


@pytest.mark.parametrize(
    ("variant", "message"),
    [
        ("no summary, no footer", "no summary section (the file ends at byte"),
        ("footer says no summary", "the footer says the file has no summary section"),
        ("summary fails its CRC", "fails its CRC check; reading by linear scan"),
        ("chunk index points elsewhere", "the summary's chunk index does not match the data section"),
    ],
)
def test_summary_or_index_missing_falls_back_to_linear_scan(
    tmp_path: Path, small_log: Path, layout: dict[str, Any], variant: str, message: str
) -> None:
    """Without a usable summary or chunk index the reader scans the data section linearly: every frame, the
    same values, one warning saying why."""
    path = write_bytes(tmp_path, _summary_variant(bytearray(small_log.read_bytes()), layout, variant))
    with pytest.warns(LogDamageWarning, match=re_escape(message)), open_log(path) as r:
        assert not r.complete
        c = r.read_control()
        events = r.events()
    with open_log(small_log) as r:
        full = r.read_control()
        full_events = r.events()
    np.testing.assert_array_equal(c.t_ns, full.t_ns)
    np.testing.assert_array_equal(c.tau_ff, full.tau_ff)
    assert events == full_events


def re_escape(text: str) -> str:
    import re

    return re.escape(text)


def _set_chunk_field(data: bytearray, at: int, offset: int, fmt: str, value: int) -> None:
    """Chunk record body: start time (0), end time (8), uncompressed size (16), uncompressed CRC (24)."""
    struct.pack_into(fmt, data, at + 9 + offset, value)


def test_corrupt_chunk_is_skipped_naming_the_time_range(
    tmp_path: Path, small_log: Path, layout: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """A chunk whose CRC does not match is skipped; the warning names its byte offset and the time range lost;
    the other chunks replay (exit 0) and the summary lists the damage."""
    ci = layout["chunks"][1]
    data = bytearray(small_log.read_bytes())
    crc = struct.unpack_from("<I", data, ci.chunk_start_offset + 9 + 24)[0]
    _set_chunk_field(data, ci.chunk_start_offset, 24, "<I", crc ^ 0x1)
    path = write_bytes(tmp_path, bytes(data))
    t0, t1 = ci.message_start_time, ci.message_end_time
    expected = (f"corrupt chunk at byte {ci.chunk_start_offset} (CRC mismatch): skipped, messages from "
                f"t = {t0 * 1e-9:.3f} s to {t1 * 1e-9:.3f} s ({t0}..{t1} ns) lost")
    with pytest.warns(LogDamageWarning, match=re_escape(expected)):
        s = run_replay(path, summary=tmp_path / "s.json")
    with open_log(small_log) as r:
        full = r.read_control().t_ns
    lost = int(np.sum((full >= t0) & (full <= t1)))
    assert layout["frames"] - lost <= s["frames"] < layout["frames"]
    assert json.loads((tmp_path / "s.json").read_text())["log_damage"] == [f"{path}: {expected}"]
    code, err = cli(["replay", str(path), "--quiet"], capsys)
    assert code == 0 and "CRC mismatch" in err


@pytest.mark.filterwarnings("ignore::pipeline.errors.LogDamageWarning")  # damage is the premise; the error is tested
@pytest.mark.parametrize("where", ["chunk uncompressed size", "zstd frame size", "chunk records length",
                                   "record length (finalized)", "record length (truncated)"])
def test_huge_declared_size_is_refused_before_allocating(
    tmp_path: Path, small_log: Path, layout: dict[str, Any], where: str
) -> None:
    """A chunk or record declaring an absurd size (2**62 bytes) is refused from the header alone: a skipped
    chunk (warning), or our error for a record in a finalized file, or the end of a truncated file; peak
    Python memory stays far below the declared size."""
    import tracemalloc

    data = bytearray(small_log.read_bytes())
    ci = layout["chunks"][1]
    if where == "chunk uncompressed size":
        _set_chunk_field(data, ci.chunk_start_offset, 16, "<Q", 2**62)
        expect: Any = (LogDamageWarning, "declares 4611686018427387904 bytes uncompressed, above the")
    elif where == "zstd frame size":
        body = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4
        (clen,) = struct.unpack_from("<I", data, body)  # compression string length ("zstd")
        frame = body + 4 + clen + 8
        assert data[frame : frame + 4] == b"\x28\xb5\x2f\xfd"  # zstd magic
        descriptor = data[frame + 4]  # frame content size: flag bits 7-6, single-segment bit 5, dict id bits 1-0
        fcs_at = frame + 5 + (0 if descriptor & 0x20 else 1) + (0, 1, 2, 4)[descriptor & 3]
        fcs_len = (1 if descriptor & 0x20 else 0, 2, 4, 8)[descriptor >> 6]
        assert fcs_len
        data[fcs_at : fcs_at + fcs_len] = b"\xff" * fcs_len
        expect = (LogDamageWarning, "its zstd frame declares ")
    elif where == "chunk records length":
        # the u64 length of the chunk's records, after its compression string: inside a record of the right
        # length, so no record-size limit sees it (found by the fuzzer: the library asked for 83 GB at once)
        body = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4
        (clen,) = struct.unpack_from("<I", data, body)
        struct.pack_into("<Q", data, body + 4 + clen, 2**62)
        # without the summary the chunks are found by the linear scan; the records are still all there (the field
        # is the record's last): read up to the record's end, they decompress and pass their CRC
        data = data[: layout["summary_start"]]
        expect = (LogDamageWarning, "no summary section")
    else:
        # the URDF attachment record (before the first chunk) claims 2**62 bytes
        at = data.index(b"\x0a\x00\x00\x00robot.urdf") - 9 - 16
        assert data[at] == 0x09  # opcode Attachment: length, log_time, create_time, name
        struct.pack_into("<Q", data, at + 1, 2**62)
        if where == "record length (finalized)":
            expect = (LogFormatError, f"the record at byte {at} claims 4611686018427387904 bytes, past the end")
        else:
            data = data[: layout["summary_start"]]
            expect = (LogDamageWarning, "truncated at byte")
    path = write_bytes(tmp_path, bytes(data))
    tracemalloc.start()
    try:
        kind, match = expect
        if kind is LogFormatError:
            with pytest.raises(LogFormatError, match=re_escape(match)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", LogDamageWarning)
                    open_log(path)
        else:
            with pytest.warns(LogDamageWarning, match=re_escape(match)):
                try:
                    with open_log(path) as r:
                        frames = r.read_control().n_frames
                except FbidError:
                    pass  # the truncated file lost its metadata: our error, after the warning
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20
    if where == "chunk records length":
        assert frames == layout["frames"]


def test_unknown_schema_version(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A log of another schema version is refused, naming both versions; exit 4."""
    meta = {**biped_header().to_metadata(), MetaKey.SCHEMA_VERSION: "99"}
    path = raw_log(tmp_path / "v99.mcap", meta, {})
    with pytest.raises(LogFormatError, match="log schema_version '99'; this reader reads schema_version '1'"):
        open_log(path)
    one_line_error(["replay", str(path)], capsys, 4, "schema_version '99'")


def test_mismatched_schema(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """/fbid/control carrying another message type is refused, naming the type found and the one expected."""
    path = raw_log(tmp_path / "mismatch.mcap", biped_header().to_metadata(),
                   {"/fbid/control": (schema.STRING, [(0, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00")])})
    one_line_error(["replay", str(path)], capsys, 4,
                   "channel '/fbid/control' has schema 'std_msgs/msg/String' with encoding 'cdr'; expected "
                   "'fbid_msgs/msg/ControlFrame'")


def test_required_channel_missing_lists_the_channels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No /fbid/control: MissingChannelError listing the channels the log has; exit 4."""
    path = raw_log(tmp_path / "nocontrol.mcap", biped_header().to_metadata(),
                   {"/robot_description": (schema.STRING, [(0, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00")])})
    with open_log(path) as r, pytest.raises(MissingChannelError, match=re_escape(
            "no channel '/fbid/control'; the log has ['/robot_description']")):
        r.iter_control()
    one_line_error(["replay", str(path)], capsys, 4, "the log has ['/robot_description']")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"urdf_xml": None}, "spec 'biped' has no URDF (neither 'urdf_xml' nor 'urdf')"),
        ({"urdf_xml": None, "urdf": "/etc/hostname"}, "'urdf' is a file name but no base directory is known"),
        ({"urdf_xml": "<robot name='biped'><link name="}, "URDF is not valid XML"),
        ({"urdf_xml": "<a/>"}, "URDF root element is <a>, not <robot>"),
        ({"urdf_xml": "<robot name='biped'><link name='pelvis'/><link name='a'/><joint name='j0' type='revolute'>"
                      "<parent link='pelvis'/><child link='a'/><axis xyz='0 1 0'/></joint></robot>"},
         "LogHeader.joint_names do not match the movable joints of robot 'biped': missing ['j0']"),
    ],
    ids=["missing", "a file name (never read)", "unparsable", "not a robot", "other joints"],
)
def test_bad_urdf(tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict[str, Any], message: str) -> None:
    """The log's URDF missing, unparsable, or naming joints the data does not have: LogFormatError naming the
    file and the problem; exit 4."""
    path = raw_log(tmp_path / "urdf.mcap", meta_with_spec(biped_header(), **change), {})
    with pytest.raises(LogFormatError, match=re_escape(message)):
        open_log(path)
    one_line_error(["replay", str(path)], capsys, 4, message)


def test_urdf_element_the_parser_rejects_is_a_model_error(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """Found by the fuzzer: a bit flip in an inertia value (``izz="x..."``) made urdfdom print errors on stderr
    and Pinocchio build a model without that link's inertia, silently. Now it is a ModelError quoting the
    parser (one line, nothing else on stderr); exit 3."""
    spec = sims.robots.load("biped")
    urdf = spec.urdf_xml.replace('izz="', 'izz="x', 1)
    path = raw_log(tmp_path / "izz.mcap", meta_with_spec(biped_header(), urdf_xml=urdf), {})
    one_line_error(["replay", str(path)], capfd, 3,  # capfd: what the C++ parser writes to fd 2 counts too
                   "URDF could not be parsed: Inertial: inertia element izz is not a valid double (Could not parse "
                   "inertial element for Link [")


def test_urdf_with_a_singular_mass_matrix_is_a_model_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Found by the fuzzer: one bit flip turned a joint axis ``0 0 1`` into ``0 0 0``; the singular mass matrix
    then failed deep in eq 6 with numpy's LinAlgError (a traceback). Now the model is refused, naming the
    joint; exit 3."""
    spec = sims.robots.load("biped")
    tag = '<joint name="l_ankle_rot" type="revolute">'
    start = spec.urdf_xml.index(tag)
    axis = spec.urdf_xml.index("<axis xyz=", start)
    end = spec.urdf_xml.index("/>", axis)
    urdf = spec.urdf_xml[:axis] + '<axis xyz="0 0 0"' + spec.urdf_xml[end:]
    path = raw_log(tmp_path / "axis.mcap", meta_with_spec(biped_header(), urdf_xml=urdf), {})
    one_line_error(["replay", str(path)], capsys, 3,
                   "URDF gives a singular mass matrix: joints ['l_ankle_rot'] move no inertia")


@pytest.mark.parametrize(("stamps", "message"), [([0, 4, 2], "stamps do not increase: 2 ns follows 4 ns"),
                                                  ([0, 2, 2], "stamps do not increase: 2 ns follows 2 ns")],
                         ids=["non-monotonic", "duplicate"])
def test_non_monotonic_or_duplicate_timestamps(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               stamps: list[int], message: str) -> None:
    """Control stamps going back or repeating: LogFormatError naming both stamps; exit 4."""
    h = biped_header()
    path = raw_log(tmp_path / "stamps.mcap", h.to_metadata(),
                   {"/fbid/control": (schema.CONTROL_FRAME, control_messages(h, stamps))})
    with open_log(path) as r, pytest.raises(LogFormatError, match=message):
        r.read_control()
    one_line_error(["replay", str(path)], capsys, 4, message)


@pytest.mark.parametrize(("field", "index", "value", "message"), [
    ("q", 10, np.nan, "/fbid/control q is nan at t_ns=10000000 (joint "),
    ("q", 3, np.inf, "/fbid/control q is inf at t_ns=10000000 (quaternion x)"),
    ("tau", 0, -np.inf, "/fbid/control tau is -inf at t_ns=10000000 (joint "),
    ("tau", 2, 1e200, "/fbid/control tau is 1e+200 at t_ns=10000000 (joint "),
    ("truth", 5, 3e155, "/fbid/contact_truth force is 3e+155 at t_ns=10000000 (point 'l_foot_c1', z)"),
], ids=["nan joint", "inf quaternion", "-inf torque", "absurd torque", "absurd truth force"])
def test_nan_or_inf_values(tmp_path: Path, capsys: pytest.CaptureFixture[str], field: str, index: int,
                           value: float, message: str) -> None:
    """A NaN, an Inf or an absurd value (beyond +-1e100, found by the fuzzer: squares overflowed) in a value the
    replay uses: InputError naming the field, the frame and the element; exit 2."""
    spec = sims.robots.load("biped")
    model = spec.model()
    points = tuple(c.name for c in spec.contact_points)
    h = biped_header(spec, truth=points)
    path = tmp_path / "nan.mcap"
    n, nv = model.n_joints, model.nv
    with LogWriter(path, h) as w:
        for k in range(10):
            q, tau, force = nominal_q(spec, model), np.zeros(n), np.zeros((len(points), 3))
            if k == 5:
                {"q": q, "tau": tau, "truth": force.reshape(-1)}[field][index] = value
            w.write_frame(k * DT_NS, q, np.zeros(nv), np.zeros(nv), q[7:], np.zeros(n), np.zeros(n), np.zeros(n),
                          tau, np.zeros(h.n_contacts, bool))
            w.write_truth(k * DT_NS, force, np.zeros((len(points), 3)), np.zeros(len(points), bool))
    with pytest.raises(InputError, match=re_escape(message)):
        run_replay(path)
    one_line_error(["replay", str(path), "--quiet"], capsys, 2, message)


def test_contact_set_naming_unknown_points(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """contact_names naming a point the robot spec lacks: LogFormatError listing the valid contacts (exit 4);
    ground-truth points the spec lacks: ModelMismatchError naming them (exit 3)."""
    h = biped_header()
    meta = {**h.to_metadata(), MetaKey.CONTACT_NAMES: json.dumps(["l_foot_c0", "nose"])}
    path = raw_log(tmp_path / "nose.mcap", meta, {})
    one_line_error(["replay", str(path)], capsys, 4, "unknown contact 'nose'; valid contacts: l_foot_c0")
    h2 = biped_header(truth=("l_foot_c0", "tail"))
    path2 = raw_log(tmp_path / "tail.mcap", h2.to_metadata(),
                    {"/fbid/control": (schema.CONTROL_FRAME, control_messages(h2, [0, 2]))})
    with pytest.raises(ModelMismatchError, match=re_escape("log names contacts the robot spec does not define: "
                                                           "['tail']")):
        run_replay(path2)
    one_line_error(["replay", str(path2)], capsys, 3, "['tail']")


def test_bad_weights_in_the_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The eq-16 weights a log records are untrusted too: a non-number or a non-positive weight is a
    LogFormatError naming the joint (exit 4), an unknown joint an error listing the valid ones."""
    for weights, code, message in (({"l_knee_flex": "heavy"}, 4, "controller weight of joint 'l_knee_flex' must "
                                    "be a positive number, got 'heavy'"),
                                   ({"l_knee_flex": -1}, 4, "got -1"),
                                   ({"nose": 1.0}, 3, "unknown joint 'nose'; valid joints: ")):
        spec = sims.robots.load("biped")
        h = LogHeader(spec, spec.model().joint_names, (), (), "synthetic", "pdff", 0, DT_NS, DT_NS // 2,
                      {"controller": {"weights": weights}})
        path = tmp_path / "w.mcap"
        path.unlink(missing_ok=True)
        with LogWriter(path, h):
            pass
        one_line_error(["replay", str(path)], capsys, code, message)


def test_log_of_zero_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A complete log without control frames: InputError saying so, no output written; exit 2."""
    path = tmp_path / "empty.mcap"
    with LogWriter(path, biped_header()) as w:
        w.write_event(0, "end", {"frames": 0})
    with pytest.raises(InputError, match=r"empty\.mcap: the log has no control frames to replay"):
        run_replay(path)
    one_line_error(["replay", str(path), "--table", str(tmp_path / "t.parquet")], capsys, 2, "no control frames")
    assert not list(tmp_path.glob("t.parquet*"))


# ---------------------------------------------------------------------------------------------
# 2. Untrusted content
# ---------------------------------------------------------------------------------------------
def test_nothing_in_a_log_is_executed_or_unpickled() -> None:
    """The replay core has no code path that executes or unpickles data: no pickle, marshal, shelve, eval,
    exec or dynamic import in pipeline/ (the stdlib process pool pickles our own function names only, in
    pipeline/batch, never log content)."""
    import re

    banned = re.compile(r"\bimport (pickle|marshal|shelve|dill|cloudpickle)\b|\b(pickle|marshal)\.loads?\(|"
                        r"(?<![\w.])(eval|exec)\(|__import__\(|importlib|allow_pickle=True|yaml\.load\(")
    hits = [f"{p.name}:{i}: {line.strip()}" for p in sorted((ROOT / "pipeline").rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if banned.search(line)]
    assert hits == []


def test_urdf_mesh_paths_cannot_make_the_replay_read_files(tmp_path: Path) -> None:
    """A log whose URDF names mesh files outside (an absolute path, ../, package://) and whose robot name is a
    path: the Rerun recording is written without opening any of them (a FIFO proves it: opening it for
    reading would be seen), with a warning; nothing is written outside the output."""
    fifo = tmp_path / "secret.stl"
    os.mkfifo(fifo)
    opened = threading.Event()
    done = threading.Event()

    def watch() -> None:  # a non-blocking writer open succeeds only while someone has the FIFO open to read
        while not done.is_set():
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:
                time.sleep(0.005)
                continue
            opened.set()
            os.close(fd)
            return

    spec = sims.robots.load("biped")
    d = spec.to_dict()
    escape = f"fbid_escape_{os.getpid()}"
    d["name"] = f"../../../{escape}"
    mesh = (f'<visual><geometry><mesh filename="{fifo}"/></geometry></visual>'
            f'<collision><geometry><mesh filename="../../{fifo.name}"/></geometry></collision>'
            '<visual><geometry><mesh filename="package://x/y.dae"/></geometry></visual>')
    d["urdf_xml"] = d["urdf_xml"].replace('<link name="pelvis">', f'<link name="pelvis">{mesh}', 1)
    assert mesh in d["urdf_xml"]
    spec2 = RobotSpec.from_dict(d)
    model = spec2.model()
    h = LogHeader(spec2, model.joint_names, (), (), "hostile", "pd", 0, DT_NS, DT_NS // 2)
    path = tmp_path / "hostile.mcap"
    with LogWriter(path, h) as w:
        for k in range(5):
            q, z = nominal_q(spec, model), np.zeros(model.n_joints)
            w.write_frame(k * DT_NS, q, np.zeros(model.nv), np.zeros(model.nv), q[7:], z, z, z, z, [])
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        with pytest.warns(LogDamageWarning, match=r"names 3 mesh or texture file\(s\) .* not read"):
            run_replay(path, rrd=tmp_path / "out" / "r.rrd")
    finally:
        done.set()
        watcher.join(5)
    assert not opened.is_set(), "something opened the mesh file named by the log"
    assert (tmp_path / "out" / "r.rrd").stat().st_size > 0
    for parent in (Path(os.sep), tmp_path.parent, Path("/tmp")):
        assert not (parent / f"{escape}.urdf").exists()


def test_hostile_attachment_names_are_never_used_as_paths(tmp_path: Path, small_log: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A log whose extra attachments are named like paths outside the user's directories (absolute, ``..``)
    replays exactly as the clean log: only the ``robot.urdf`` attachment is read, as text, and no file is
    created from an attachment's name anywhere."""
    from mcap.reader import make_reader

    work, outside = tmp_path / "work", tmp_path / "outside"
    work.mkdir()
    outside.mkdir()
    hostile = tmp_path / "hostile.mcap"
    names = [str(outside / "abs.txt"), "../outside/rel.txt", "../../../../tmp/fbid_escape.txt", "robot.urdf/../x"]
    with open(small_log, "rb") as src, open(hostile, "wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start(profile="ros2", library="hostile-test")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for name in names:
            w.add_attachment(0, 0, name, "text/plain", b"payload")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if sch is not None and sch.id not in schema_ids:
                schema_ids[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
            if ch.id not in channel_ids:
                channel_ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                        schema_ids.get(ch.schema_id, 0), dict(ch.metadata))
            w.add_message(channel_ids[ch.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        w.finish()
    with open(hostile, "rb") as f:  # the hostile names are really in the file
        assert {a.name for a in make_reader(f).iter_attachments()} == {"robot.urdf", *names}
    monkeypatch.chdir(work)
    clean = run_replay(small_log, ReplayConfig(), summary=work / "clean.json", rrd=work / "clean.rrd")
    dirty = run_replay(hostile, ReplayConfig(), summary=work / "dirty.json", rrd=work / "dirty.rrd")
    assert dirty["frames"] == clean["frames"] > 0
    assert dirty["tau_ff_max_error_Nm"] == clean["tau_ff_max_error_Nm"]
    assert dirty["contact_force_error_rms_N"] == clean["contact_force_error_rms_N"]
    assert sorted(p.name for p in work.iterdir()) == ["clean.json", "clean.rrd", "dirty.json", "dirty.rrd"]
    assert list(outside.iterdir()) == []
    assert not Path("/tmp/fbid_escape.txt").exists()


def test_output_path_is_never_the_input(tmp_path: Path, small_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An output naming the input log (the same path, a symlink or a hard link to it) is refused before
    anything is written; the log is untouched; exit 2."""
    log = tmp_path / "run.parquet"  # a log with a table-like name
    log.write_bytes(small_log.read_bytes())
    before = log.read_bytes()
    (tmp_path / "link.json").symlink_to(log)
    os.link(log, tmp_path / "hard.json")
    for option, out in (("--table", log), ("--summary", tmp_path / "link.json"),
                        ("--summary", tmp_path / "hard.json")):
        one_line_error(["replay", str(log), option, str(out), "--quiet"], capsys, 2, "would overwrite the input log")
    assert log.read_bytes() == before


# ---------------------------------------------------------------------------------------------
# 3. Degenerate numerics
# ---------------------------------------------------------------------------------------------
def _twin_spec(offset_m: float) -> RobotSpec:
    """The biped plus a contact point ``offset_m`` beside l_foot_c0: nearly dependent rows of J_C."""
    d = sims.robots.load("biped").to_dict()
    twin = dict(d["contact_points"]["l_foot_c0"])
    off = list(twin["offset_m"])
    off[1] += offset_m
    twin["offset_m"] = off
    d["contact_points"]["l_foot_twin"] = twin
    return RobotSpec.from_dict(d)


DEGENERATE = {
    # case: (contacts active per frame (frame index, rng) -> names, check on the table)
    "flight": (lambda k, rng, names: [],
               lambda t: (t["rank_J"] == 0).all() and t["underactuated"].all() and (t["n_contacts"] == 0).all()),
    "underactuated stance": (lambda k, rng, names: ["l_foot_c0"],
                             lambda t: (t["rank_J"] == 3).all() and t["underactuated"].all()),
    "rank deficient": (lambda k, rng, names: list(names),
                       lambda t: (t["rows_J"] == 3 * 9 + 12).all() and (t["rank_J"] == 12).all()),
    "nearly singular": (lambda k, rng, names: ["l_foot_c0", "l_foot_twin", "r_foot_frame"],
                        lambda t: (t["rank_J"] == 11).all() and (t["cond_J"] > 1e4).all()),
    "contacts change every frame": (
        lambda k, rng, names: [n for n in names if rng.random() < 0.4] if k % 2 else [],
        lambda t: (t["jump_class"].iloc[1:] != "").all() and t["rank_J"].nunique() > 3),
}


@pytest.mark.parametrize("case", list(DEGENERATE))
def test_degenerate_frames_replay_with_flags_and_no_nan(tmp_path: Path, case: str) -> None:
    """Flight, an under-actuated stance, dependent rows, nearly dependent rows (cond_J ~ 1e5) and a contact set
    changing every frame all replay without an exception; the flags in the table say what happened, and no
    output is NaN except where it is undefined (the first frame's jumps, the last frame's measured-acceleration
    estimate, raw-Q jumps of dependent rows)."""
    spec = _twin_spec(1e-5)
    model = spec.model()
    names = tuple(c.name for c in spec.all_contacts)
    h = biped_header(spec, contacts=names)
    choose, check = DEGENERATE[case]
    rng = np.random.default_rng(7)
    path = tmp_path / "degenerate.mcap"
    n, nv = model.n_joints, model.nv
    with LogWriter(path, h) as w:
        for k in range(40):
            q = nominal_q(spec, model)
            q[7:] += 0.05 * rng.standard_normal(n)
            v, qdd, tau = 0.1 * rng.standard_normal(nv), rng.standard_normal(nv), 10 * rng.standard_normal(n)
            active = set(choose(k, rng, names))
            w.write_frame(k * DT_NS, q, v, qdd, q[7:], v[6:], tau, np.zeros(n), tau, [c in active for c in names])
    table = pd.concat(b.table for b in replay_frames(open_log(path), ReplayConfig(batch_frames=16)))
    assert len(table) == 40 and check(table), table[["rank_J", "rows_J", "cond_J", "underactuated"]].describe()
    num = table.select_dtypes("number")
    # NaN where a value is undefined: the forward difference at the log's last frame, a margin with no foot to check
    diff = [c for c in num.columns if c.startswith(("f_eq17_diff_", "f_err_eq17_diff"))]
    always = [c for c in num.columns if not c.startswith(("jump_", "margin_")) and c not in diff]
    assert not num[always].isna().any().any(), num[always].columns[num[always].isna().any()].tolist()
    assert diff and not num[diff].iloc[:-1].isna().any().any()
    jumps = [c for c in num.columns if c.startswith("jump_") and c != "jump_Q_raw"]
    assert not num[jumps].iloc[1:].isna().any().any()
    assert np.isfinite(num[[c for c in always if c != "cond_A"]].to_numpy()).all()


# ---------------------------------------------------------------------------------------------
# 4. Recording faults
# ---------------------------------------------------------------------------------------------
def _start_recording(tmp_path: Path, duration_s: float = 30.0, command: str = "run") -> tuple[
        subprocess.Popen[str], Path]:
    """``fbid-sim run biped_stand --controller pdff`` to ``rec.mcap``, or ``fbid-sim record biped_stand`` (its
    controllers pd then pdff) into ``tmp_path``; returns the process and the first log's path."""
    if command == "run":
        path = tmp_path / "rec.mcap"
        args = ["run", "biped_stand", "--controller", "pdff", "--out", str(path)]
    else:
        path = tmp_path / "biped_stand_pd.mcap"
        args = ["record", "biped_stand", "--out-dir", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "sims.cli", *args, "--duration", str(duration_s), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    return proc, path


def _wait_for_chunks(proc: subprocess.Popen[str], part: Path, timeout_s: float = 60.0) -> int:
    """Frames in the complete chunks of the growing ``.part``, once it has one."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        if part.exists() and part.stat().st_size > 100_000:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", LogDamageWarning)
                try:
                    with open_log(part) as r:
                        frames = r.read_control().n_frames
                except FbidError:
                    frames = 0
            if frames > 0:
                return frames
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("the recording did not produce a chunk in time")


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("sig", "command"), [(signal.SIGINT, "record"), (signal.SIGTERM, "run"),
                                              (signal.SIGTERM, "record")],
                         ids=["SIGINT record", "SIGTERM run", "SIGTERM record"])
@pytest.mark.slow
def test_interrupted_recording_is_closed_properly(tmp_path: Path, sig: signal.Signals, command: str) -> None:
    """SIGINT or SIGTERM during ``fbid-sim run`` or ``record``: exit 130, the log renamed and finalized (summary
    written), every frame up to the signal kept (consecutive stamps from 0), an ``interrupted`` event naming
    the signal before the ``end`` event; ``record`` starts no further run."""
    proc, path = _start_recording(tmp_path, command=command)
    part = path.with_name(path.name + ".part")
    seen = _wait_for_chunks(proc, part)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert f"interrupted by {sig.name}" in err and "Traceback" not in err
    assert path.exists() and not part.exists()
    assert sorted(p.name for p in tmp_path.glob("*.mcap*")) == [path.name]
    with warnings.catch_warnings():
        warnings.simplefilter("error", LogDamageWarning)  # a properly closed log: no damage at all
        with open_log(path) as r:
            assert r.complete
            c = r.read_control()
            events = r.events()
    assert c.n_frames >= seen
    np.testing.assert_array_equal(c.t_ns, np.arange(c.n_frames) * DT_NS)
    assert [e.kind for e in events[-2:]] == ["interrupted", "end"]
    assert events[-2].detail == {"signal": sig.name, "frames": c.n_frames}


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_killed_recording_replays_up_to_the_last_complete_chunk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGKILL during ``fbid-sim run`` leaves ``rec.mcap.part``; ``fbid replay`` reads it up to its last complete
    chunk: exit 0, warnings saying what is missing, every complete frame replayed."""
    proc, path = _start_recording(tmp_path)
    part = tmp_path / "rec.mcap.part"
    _wait_for_chunks(proc, part)
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL and not path.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogDamageWarning)
        with open_log(part) as r:
            frames = r.read_control().n_frames
    out = tmp_path / "s.json"
    code, err = cli(["replay", str(part), "--summary", str(out), "--quiet"], capsys)
    assert code == 0 and "fbid: warning: " in err and "no summary section" in err
    s = json.loads(out.read_text())
    assert s["frames"] == frames > 0 and s["log_damage"]
    assert s["tau_ff_max_error_Nm"] < 1e-9  # the kept frames are exact


def test_diverging_simulation_ends_with_an_event() -> None:
    """A plant whose state turns non-finite ends the run at once with a ``fall`` event saying so, then ``end``."""
    setup = prepare(get_scenario("biped_stand"), "pd", duration_s=1.0)
    calls = {"n": 0}
    finite = setup.plant.finite

    def diverges_after_20() -> bool:
        calls["n"] += 1
        return calls["n"] <= 20 and finite()

    setup.plant.finite = diverges_after_20  # type: ignore[method-assign]
    sink = MemorySink()
    result = simulate(setup, sink)
    assert result.fell and 0 < result.frames <= 20 and len(sink.t_ns) == result.frames
    kinds = [e[1] for e in result.events]
    assert kinds[-2:] == ["fall", "end"]
    assert result.events[-2][2] == {"reason": "non-finite state (simulation diverged)"}


def test_unwritable_directory_or_full_disk_is_a_clear_error(
    tmp_path: Path, small_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A log or replay output that cannot be written is an OutputError naming the file (exit 5): a directory
    that cannot exist (under a regular file), and a full disk (writes to /dev/full fail with ENOSPC)."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match=r"file/x\.mcap\.part: cannot create the log"):
        LogWriter(blocker / "x.mcap", biped_header())
    one_line_error(["replay", str(small_log), "--table", str(blocker / "t.parquet"), "--quiet"], capsys, 5,
                   "t.parquet: cannot write the output")
    w = LogWriter(tmp_path / "full.mcap", biped_header(), chunk_size=1024)
    w._out._raw.close()
    w._out._raw = open("/dev/full", "wb", buffering=0)  # closed below
    spec = sims.robots.load("biped")
    model = spec.model()
    q, z = nominal_q(spec, model), np.zeros(model.n_joints)
    with pytest.raises(OutputError, match=r"full\.mcap\.part: cannot write the log: No space left on device"):
        for k in range(100):
            w.write_frame(k * DT_NS, q, np.zeros(model.nv), np.zeros(model.nv), q[7:], z, z, z, z,
                          np.zeros(8, bool))
    w._out.close()


def test_existing_log_is_never_overwritten_without_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``fbid-sim run --out EXISTING`` refuses (exit 2, the file untouched) unless ``--force``."""
    path = tmp_path / "keep.mcap"
    path.write_bytes(b"precious")
    code = sims.cli.main(["run", "biped_stand", "--controller", "pd", "--duration", "0.02", "--out", str(path),
                          "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "file exists; pass overwrite=True (--force)" in err and len(err.strip().splitlines()) == 1
    assert path.read_bytes() == b"precious"
    with pytest.raises(OutputExistsError):
        LogWriter(path, biped_header())


# ---------------------------------------------------------------------------------------------
# Closed output pipes
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["pipeline", "inspect", "--json", "{log}"], ["sims.cli", "list"]],
                         ids=["fbid inspect", "fbid-sim list"])
def test_closed_output_pipe_is_quiet(small_log: Path, argv: list[str]) -> None:
    """``fbid inspect LOG | head -1`` with the reader gone before the output: no traceback, no message,
    exit 141 (128 + SIGPIPE)."""
    args = [a.format(log=small_log) for a in argv]
    proc = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader of the pipe is gone before the command prints (imports take > 0.3 s)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == EXIT_BROKEN_PIPE, err
    assert err == ""


# ---------------------------------------------------------------------------------------------
# 5. Fuzzing
# ---------------------------------------------------------------------------------------------
def _edit_inside_chunk(data: bytes, blocks: list[tuple[int, int]], a: int, b: int) -> bytes:
    """Flip a bit inside a chunk's *decompressed* records, recompress and fix the chunk's CRC and sizes: damage
    the CRC cannot catch (a buggy writer), reaching the record and CDR parsers. The chunk changes length, so
    the summary's chunk index no longer matches (the reader falls back to a linear scan)."""
    import zstandard
    from mcap.data_stream import ReadDataStream, RecordBuilder
    from mcap.records import Chunk

    start, _ = blocks[a % len(blocks)]
    if data[start] != 0x06:
        return data
    (length,) = struct.unpack_from("<Q", data, start + 1)
    chunk = Chunk.read(ReadDataStream(io.BytesIO(data[start + 9 : start + 9 + length])))
    records = bytearray(zstandard.ZstdDecompressor().decompress(chunk.data))
    records[b % len(records)] ^= 1 << (b % 8)
    chunk.data = zstandard.compress(bytes(records))
    chunk.uncompressed_crc = zlib.crc32(records)
    rb = RecordBuilder()
    chunk.write(rb)
    return data[:start] + bytes(rb.end()) + data[start + 9 + length :]


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
                    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
                    max_leaves=12)
SPEC_KEYS = ["name", "urdf_xml", "contact_points", "feet", "foot_frames", "foot_contact", "nominal_q",
             "nominal_base_height_m"]


@settings(max_examples=2 * FUZZ_EXAMPLES, deadline=None, database=None, derandomize=FUZZ_DERANDOMIZE)
@given(key=st.sampled_from([str(k) for k in MetaKey] + SPEC_KEYS), value=JSON,
       inner=st.sampled_from(["", "l_foot_c0", "l_foot"]))
@pytest.mark.slow
def test_fuzzed_metadata_values_raise_only_our_errors(key: str, value: Any, inner: str) -> None:
    """Any JSON value in place of a metadata key or a robot spec field (or one contact point or foot inside
    it) gives a header or a LogFormatError; never another exception (no file needed: the parser directly)."""
    meta = biped_header().to_metadata()
    if key in SPEC_KEYS:
        spec = json.loads(meta[MetaKey.ROBOT_SPEC])
        if inner and key in ("contact_points", "feet") and inner in spec[key]:
            spec[key][inner] = value
        else:
            spec[key] = value
        meta[MetaKey.ROBOT_SPEC] = json.dumps(spec)
    else:
        meta[key] = value if isinstance(value, str) else json.dumps(value)
    try:
        LogHeader.from_metadata(meta, "fuzz.mcap")
    except LogFormatError as err:
        assert str(err).startswith("fuzz.mcap: ")


def _mutate(data: bytes, blocks: list[tuple[int, int]], ops: list[tuple[str, int, int]]) -> bytes:
    out = bytearray(data)
    pristine = True  # chunk offsets still hold: an edit inside a chunk can find its chunk
    for kind, a, b in ops:
        if not out:
            break
        if kind == "inside chunk":
            if pristine:
                out = bytearray(_edit_inside_chunk(bytes(out), blocks, a, b))
        elif kind == "truncate":
            del out[a % (len(out) + 1) :]
        elif kind == "flip":
            i = a % len(out)
            out[i] ^= 1 << (b % 8)
        elif kind == "header":  # the magic, header, metadata and attachment records
            i = a % min(len(out), blocks[0][0])
            out[i] = b % 256
        elif kind == "shuffle" and len(out) == len(data):  # swap two chunk blocks (records + message indexes)
            (s1, e1), (s2, e2) = sorted((blocks[a % len(blocks)], blocks[b % len(blocks)]))
            if s1 != s2:
                out = out[:s1] + out[s2:e2] + out[e1:s2] + out[s1:e1] + out[e2:]
        pristine = False
    return bytes(out)


OPS = st.lists(
    st.tuples(st.sampled_from(["truncate", "flip", "flip", "header", "shuffle", "inside chunk", "inside chunk"]),
              st.integers(0, 2**31), st.integers(0, 2**31)),
    min_size=1, max_size=4,
)


@pytest.mark.slow
@pytest.mark.timeout(120 + 3 * FUZZ_EXAMPLES)
def test_fuzzed_logs_replay_or_raise_only_our_errors(
    tmp_path_factory: pytest.TempPathFactory, small_log: Path, layout: dict[str, Any]
) -> None:
    """Truncations, bit flips, chunk shuffles, header byte edits and CRC-valid edits inside chunks of a valid
    log (FBID_FUZZ_EXAMPLES examples): ``inspect`` and ``replay`` either succeed or raise an FbidError; never
    another exception, never a hang (pytest-timeout)."""
    data = small_log.read_bytes()
    work = tmp_path_factory.mktemp("fuzz") / "fuzz.mcap"
    outcomes: dict[str, int] = {}

    @settings(max_examples=FUZZ_EXAMPLES, deadline=None, database=None, derandomize=FUZZ_DERANDOMIZE,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(OPS)
    def run(ops: list[tuple[str, int, int]]) -> None:
        work.write_bytes(_mutate(data, layout["blocks"], ops))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogDamageWarning)
            try:
                from pipeline.cli.inspect import inspect_log

                inspect_log(work)
                s = run_replay(work, ReplayConfig(batch_frames=64))
                key = "replayed" + (" with damage" if s["log_damage"] else "")
            except FbidError as err:
                key = type(err).__name__
                assert str(err).strip() and "\n" not in str(err)
        outcomes[key] = outcomes.get(key, 0) + 1

    run()
    print(f"fuzz outcomes over {FUZZ_EXAMPLES} examples: {outcomes}")
    assert sum(outcomes.values()) >= FUZZ_EXAMPLES
