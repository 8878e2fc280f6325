"""The MCAP log schema and I/O (pipeline.io: schema, cdr, writer, container, reader) against independent references.

References that share no code with ours: ``mcap_ros2``'s CDR serializer and decoder, the ``mcap``
library's own writer and reader, and Rerun's MCAP importer (``rerun mcap convert``). Logs are
written on the bundled biped with seeded random values; truncated and corrupted files are cut
from real logs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import log_header
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

import pipeline.io.cdr as cdr
import pipeline.io.container as container
import pipeline.io.msgdefs as msgdefs
import pipeline.io.reader as reader
import pipeline.io.schema as schema
import pipeline.io.standard as standard
import pipeline.io.writer as writer
from pipeline import RobotSpec
from pipeline.bench import benchmark_logio
from pipeline.errors import (
    InputError,
    LogDamageWarning,
    LogFormatError,
    MissingChannelError,
    ModelMismatchError,
    UnknownNameError,
)
from pipeline.io import LogWriter, open_log
from pipeline.io.schema import CHANNELS, LogHeader, MetaKey, Topic
from pipeline.io.standard import ARROW_COLORS, arrow_geometry
from pipeline.robot.tf import TransformTree
from pipeline.robot.wrench import wrench_frames

DT_NS = 2_000_000  # 500 Hz control
T0_NS = 1_999_000_000  # a first stamp whose sec and nanosec are both non-zero
SMALL_CHUNK = 16 * 1024  # many chunks from a short log, to exercise chunk boundaries and batching
EVENTS = [
    (0, "contact_switch", {"active": ["l_foot_c0"]}),
    (7, "push_start", {"force_N": [0.0, 40.0, 0.0]}),
    (7, "stumble", {}),
    (60, "push_end", {"note": "ünïcode"}),
    (149, "end", {"frames": 150}),
]


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------
def make_header(spec: RobotSpec, *, truth: bool = True, contacts: bool = True, **kw: Any) -> LogHeader:
    names = tuple(c.name for c in spec.contact_points)
    args: dict[str, Any] = {
        "contacts": names if contacts else (),
        "truth": tuple(f"{n}_truth" for n in names) if truth else (),
        "scenario": "push_recovery",
        "controller": "orthogonal_id",
        "seed": 7,
        "control_dt_ns": DT_NS,
        "parameters": {"kp": 150.0, "weights": [1, 2, 3], "ground": {"model": "plane", "mu": 0.8}},
    }
    renamed = {"joint_names": "joints", "contact_names": "contacts", "truth_point_names": "truth"}
    args.update({renamed.get(k, k): v for k, v in kw.items()})
    return log_header(spec, **args)


def make_run(h: LogHeader, n_frames: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Seeded random frames with the header's sizes (values span many magnitudes and signs)."""
    rng = np.random.default_rng(seed)
    n, nq, nv, nc, p = h.n_joints, h.nq, h.nv, h.n_contacts, h.n_truth_points

    def r(*shape: int) -> np.ndarray:
        return rng.standard_normal(shape) * 10.0 ** rng.integers(-6, 4, size=shape)

    q = r(n_frames, nq)
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    return {
        "t_ns": T0_NS + DT_NS * np.arange(n_frames, dtype=np.int64),
        "q": q,
        "v": r(n_frames, nv),
        "qdd_des": r(n_frames, nv),
        "q_des": r(n_frames, n),
        "v_des": r(n_frames, n),
        "tau_ff": r(n_frames, n),
        "tau_fb": r(n_frames, n),
        "tau": r(n_frames, n),
        "contact_active": rng.random((n_frames, nc)) < 0.5,
        "force": r(n_frames, p, 3),
        "position": r(n_frames, p, 3),
        "in_contact": rng.random((n_frames, p)) < 0.5,
        "wrench": r(n_frames, len(h.robot_spec.feet), 6),
    }


FRAME_FIELDS = ("q", "v", "qdd_des", "q_des", "v_des", "tau_ff", "tau_fb", "tau", "contact_active")


def write_run(path: Path, h: LogHeader, run: dict[str, np.ndarray], **kw: Any) -> Path:
    with LogWriter(path, h, **kw) as w:
        write_frames(w, h, run)
    return path


def write_frames(w: LogWriter, h: LogHeader, run: dict[str, np.ndarray]) -> None:
    events = {k: [(kind, d) for kk, kind, d in EVENTS if kk == k] for k, _, _ in EVENTS}
    for k in range(len(run["t_ns"])):
        t = int(run["t_ns"][k])
        w.write_frame(t, *(run[f][k] for f in FRAME_FIELDS))
        if h.n_truth_points:
            w.write_truth(t, run["force"][k], run["position"][k], run["in_contact"][k])
            w.write_wrenches(t, "truth", run["wrench"][k])
        for kind, detail in events.get(k, []):
            w.write_event(t, kind, detail)


def raw_messages(path: Path) -> list[tuple[str, str, str, int, bytes]]:
    """(topic, schema name, schema text, log_time, data) of every message, read by the mcap library."""
    with open(path, "rb") as f:
        return [
            (c.topic, s.name, s.data.decode(), m.log_time, m.data)
            for s, c, m in make_reader(f).iter_messages(log_time_order=False)
            if s is not None
        ]


def stamp(t: int) -> dict[str, int]:
    return {"sec": t // 10**9, "nanosec": t % 10**9}


def tree_of(h: LogHeader) -> TransformTree:
    frames = wrench_frames(h.robot_spec)
    return TransformTree.from_urdf(h.robot_spec.urdf_xml, {c.name: (c.link, c.offset_m) for c in frames.values()})


def transforms(t: int, pairs: list[tuple[str, str]], values: np.ndarray) -> dict[str, Any]:
    """A TFMessage dict of ``(parent, child)`` pairs with ``values (k, 7)`` [translation, quaternion x y z w]."""
    return {"transforms": [
        {"header": {"stamp": stamp(t), "frame_id": parent}, "child_frame_id": child,
         "transform": {"translation": dict(zip("xyz", row[:3], strict=True)),
                       "rotation": dict(zip("xyzw", row[3:], strict=True))}}
        for (parent, child), row in zip(pairs, values.tolist(), strict=True)]}


def marker_array(t: int, h: LogHeader, source: str, ends: np.ndarray, scale: float, shaft: float) -> dict[str, Any]:
    """The MarkerArray dict of one force source's arrows (ends (n_feet, 3) in each foot's frame)."""
    frames = [c.name for c in wrench_frames(h.robot_spec).values()]
    r, g, b, a = ARROW_COLORS[source]
    xyz = ("x", "y", "z")
    empty_header = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    return {"markers": [
        {"header": {"stamp": stamp(t), "frame_id": frame}, "ns": source, "id": i, "type": 0, "action": 0,
         "pose": {"position": dict.fromkeys(xyz, 0.0), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
         "scale": dict(zip(xyz, (shaft, 2 * shaft, 3 * shaft), strict=True)),
         "color": {"r": r, "g": g, "b": b, "a": a}, "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False,
         "points": [dict.fromkeys(xyz, 0.0), dict(zip(xyz, (scale * ends[i]).tolist(), strict=True))],
         "colors": [], "texture_resource": "", "texture": {"header": empty_header, "format": "", "data": b""},
         "uv_coordinates": [], "text": "", "mesh_resource": "", "mesh_file": {"filename": "", "data": b""},
         "mesh_use_embedded_materials": False}
        for i, frame in enumerate(frames)]}


def expected_messages(h: LogHeader, run: dict[str, np.ndarray], k: int) -> dict[str, dict[str, Any]]:
    """The ROS message of each per-frame topic for frame ``k``, as plain dicts (mcap_ros2's input)."""
    t = int(run["t_ns"][k])
    q, v = run["q"][k].tolist(), run["v"][k].tolist()
    tree = tree_of(h)
    moving = np.concatenate(tree.moving(run["q"][k]), axis=1)
    frames = wrench_frames(h.robot_spec)
    scale, shaft = arrow_geometry(h.robot_spec.nominal_base_height_m, tree.mass_kg * writer.STANDARD_GRAVITY)

    def js(pos: list[float], vel: list[float], eff: list[float]) -> dict[str, Any]:
        header = {"stamp": stamp(t), "frame_id": ""}
        return {"header": header, "name": list(h.joint_names), "position": pos, "velocity": vel, "effort": eff}

    wrenches: dict[str, dict[str, Any]] = {
        schema.wrench_topic("truth", foot): {
            "header": {"stamp": stamp(t), "frame_id": c.name},
            "wrench": {"force": dict(zip("xyz", w[:3], strict=True)), "torque": dict(zip("xyz", w[3:], strict=True))},
        }
        for (foot, c), w in zip(frames.items(), run["wrench"][k].tolist(), strict=True)
    }
    wrenches[schema.wrench_markers_topic("truth")] = marker_array(t, h, "truth", run["wrench"][k][:, :3], scale, shaft)
    return {
        Topic.JOINT_STATES: js(q[7:], v[6:], run["tau"][k].tolist()),
        Topic.JOINT_STATES_DESIRED: js(run["q_des"][k].tolist(), run["v_des"][k].tolist(), run["tau_ff"][k].tolist()),
        Topic.TF: transforms(t, list(zip(tree.parents, tree.children, strict=True)), moving),
        **wrenches,
        Topic.BASE_TWIST: {
            "header": {"stamp": stamp(t), "frame_id": h.base_link},
            "twist": {
                "linear": dict(zip("xyz", v[0:3], strict=True)),
                "angular": dict(zip("xyz", v[3:6], strict=True)),
            },
        },
        Topic.CONTROL: {
            "stamp": stamp(t),
            **{f: run[f][k].tolist() for f in FRAME_FIELDS[:-1]},
            "contact_active": bytes(run["contact_active"][k].astype(np.uint8)),
        },
        Topic.CONTACT_TRUTH: {
            "stamp": stamp(t),
            "force": run["force"][k].ravel().tolist(),
            "position": run["position"][k].ravel().tolist(),
            "in_contact": bytes(run["in_contact"][k].astype(np.uint8)),
        },
    }


@pytest.fixture(scope="module")
def header(biped_spec: RobotSpec) -> LogHeader:
    return make_header(biped_spec)


@pytest.fixture(scope="module")
def run(header: LogHeader) -> dict[str, np.ndarray]:
    return make_run(header, 150)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory, header: LogHeader, run: dict[str, np.ndarray]) -> Path:
    return write_run(tmp_path_factory.mktemp("log") / "run.mcap", header, run, chunk_size=SMALL_CHUNK)


# ---------------------------------------------------------------------------------------------
# Encoding: our CDR bytes against mcap_ros2's serializer and decoder
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow  # decodes or simulates whole logs
def test_cdr_bytes_equal_mcap_ros2_serializer(log: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """Every message the writer produced (all 11 types, random values) is byte-identical to what mcap_ros2's
    generic serializer makes from the same values and the schema text embedded in the file (the TF values from
    TransformTree: their kinematics is checked against Pinocchio in tests/pipeline/robot/test_tf.py)."""
    encoders: dict[str, Any] = {}
    frame = {int(t): k for k, t in enumerate(run["t_ns"])}
    events = iter(EVENTS)
    seen = set()
    log_events = iter(EVENTS)
    for topic, name, text, t, data in raw_messages(log):
        enc = encoders.setdefault(name, serialize_dynamic(name, text)[name])
        k = frame[t]
        if topic == Topic.ROBOT_DESCRIPTION:
            msg: dict[str, Any] = {"data": header.robot_spec.urdf_xml}
        elif topic == Topic.EVENTS:
            kk, kind, detail = next(events)
            assert kk == k
            msg = {"stamp": stamp(t), "kind": kind, "detail": json.dumps(detail)}
        elif topic == Topic.ROSOUT:
            kk, kind, detail = next(log_events)
            msg = {"stamp": stamp(t), "level": schema.EVENT_LOG_LEVELS.get(kind, schema.LOG_INFO), "name": "fbid.sim",
                   "msg": f"{kind} {json.dumps(detail)}", "file": "", "function": "", "line": 0}
        elif topic == Topic.TF_STATIC:
            static = tree_of(header).static
            msg = transforms(t, [(x.parent, x.child) for x in static],
                             np.array([[*x.translation, *x.rotation] for x in static]))
        else:
            msg = expected_messages(header, run, k)[topic]
        assert data == enc(msg), f"{topic} frame {k}"
        seen.add(topic)
    wrench_topics = {schema.wrench_topic("truth", f) for f in header.robot_spec.feet}
    assert seen == {c.topic for c in CHANNELS} | wrench_topics | {schema.wrench_markers_topic("truth")}


SIZES = [(0, 0, 0, 0, ""), (1, 0, 2, 1, "a"), (3, 1, 0, 0, "abc"), (0, 2, 1, 3, "abcd"), (5, 3, 3, 2, "ab")]


@pytest.mark.parametrize(("n_flags", "n_a", "n_b", "n_tail", "text"), SIZES)
def test_layout_alignment_matches_mcap_ros2(n_flags: int, n_a: int, n_b: int, n_tail: int, text: str) -> None:
    """The layout engine aligns like XCDR1 (relative to the byte after the encapsulation header; an empty
    float64[] gets no padding; strings count their NUL) for every mix of odd sizes: its bytes equal
    mcap_ros2's, and its decoder returns the values."""
    msgdef = (
        "builtin_interfaces/Time stamp\nstring s\nuint8[] flags\nfloat64[] a\nfloat64[] b\nuint8[] tail\n"
        "float64[3] fixed\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
    layout = (
        cdr.Layout("/edge")
        .stamp()
        .string(text, "s")
        .u8_seq("flags", n_flags)
        .f64_seq("a", n_a)
        .f64_seq("b", n_b)
        .u8_seq("tail", n_tail)
        .f64_array("fixed", 3)
        .build()
    )
    rng = np.random.default_rng(n_flags + 10 * n_a)
    values = {
        "flags": rng.integers(0, 2, n_flags),
        "a": rng.standard_normal(n_a),
        "b": rng.standard_normal(n_b),
        "tail": rng.integers(0, 2, n_tail),
        "fixed": rng.standard_normal(3),
    }
    enc = cdr.Encoder(layout)
    for name, x in values.items():
        if x.size:
            enc.views[name][:] = x
    ours = enc.pack(12, 345)
    ref = serialize_dynamic("edge/msg/Edge", msgdef)["edge/msg/Edge"](
        {
            "stamp": {"sec": 12, "nanosec": 345},
            "s": text,
            "flags": bytes(values["flags"].astype(np.uint8)),
            "a": values["a"].tolist(),
            "b": values["b"].tolist(),
            "tail": bytes(values["tail"].astype(np.uint8)),
            "fixed": values["fixed"].tolist(),
        }
    )
    assert ours == ref
    dec = layout.decode([ours, ours], [0, 0], "edge")
    for name, x in values.items():
        np.testing.assert_array_equal(dec[name], np.stack([x, x]))
    np.testing.assert_array_equal(dec["sec"], [12, 12])


def decoded(log: Path, run: dict[str, np.ndarray]) -> Iterator[tuple[Any, str, int, Any]]:
    """(channel, topic, frame index, decoded message) of every message, by mcap_ros2's decoder; each message's
    log_time = publish_time = a frame's stamp."""
    frame = {int(t): k for k, t in enumerate(run["t_ns"])}
    with open(log, "rb") as f:
        for _, channel, message, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            k = frame[message.log_time]
            assert message.publish_time == int(run["t_ns"][k])
            yield channel, channel.topic, k, m


@pytest.mark.slow  # decodes or simulates whole logs
def test_mcap_ros2_decoder_reads_every_channel(log: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """mcap_ros2's decoder (an independent reader of the embedded schemas) decodes every channel of the log's own
    messages to the values written (the standard ones: the next test)."""
    counts: dict[str, int] = {}
    events = []
    for _, topic, k, m in decoded(log, run):
        counts[topic] = counts.get(topic, 0) + 1
        t = int(run["t_ns"][k])
        if topic == Topic.ROBOT_DESCRIPTION:
            assert m.data == header.robot_spec.urdf_xml
            continue
        if topic == Topic.EVENTS:
            events.append((m.stamp.sec * 10**9 + m.stamp.nanosec, m.kind, json.loads(m.detail)))
            continue
        exp = expected_messages(header, run, k).get(topic)
        if topic in (Topic.JOINT_STATES, Topic.JOINT_STATES_DESIRED):
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (t // 10**9, t % 10**9)
            assert m.name == list(header.joint_names)
            assert (m.position, m.velocity, m.effort) == (exp["position"], exp["velocity"], exp["effort"])
        elif topic == Topic.BASE_TWIST:
            assert m.header.frame_id == header.base_link
            lin, ang = m.twist.linear, m.twist.angular
            assert [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z] == run["v"][k][:6].tolist()
        elif topic == Topic.CONTROL:
            for f in FRAME_FIELDS[:-1]:
                assert getattr(m, f) == exp[f], f
            assert bytes(m.contact_active) == exp["contact_active"]
            assert (m.stamp.sec, m.stamp.nanosec) == (t // 10**9, t % 10**9)
        elif topic == Topic.CONTACT_TRUTH:
            assert (m.force, m.position, bytes(m.in_contact)) == (exp["force"], exp["position"], exp["in_contact"])
    assert events == [(int(run["t_ns"][k]), kind, d) for k, kind, d in EVENTS]
    n = len(run["t_ns"])
    own = {Topic.ROBOT_DESCRIPTION: 1, Topic.JOINT_STATES: n, Topic.JOINT_STATES_DESIRED: n, Topic.BASE_TWIST: n,
           Topic.CONTROL: n, Topic.CONTACT_TRUTH: n, Topic.EVENTS: len(EVENTS)}
    assert {t: c for t, c in counts.items() if t in own} == own


def test_mcap_ros2_decoder_reads_the_standard_topics(log: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """The standard topics decode with mcap_ros2: /tf (the base from q, then each moving joint parent -> child, every
    transform at the frame's stamp), /tf_static once (latched QoS metadata), one Log line per event (its level,
    text and stamp), a WrenchStamped per foot and frame in the foot's wrench frame and the MarkerArray of arrows
    (scale in the channel metadata); counts equal the control frames."""
    counts: dict[str, int] = {}
    logs = []
    tree = tree_of(header)
    frames = wrench_frames(header.robot_spec)
    feet = list(header.robot_spec.feet)
    for channel, topic, k, m in decoded(log, run):
        counts[topic] = counts.get(topic, 0) + 1
        t = int(run["t_ns"][k])
        if topic in (Topic.TF, Topic.TF_STATIC):
            pairs = [(tr.header.frame_id, tr.child_frame_id) for tr in m.transforms]
            got = [[tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z,
                    tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z,
                    tr.transform.rotation.w] for tr in m.transforms]
            assert {tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec for tr in m.transforms} <= {t}
            if topic == Topic.TF:
                assert pairs == list(zip(tree.parents, tree.children, strict=True))
                assert pairs[0] == ("world", header.base_link) and got[0] == run["q"][k][:7].tolist()
                assert got == np.concatenate(tree.moving(run["q"][k]), axis=1).tolist()
            else:
                assert pairs == [(x.parent, x.child) for x in tree.static]
                assert channel.metadata["offered_qos_profiles"] == schema.LATCHED_QOS
        elif topic == Topic.ROSOUT:
            logs.append((m.stamp.sec * 10**9 + m.stamp.nanosec, m.level, m.name, m.msg))
        elif topic.startswith("/fbid/wrench/truth/"):
            foot = topic.rsplit("/", 1)[1]
            assert m.header.frame_id == frames[foot].name
            w = m.wrench
            assert [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z] == (
                run["wrench"][k][feet.index(foot)].tolist())
        elif topic == schema.wrench_markers_topic("truth"):
            scale = float(channel.metadata["arrow_scale_m_per_N"])
            assert [[mk.points[1].x, mk.points[1].y, mk.points[1].z] for mk in m.markers] == (
                scale * run["wrench"][k][:, :3]).tolist()
            assert [mk.header.frame_id for mk in m.markers] == [c.name for c in frames.values()]
    assert logs == [(int(run["t_ns"][k]), schema.EVENT_LOG_LEVELS.get(kind, schema.LOG_INFO), "fbid.sim",
                     f"{kind} {json.dumps(d)}") for k, kind, d in EVENTS]
    n = len(run["t_ns"])
    standard = {Topic.TF: n, Topic.TF_STATIC: 1, Topic.ROSOUT: len(EVENTS), schema.wrench_markers_topic("truth"): n,
                **{schema.wrench_topic("truth", foot): n for foot in feet}}
    assert {t: c for t, c in counts.items() if t in standard} == standard
    assert set(counts) == set(standard) | {c.topic for c in CHANNELS}


# ---------------------------------------------------------------------------------------------
# Round trip through our reader
# ---------------------------------------------------------------------------------------------
def assert_control_equal(batch: reader.ControlBatch, run: dict[str, np.ndarray], n: int | None = None) -> None:
    n = len(run["t_ns"]) if n is None else n
    np.testing.assert_array_equal(batch.t_ns, run["t_ns"][:n])
    assert batch.t_ns.dtype == np.int64 and batch.contact_active.dtype == np.bool_
    for f in FRAME_FIELDS:
        np.testing.assert_array_equal(getattr(batch, f), run[f][:n], err_msg=f)


def test_reader_round_trip_is_exact(log: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """Our reader returns exactly the header, URDF, arrays, ground truth and events that were written, in batches
    of the requested size across many chunk boundaries."""
    n = len(run["t_ns"])
    with open_log(log) as r:
        assert r.complete
        assert r.header == header and r.header.parameters == header.parameters
        assert r.urdf == header.robot_spec.urdf_xml
        assert r.duration_ns == DT_NS * (n - 1)
        info = r.channels()
        assert list(info)[: len(CHANNELS)] == [c.topic for c in CHANNELS]  # then the wrench topics, as written
        assert set(list(info)[len(CHANNELS):]) == {schema.wrench_topic("truth", f) for f in header.robot_spec.feet} | {
            schema.wrench_markers_topic("truth")}
        assert {t: c.message_count for t, c in info.items()}[Topic.CONTROL] == n
        assert info[Topic.CONTROL].schema_name == "fbid_msgs/msg/ControlFrame"
        assert_control_equal(r.read_control(), run)
        batches = list(r.iter_control(batch_frames=37))
        assert [b.n_frames for b in batches] == [37] * (n // 37) + [n % 37]
        assert_control_equal(reader.concat(batches, r.empty_control), run)
        truth = r.read_truth()
        np.testing.assert_array_equal(truth.t_ns, run["t_ns"])
        for f in ("force", "position", "in_contact"):
            np.testing.assert_array_equal(getattr(truth, f), run[f], err_msg=f)
        assert r.events() == [(int(run["t_ns"][k]), kind, d) for k, kind, d in EVENTS]
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 10  # the small chunk size made many chunks
    # a chunk closes after the record that crosses the size: at most one message (the URDF, 16 KB) and the schema
    # and channel records before it over
    bound = SMALL_CHUNK + len(header.robot_spec.urdf_xml) + 8192
    assert max(c.uncompressed_size for c in summary.chunk_indexes) < bound


def test_metadata_and_attachment_precede_every_chunk(log: Path, header: LogHeader) -> None:
    """The fbid metadata record and the URDF attachment are the first records after the MCAP header (so a
    truncated file still has them), and the metadata is the header's string dict."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    first_chunk = min(c.chunk_start_offset for c in summary.chunk_indexes)
    (meta,) = summary.metadata_indexes
    (att,) = summary.attachment_indexes
    assert meta.offset < att.offset < first_chunk
    assert (meta.name, att.name, att.media_type) == ("fbid", "robot.urdf", "application/xml")
    with open(log, "rb") as f:
        (record,) = list(make_reader(f).iter_metadata())
    assert record.metadata == header.to_metadata()
    assert json.loads(record.metadata[MetaKey.ROBOT_SPEC])["urdf_xml"] == header.robot_spec.urdf_xml


def test_log_without_contacts_or_truth(tmp_path: Path, biped_spec: RobotSpec) -> None:
    """A header with no contacts (an empty uint8[]) and no truth points (no truth channel, as on a real robot)
    round-trips; asking for truth is a MissingChannelError and writing it an InputError."""
    h = make_header(biped_spec, truth=False, contacts=False)
    run = make_run(h, 20)
    path = write_run(tmp_path / "bare.mcap", h, run)
    with open_log(path) as r:
        assert_control_equal(r.read_control(), run)
        assert r.read_control().contact_active.shape == (20, 0)
        assert Topic.CONTACT_TRUTH not in r.channels()
        with pytest.raises(MissingChannelError, match="/fbid/contact_truth"):
            r.iter_truth()
    with LogWriter(tmp_path / "x.mcap", h) as w, pytest.raises(InputError, match="truth_point_names"):
        w.write_truth(0, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool))


def test_empty_log(tmp_path: Path, header: LogHeader) -> None:
    """A log closed before any frame is valid: header readable, zero-length arrays of the right widths."""
    with LogWriter(tmp_path / "empty.mcap", header):
        pass
    with open_log(tmp_path / "empty.mcap") as r:
        c = r.read_control()
        assert c.q.shape == (0, header.nq) and c.contact_active.shape == (0, header.n_contacts)
        assert r.read_truth().force.shape == (0, header.n_truth_points, 3)
        assert r.events() == [] and r.duration_ns == 0


# ---------------------------------------------------------------------------------------------
# Determinism and the fast MCAP writer
# ---------------------------------------------------------------------------------------------
def test_identical_writes_are_byte_identical(tmp_path: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """The same header and calls give a byte-identical file (no wall clock anywhere)."""
    a = write_run(tmp_path / "a.mcap", header, run, chunk_size=SMALL_CHUNK).read_bytes()
    b = write_run(tmp_path / "b.mcap", header, run, chunk_size=SMALL_CHUNK).read_bytes()
    assert a == b


@pytest.mark.slow
def test_rerun_converts_the_log(tmp_path: Path, log: Path) -> None:
    """Rerun's own MCAP importer converts a log without its raw fallback: JointState, TF and our fbid_msgs types
    are decoded from the embedded schemas, and the .rrd verifies."""
    rerun = Path(sys.executable).parent / "rerun"
    assert rerun.exists(), f"the rerun CLI (rerun-sdk) is missing from {rerun.parent}"
    out = tmp_path / "run.rrd"
    conv = subprocess.run(
        [rerun, "mcap", "convert", log, "-o", out, "--disable-raw-fallback"], capture_output=True, text=True
    )
    assert conv.returncode == 0, conv.stderr
    verify = subprocess.run([rerun, "rrd", "verify", out], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([rerun, "rrd", "print", out], capture_output=True, text=True)
    assert printed.returncode == 0, printed.stderr
    for needle in (
        "/fbid/control - data columns: [fbid_msgs.msg.ControlFrame:message]",
        "/fbid/contact_truth - data columns: [fbid_msgs.msg.ContactTruth:message]",
        "/fbid/events - data columns: [fbid_msgs.msg.Event:message]",
        "/tf - data columns: [Transform3D:child_frame",
        "/joint_states/position",
        "/robot_description - data columns: [TextDocument:text]",
    ):
        assert needle in printed.stdout, needle


@pytest.mark.slow
def test_rerun_converts_a_truncated_log_with_recover(tmp_path: Path, log: Path) -> None:
    """A truncated log (a killed recorder's .part) converts with ``rerun mcap convert --recover``. Without the
    flag Rerun 0.41 exits 0 but imports nothing, so the recorder's docs must say to pass it."""
    rerun = Path(sys.executable).parent / "rerun"
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: int(log.stat().st_size * 0.6)])
    out = tmp_path / "cut.rrd"
    conv = subprocess.run([rerun, "mcap", "convert", "--recover", cut, "-o", out], capture_output=True, text=True)
    assert conv.returncode == 0, conv.stderr
    printed = subprocess.run([rerun, "rrd", "print", out], capture_output=True, text=True)
    assert "/fbid/control - data columns: [fbid_msgs.msg.ControlFrame:message]" in printed.stdout


# ---------------------------------------------------------------------------------------------
# Truncated files and interrupted runs
# ---------------------------------------------------------------------------------------------
def control_frames_in_complete_chunks(path: Path, cut: int) -> int:
    """Control messages in the chunks that end before ``cut``, counted by the mcap library."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        (cid,) = [c.id for c in summary.channels.values() if c.topic == Topic.CONTROL]
        count = 0
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length <= cut:
                f.seek(ci.chunk_start_offset + 9)
                chunk = Chunk.read(ReadDataStream(f))
                count += sum(getattr(rec, "channel_id", None) == cid for rec in breakup_chunk(chunk))
    return count


@pytest.mark.parametrize("fraction", [0.6, 0.3, 0.97])
def test_truncated_file_yields_every_complete_chunk(
    tmp_path: Path, log: Path, header: LogHeader, run: dict[str, np.ndarray], fraction: float
) -> None:
    """A log cut mid-way (no summary, a partial last chunk) opens, and yields exactly the frames of the complete
    chunks: a non-empty prefix of the stamps with exact values; truth and events likewise."""
    data = log.read_bytes()
    cut = int(len(data) * fraction)
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    expected = control_frames_in_complete_chunks(log, cut)
    assert 0 < expected <= len(run["t_ns"])  # 0.97 cuts inside the summary: every chunk is complete
    with pytest.warns(LogDamageWarning, match="cut.mcap: "), open_log(path) as r:
        assert not r.complete
        assert r.header == header and r.urdf == header.robot_spec.urdf_xml
        c = r.read_control()
        assert c.n_frames == expected
        assert_control_equal(c, run, expected)
        assert [b.n_frames for b in r.iter_control(batch_frames=10)][:-1] == [10] * ((expected - 1) // 10)
        truth = r.read_truth()
        assert 0 < truth.n_frames <= expected + 1
        np.testing.assert_array_equal(truth.force, run["force"][: truth.n_frames])
        events = r.events()
        assert events == [(int(run["t_ns"][k]), kind, d) for k, kind, d in EVENTS][: len(events)]
        info = r.channels()
        assert info[Topic.CONTROL].message_count == expected
        assert r.duration_ns >= DT_NS * (expected - 1)


def test_cut_at_any_byte_gives_a_prefix_or_our_error(tmp_path: Path, log: Path) -> None:
    """A log cut at any byte (dense near the start, every 1% after) either yields an exact prefix of the frames,
    truth and events, or raises one of our errors (LogFormatError, MissingChannelError): never a library
    exception, never wrong values."""
    data = log.read_bytes()
    with open_log(log) as r:
        full, truth, events = r.read_control(), r.read_truth(), r.events()
    path = tmp_path / "cut.mcap"
    outcomes = set()
    for cut in [*range(0, 600, 13), *range(600, len(data), len(data) // 100)]:
        path.write_bytes(data[:cut])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                with open_log(path) as r:
                    c, t, e = r.read_control(), r.read_truth(), r.events()
            except LogFormatError as err:  # MissingChannelError included
                assert str(err).startswith(f"{path}: ")
                outcomes.add(type(err).__name__)
                continue
        # every cut file read in part says so, naming the file
        damage = [str(w.message) for w in caught if issubclass(w.category, LogDamageWarning)]
        assert damage and all(m.startswith(f"{path}: ") for m in damage), (cut, damage)
        assert_control_equal(c, {k: getattr(full, k) for k in ("t_ns", *FRAME_FIELDS)}, c.n_frames)
        np.testing.assert_array_equal(t.force, truth.force[: t.n_frames])
        assert e == events[: len(e)]
        outcomes.add("prefix")
    assert outcomes == {"LogFormatError", "MissingChannelError", "prefix"}


@pytest.mark.filterwarnings("ignore::pipeline.errors.LogDamageWarning")  # damage is the premise; the error is tested
def test_file_cut_before_first_chunk_has_header_but_no_frames(tmp_path: Path, log: Path, header: LogHeader) -> None:
    """A file cut right after the metadata and attachment still gives the header; it has no channels yet, so the
    control channel is missing (and the error says the log has none)."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    first_chunk = min(c.chunk_start_offset for c in summary.chunk_indexes)
    path = tmp_path / "head.mcap"
    path.write_bytes(log.read_bytes()[: first_chunk + 100])
    with open_log(path) as r:
        assert r.header == header
        with pytest.raises(MissingChannelError, match="no channels"):
            r.iter_control()


@pytest.mark.slow
def test_killed_recorder_leaves_readable_part_file(tmp_path: Path) -> None:
    """A recorder process killed (SIGKILL) mid-run leaves ``<name>.part`` and no file at the final name; every
    chunk it finished is readable, with the exact frames."""
    script = textwrap.dedent(
        """
        import os, signal, sys
        import numpy as np
        from pipeline import bench, io
        h = bench.synthetic_header()
        rng = np.random.default_rng(3)
        w = io.LogWriter(sys.argv[1], h, chunk_size=16 * 1024)
        for k in range(400):
            q, v, j = rng.standard_normal(h.nq), rng.standard_normal(h.nv), rng.standard_normal(h.n_joints)
            w.write_frame(k * 2_000_000, q, v, v, j, j, j, j, j, np.arange(h.n_contacts) % 2 == k % 2)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    path = tmp_path / "killed.mcap"
    proc = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    assert not path.exists()
    part = tmp_path / "killed.mcap.part"
    with pytest.warns(LogDamageWarning, match="killed.mcap.part: "), open_log(part) as r:
        assert not r.complete
        c = r.read_control()
        h = r.header
    assert 0 < c.n_frames < 400
    rng = np.random.default_rng(3)
    for k in range(c.n_frames):
        q, v, j = rng.standard_normal(h.nq), rng.standard_normal(h.nv), rng.standard_normal(h.n_joints)
        np.testing.assert_array_equal(c.q[k], q)
        np.testing.assert_array_equal(c.qdd_des[k], v)
        np.testing.assert_array_equal(c.tau[k], j)
    np.testing.assert_array_equal(c.t_ns, np.arange(c.n_frames) * 2_000_000)


def test_exception_in_with_block_finalizes_the_log(
    tmp_path: Path, header: LogHeader, run: dict[str, np.ndarray]
) -> None:
    """An exception inside ``with LogWriter(...)`` propagates, and the frames written before it are in a
    finalized (summary, renamed) file."""
    path = tmp_path / "err.mcap"
    with pytest.raises(RuntimeError, match="controller blew up"), LogWriter(path, header) as w:
        for k in range(30):
            w.write_frame(int(run["t_ns"][k]), *(run[f][k] for f in FRAME_FIELDS))
        raise RuntimeError("controller blew up")
    assert path.exists() and not (tmp_path / "err.mcap.part").exists()
    with open_log(path) as r:
        assert r.complete
        assert_control_equal(r.read_control(), run, 30)


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore::pipeline.errors.LogDamageWarning")  # damage is the premise; the error is tested
def test_missing_control_channel_lists_present_channels(tmp_path: Path, header: LogHeader) -> None:
    """A log without /fbid/control raises MissingChannelError naming the channels it does have, with and without
    a summary."""
    path = tmp_path / "nocontrol.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1024)
        w.start("ros2", "test")
        w.add_metadata("fbid", header.to_metadata())
        sid = w.register_schema(schema.JOINT_STATE.name, "ros2msg", schema.JOINT_STATE.data)
        cid = w.register_channel("/joint_states", "cdr", sid)
        for k in range(100):
            w.add_message(cid, k, b"\x00\x01\x00\x00" + bytes(40), k)
        w.finish()
    cut = tmp_path / "nocontrol_cut.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    for p in (path, cut):
        with open_log(p) as r, pytest.raises(MissingChannelError) as err:
            r.iter_control()
        assert str(err.value) == f"{p}: no channel '/fbid/control'; the log has ['/joint_states']"


def test_control_channel_with_wrong_schema(tmp_path: Path, header: LogHeader) -> None:
    """A /fbid/control channel that does not carry fbid_msgs/msg/ControlFrame is a LogFormatError saying which
    schema it has, not a garbage decode."""
    path = tmp_path / "wrong.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        w.add_metadata("fbid", header.to_metadata())
        sid = w.register_schema(schema.STRING.name, "ros2msg", schema.STRING.data)
        cid = w.register_channel("/fbid/control", "cdr", sid)
        w.add_message(cid, 0, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", 0)
        w.finish()
    with open_log(path) as r, pytest.raises(LogFormatError, match="has schema 'std_msgs/msg/String'"):
        r.iter_control()


def test_stamps_going_backwards_is_log_format_error(tmp_path: Path, header: LogHeader) -> None:
    """Control frames whose stamps do not increase (possible only from another writer) are a LogFormatError
    naming both stamps, not silently unsorted arrays."""
    enc = cdr.Encoder(cdr.layouts(header)[Topic.CONTROL])
    path = tmp_path / "backwards.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        w.add_metadata("fbid", header.to_metadata())
        sid = w.register_schema(schema.CONTROL_FRAME.name, "ros2msg", schema.CONTROL_FRAME.data)
        cid = w.register_channel("/fbid/control", "cdr", sid)
        for t in (5, 9, 7):
            w.add_message(cid, t, enc.pack(0, t), t)
        w.finish()
    with open_log(path) as r, pytest.raises(LogFormatError, match="stamps do not increase: 7 ns follows 9 ns"):
        r.read_control()


def test_corrupted_chunk_is_skipped_with_a_warning(tmp_path: Path, log: Path) -> None:
    """Damaged bytes inside a chunk's compressed data: the chunk is skipped with a LogDamageWarning naming the
    file, its byte offset and the time range lost (never a zstd or struct exception, never wrong values)."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[2]
    data = bytearray(log.read_bytes())
    middle = ci.chunk_start_offset + ci.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    with open_log(path) as r, pytest.warns(LogDamageWarning, match=rf"damaged\.mcap: corrupt chunk at byte "
                                           rf"{ci.chunk_start_offset} .* skipped, messages from t = "):
        c = r.read_control()
    with open_log(log) as r:
        full = r.read_control()
    kept = np.isin(full.t_ns, c.t_ns)
    lost = full.t_ns[~kept]  # a frame's messages may straddle chunks: the lost frames lie inside the range
    assert lost.size and (lost >= ci.message_start_time).all() and (lost <= ci.message_end_time).all()
    np.testing.assert_array_equal(c.q, full.q[kept])


@pytest.mark.filterwarnings("ignore::pipeline.errors.LogDamageWarning")  # damage is the premise; the error is tested
@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file (0 bytes), not an MCAP log"),
        (b"not an mcap file at all", "not an MCAP file (starts with b'not an m'"),
        (b"\x89MCAP0\r\n", "no 'fbid' metadata record"),
    ],
)
def test_not_a_log_is_a_log_format_error_naming_the_file(tmp_path: Path, content: bytes, message: str) -> None:
    """Empty files, non-MCAP files and MCAP files without our metadata raise LogFormatError naming the file."""
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFormatError) as err:
        open_log(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_mcap_without_fbid_metadata(tmp_path: Path) -> None:
    """A valid MCAP written by someone else (no fbid metadata) is a LogFormatError saying so."""
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "other")
        w.add_metadata("other", {"a": "b"})
        w.finish()
    with pytest.raises(LogFormatError, match=r"foreign\.mcap: no 'fbid' metadata record"):
        open_log(path)


def test_missing_file_is_input_error(tmp_path: Path) -> None:
    """A path that does not exist is an InputError naming it."""
    with pytest.raises(InputError, match=r"nope\.mcap: cannot open the log"):
        open_log(tmp_path / "nope.mcap")


def test_overwrite_is_refused_unless_asked(tmp_path: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """An existing file is never replaced silently: InputError unless overwrite=True, which replaces it."""
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(InputError, match="file exists; pass overwrite=True"):
        LogWriter(path, header)
    assert path.read_bytes() == b"precious" and not (tmp_path / "run.mcap.part").exists()
    write_run(path, header, {k: v[:3] for k, v in run.items()}, overwrite=True)
    with open_log(path) as r:
        assert r.read_control().n_frames == 3


@pytest.mark.parametrize("field", FRAME_FIELDS)
def test_wrong_array_size_names_the_field(
    tmp_path: Path, header: LogHeader, run: dict[str, np.ndarray], field: str
) -> None:
    """write_frame with one array one element too long raises InputError naming that field and the expected
    shape, and writes nothing."""
    args = [run[f][0] for f in FRAME_FIELDS]
    i = FRAME_FIELDS.index(field)
    args[i] = np.append(args[i], args[i][:1])
    with LogWriter(tmp_path / "x.mcap", header) as w:
        with pytest.raises(InputError, match=rf"write_frame: {field} has shape \({len(args[i])},\); expected "):
            w.write_frame(0, *args)
        assert w.frames_written == 0


def test_invalid_writes_are_input_errors(tmp_path: Path, header: LogHeader, run: dict[str, np.ndarray]) -> None:
    """Bad truth shapes, non-boolean flags, time going backwards, float stamps and unserializable event
    details each raise InputError with their own message."""
    frame = [run[f][0] for f in FRAME_FIELDS]
    p = header.n_truth_points
    with LogWriter(tmp_path / "x.mcap", header) as w:
        w.write_frame(10, *frame)
        with pytest.raises(InputError, match=r"t_ns=10 is not after the previous frame's t_ns=10"):
            w.write_frame(10, *frame)
        with pytest.raises(InputError, match="t_ns must be an integer"):
            w.write_frame(20.0, *frame)  # type: ignore[arg-type]
        with pytest.raises(InputError, match=r"contact_active must be booleans"):
            w.write_frame(20, *frame[:-1], np.full(header.n_contacts, 2))
        with pytest.raises(InputError, match=rf"write_truth: force has shape \({3 * p},\); expected \({p}, 3\)"):
            w.write_truth(20, np.zeros(3 * p), np.zeros((p, 3)), np.zeros(p, bool))
        with pytest.raises(InputError, match=r"write_truth: in_contact has shape"):
            w.write_truth(20, np.zeros((p, 3)), np.zeros((p, 3)), np.zeros(p + 1, bool))
        with pytest.raises(InputError, match="detail must be JSON-serializable"):
            w.write_event(20, "fall", {"x": float("nan")})
        with pytest.raises(InputError, match="kind must be a non-empty string"):
            w.write_event(20, "", {})
    with pytest.raises(InputError, match="closed"):
        w.write_event(30, "late", {})


# ---------------------------------------------------------------------------------------------
# The header
# ---------------------------------------------------------------------------------------------
def test_header_metadata_round_trip(header: LogHeader) -> None:
    """to_metadata gives string values only (JSON for nested ones) and from_metadata inverts it exactly."""
    meta = header.to_metadata()
    assert set(meta) == {str(k) for k in MetaKey} and all(isinstance(v, str) for v in meta.values())
    assert json.loads(meta[MetaKey.JOINT_NAMES]) == list(header.joint_names)
    assert LogHeader.from_metadata(meta) == header
    assert (header.nq, header.nv, header.n_joints, header.base_link) == (23, 22, 16, "pelvis")


def test_header_validation(biped_spec: RobotSpec, header: LogHeader) -> None:
    """A header that disagrees with its robot (joint names, contact names) or has bad values is refused when
    built, with a message naming the problem."""
    joints = header.joint_names
    with pytest.raises(ModelMismatchError, match=r"missing \['torso_abd'\], not in the URDF \['waist'\]"):
        make_header(biped_spec, joint_names=tuple(j if j != "torso_abd" else "waist" for j in joints))
    with pytest.raises(UnknownNameError, match="unknown contact 'nose'; valid contacts: l_foot_c0"):
        make_header(biped_spec, contact_names=("nose",))
    with pytest.raises(InputError, match=r"duplicate names \['l_hip_flex'\]"):
        make_header(biped_spec, joint_names=(*joints, "l_hip_flex"))
    with pytest.raises(InputError, match="control_dt_ns must be > 0"):
        make_header(biped_spec, control_dt_ns=0)
    with pytest.raises(InputError, match="parameters must be JSON-serializable"):
        make_header(biped_spec, parameters={"gain": float("inf")})


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        (MetaKey.SCHEMA_VERSION, "2", "log schema_version '2'; this reader reads schema_version '1'"),
        (MetaKey.JOINT_NAMES, "[not json", "metadata 'joint_names' is not valid JSON"),
        (MetaKey.SEED, "seven", "metadata 'seed' must be an integer"),
        (MetaKey.ROBOT_NAME, "quadruped", "metadata robot_name 'quadruped' differs"),
        (MetaKey.CONTACT_NAMES, '["nose"]', "invalid metadata 'fbid': unknown contact 'nose'"),
    ],
)
def test_bad_metadata_is_log_format_error(header: LogHeader, key: MetaKey, value: str, message: str) -> None:
    """Each kind of bad metadata value is a LogFormatError naming the source and the key."""
    meta = {**header.to_metadata(), key: value}
    with pytest.raises(LogFormatError) as err:
        LogHeader.from_metadata(meta, "some.mcap")
    assert str(err.value).startswith("some.mcap: ") and message in str(err.value)
    del meta[key]
    with pytest.raises(LogFormatError, match=rf"missing the keys \['{key}'\]"):
        LogHeader.from_metadata(meta, "some.mcap")


# ---------------------------------------------------------------------------------------------
# Benchmark and public names
# ---------------------------------------------------------------------------------------------
def test_benchmark_reports_speeds() -> None:
    """benchmark_logio runs end to end and reports positive speeds and sizes."""
    result = benchmark_logio(300)
    assert set(result) == {
        "n_frames",
        "messages_per_frame",
        "write_frames_per_s",
        "read_control_frames_per_s",
        "read_truth_frames_per_s",
        "file_bytes",
        "bytes_per_frame",
        "bytes_per_sim_s",
    }
    assert result["n_frames"] == 300 and result["messages_per_frame"] == 12 and all(v > 0 for v in result.values())


@pytest.mark.parametrize("module", [cdr, container, reader, schema, writer, standard, msgdefs])
def test_all_names_exist(module: Any) -> None:
    """Every name in __all__ exists (no advertised name the code does not have)."""
    for name in module.__all__:
        assert hasattr(module, name), name


def test_topics_are_named_once() -> None:
    """Each channel topic appears once in the schema table, and every Topic has a channel."""
    topics = [c.topic for c in CHANNELS]
    assert len(set(topics)) == len(topics) and set(topics) == set(Topic)


def test_truth_that_stops_early_does_not_hold_back_the_frames(tmp_path: Path, header: LogHeader) -> None:
    """Ground truth written for the first 100 of 1200 frames only (the channel is there, its messages stop):
    the source hands on each batch without waiting for truth that never comes (memory stays bounded by a few
    batches, not the log), with truth aligned where it exists and NaN after."""
    from pipeline.io.fbid_source import FbidLogSource

    run = make_run(header, 1200)
    path = tmp_path / "truth_stops.mcap"
    with LogWriter(path, header, chunk_size=SMALL_CHUNK) as w:
        for k in range(1200):
            t = int(run["t_ns"][k])
            w.write_frame(t, *(run[f][k] for f in FRAME_FIELDS))
            if k < 100:
                w.write_truth(t, run["force"][k], run["position"][k], run["in_contact"][k])
    with FbidLogSource(path) as src:
        scanned = 0
        chunks = src.reader.scan

        def counting(topics):  # the chunks read before each batch is handed on
            nonlocal scanned
            for gathered in chunks(topics):
                scanned += 1
                yield gathered

        src.reader.scan = counting  # type: ignore[method-assign]
        seen = []
        for batch in src.batches(100):
            seen.append((batch, scanned))
    total = seen[-1][1]
    assert len(seen) == 12
    assert seen[0][1] < total  # the first batch came out long before the scan reached the end
    assert all(b.n_frames == 100 for b, _ in seen)
    first = seen[0][0]
    np.testing.assert_array_equal(first.truth_force, run["force"][:100])
    for b, _ in seen[1:]:
        assert np.isnan(b.truth_force).all()
