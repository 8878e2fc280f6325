"""``fbid replay --mcap OUT.mcap``: the results as standard messages, decoded by mcap_ros2 (independent of our codec)
and by ``rerun mcap convert``, time-aligned with the log and equal to the table."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.cli import main
from pipeline.io.schema import REPLAY_NAMESPACE, Topic, wrench_markers_topic, wrench_topic
from pipeline.replay import run_replay
from pipeline.replay.columns import AXES, force_column, torque_column
from pipeline.replay.config import DEFAULT_FORCE_ESTIMATORS
from pipeline.replay.mcap_sink import TAU_ID_TOPIC
from pipeline.robot.wrench import wrench_frames

WRENCH_ATOL = 1e-9  # N, N m: the same float64 forces rotated by Pinocchio's rotation (rounding ~1e-13)
RERUN = Path(sys.executable).with_name("rerun")


def decode(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, dict[str, str]]]:
    """Per topic (log_time, decoded message) in log-time order, and the metadata records."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, m in reader.iter_decoded_messages(log_time_order=True):
            assert message.publish_time == message.log_time
            out[channel.topic].append((message.log_time, m))
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    return out, meta


@pytest.fixture(scope="module")
def results(short_log: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    log = short_log("biped_stand", "pdff", 0.5)
    out = tmp_path_factory.mktemp("mcap_out")
    summary = run_replay(log, table=out / "t.parquet", mcap=out / "r.mcap")
    topics, meta = decode(out / "r.mcap")
    return {"log": log, "out": out / "r.mcap", "summary": summary, "table": pd.read_parquet(out / "t.parquet"),
            "topics": topics, "meta": meta, "log_topics": decode(log)[0]}


def test_results_are_stamped_like_the_control_frames(results: dict[str, Any]) -> None:
    """JointState tau_id, every source's WrenchStamped per foot and MarkerArray, and /tf: one message per frame at
    the frame's stamp (log_time and header); /tf_static and /robot_description once at the first; the topics are
    under /fbid/replay except the robot's own (/tf, /tf_static, /robot_description)."""
    topics, t = results["topics"], results["table"]["t_ns"].tolist()
    errors = json.loads(json.dumps(results["summary"]))["contact_force_error_rms_N"]
    sources = ["truth", *(s for s in errors if s != "est")]  # every source by name ("est" names the default)
    with_wrench = [wrench_topic(s, f, REPLAY_NAMESPACE) for s in sources for f in ("l_foot", "r_foot")]
    per_frame = [TAU_ID_TOPIC, Topic.TF, *with_wrench, *(wrench_markers_topic(s, REPLAY_NAMESPACE) for s in sources)]
    assert set(topics) == {*per_frame, Topic.TF_STATIC, Topic.ROBOT_DESCRIPTION, f"{REPLAY_NAMESPACE}/rosout"}
    for topic in per_frame:
        assert [lt for lt, _ in topics[topic]] == t, topic
    for topic in [TAU_ID_TOPIC, *with_wrench]:
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in topics[topic]] == t
    assert [lt for lt, _ in topics[Topic.TF_STATIC]] == [lt for lt, _ in topics[Topic.ROBOT_DESCRIPTION]] == t[:1]


def test_torques_and_forces_equal_the_table(results: dict[str, Any]) -> None:
    """The JointState efforts are the table's tau_id (bit for bit, joint names in order); each WrenchStamped force
    is the table's per-foot force (world) rotated into the foot's frame by Pinocchio's rotation; the truth moment is
    Pinocchio's Force algebra on the log's truth points; an estimator's moment is NaN (not in the replay's
    results); /tf equals the log's own /tf."""
    from pipeline import open_log

    topics, table = results["topics"], results["table"]
    with open_log(results["log"]) as log:
        header, control, truth = log.header, log.read_control(), log.read_truth()
    joints = header.joint_names
    efforts = np.array([m.effort for _, m in topics[TAU_ID_TOPIC]])
    assert topics[TAU_ID_TOPIC][0][1].name == list(joints)
    np.testing.assert_array_equal(efforts, table[[torque_column("tau_id", j) for j in joints]].to_numpy())
    pm = header.robot_spec.model().model
    data = pm.createData()
    frames = wrench_frames(header.robot_spec)
    foot_of = {p: f for f, pts in header.robot_spec.feet.items() for p in pts}
    for source in ("truth", "pred", DEFAULT_FORCE_ESTIMATORS[0], "eq6"):
        for foot, frame in frames.items():
            msgs = topics[wrench_topic(source, foot, REPLAY_NAMESPACE)]
            world = table[[force_column(source, foot, a) for a in AXES]].to_numpy()
            for k in range(0, len(msgs), 5):
                m = msgs[k][1]
                assert m.header.frame_id == frame.name
                pin.framesForwardKinematics(pm, data, control.q[k])
                oMf = data.oMf[pm.getFrameId(frame.name)]
                force = [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
                torque = [m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
                if np.all(np.isfinite(world[k])):
                    np.testing.assert_allclose(force, oMf.rotation.T @ world[k], atol=WRENCH_ATOL)
                if source != "truth":
                    assert np.all(np.isnan(torque))
                    continue
                ref = pin.Force.Zero()
                for p, name in enumerate(header.truth_point_names):
                    if foot_of.get(name) == foot:
                        f_p, x_p = truth.force[k, p], truth.position[k, p]
                        ref += oMf.actInv(pin.Force(f_p, np.cross(x_p, f_p)))
                np.testing.assert_allclose(torque, ref.angular, atol=WRENCH_ATOL)
    ours = [[(tr.child_frame_id, tr.transform.rotation.w) for tr in m.transforms] for _, m in topics[Topic.TF]]
    theirs = [[(tr.child_frame_id, tr.transform.rotation.w) for tr in m.transforms]
              for _, m in results["log_topics"][Topic.TF]]
    assert ours == theirs


def test_jump_events_and_the_summary_are_log_lines(results: dict[str, Any]) -> None:
    """/fbid/replay/rosout has each jump event at its stamp (``jump:<class>``, WARN for unexplained), then one line
    with the summary's numbers at the last frame; the summary is also the metadata record fbid_replay."""
    summary, topics = results["summary"], results["topics"]
    lines = [(lt, m.level, m.name, m.msg) for lt, m in topics[f"{REPLAY_NAMESPACE}/rosout"]]
    jumps = [(e["t_ns"], 30 if e["class"] == "unexplained" else 20, e["class"]) for e in summary["jump_event_list"]]
    assert [(lt, level, msg.split(" ", 1)[0].removeprefix("jump:")) for lt, level, _, msg in lines[:-1]] == jumps
    assert {name for _, _, name, _ in lines} == {"fbid.replay"}
    last_t = int(results["table"]["t_ns"].iloc[-1])
    assert lines[-1][0] == last_t and lines[-1][3].startswith(f"replay of {summary['frames']} frames")
    stored = json.loads(results["meta"]["fbid_replay"]["summary"])
    assert stored["frames"] == summary["frames"] and stored["jump_events"] == summary["jump_events"]


def test_rerun_mcap_convert_reads_both_files(results: dict[str, Any], tmp_path: Path) -> None:
    """Rerun's own MCAP decoder converts the log and the results file; the results have the replay's WrenchStamped
    and JointState entities."""
    for name, path in (("log", results["log"]), ("results", results["out"])):
        done = subprocess.run([str(RERUN), "mcap", "convert", str(path), "-o", str(tmp_path / f"{name}.rrd")],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        assert (tmp_path / f"{name}.rrd").stat().st_size > 0
    import rerun as rr

    entities = {c.entity_path for c in rr.chunk.RrdReader(tmp_path / "results.rrd").stream().to_chunks()}
    assert {TAU_ID_TOPIC, wrench_topic(DEFAULT_FORCE_ESTIMATORS[0], "l_foot", REPLAY_NAMESPACE), "/tf"} <= entities


def test_cli_writes_the_results_mcap_and_refuses_a_bad_name(results: dict[str, Any], tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """``fbid replay LOG --mcap OUT.mcap`` writes it (nothing left as .part); an unwritable directory is one line
    with exit 5 and leaves no output."""
    out = tmp_path / "cli.mcap"
    assert main(["replay", str(results["log"]), "--mcap", str(out), "--quiet"]) == 0
    assert out.stat().st_size > 0 and not list(tmp_path.glob("*.part"))
    missing = tmp_path / "no" / "dir" / "x.mcap"
    assert main(["replay", str(results["log"]), "--mcap", str(missing), "--quiet"]) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.mcap" in err[0] and not missing.parent.exists()
