"""The standard topics of a recording, decoded by mcap_ros2 (independent of our codec): one message per control
frame at its stamp, the TF tree at Pinocchio's forward kinematics, foot wrenches that agree with the replay's
forces, events in the log panel's format."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline import open_log
from pipeline.io.schema import EVENT_LOG_LEVELS, LOG_INFO, Topic, wrench_markers_topic, wrench_topic
from pipeline.replay import replay_frames
from pipeline.robot.wrench import wrench_frames

POSITION_ATOL_M = 1e-9  # the TF tree against Pinocchio's forward kinematics (float64 rounding ~1e-15 m)
FORCE_ATOL_N = 1e-6  # recorder vs replay forces of O(100 N): the same model, eq 17 reproduced to ~1e-9 N m
WRENCH_ATOL = 1e-9  # the truth wrench against Pinocchio's Force algebra on the logged points


def decode(path: Path) -> dict[str, list[tuple[int, Any, dict[str, str]]]]:
    """Per topic: (log_time, decoded message, channel metadata), in log-time order."""
    out: dict[str, list[tuple[int, Any, dict[str, str]]]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=True):
            assert message.publish_time == message.log_time
            out[channel.topic].append((message.log_time, m, dict(channel.metadata)))
    return out


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


@pytest.fixture(scope="module", params=[("biped_stepping", "pdff", 0.3), ("quadruped_flat", "pdff", 1.1)])
def recorded(request: pytest.FixtureRequest, short_log: Callable[..., Path]) -> dict[str, Any]:
    """A short recording (the quadruped's spans its first swing), decoded, with its control frames and replay."""
    path = short_log(*request.param)
    with open_log(path) as log:
        header, control, truth, events = log.header, log.read_control(), log.read_truth(), log.events()
    with open_log(path) as log:
        batches = list(replay_frames(log))
    return {"path": path, "header": header, "control": control, "truth": truth, "events": events,
            "topics": decode(path), "replay": batches}


def test_every_new_topic_has_one_message_per_control_frame(recorded: dict[str, Any]) -> None:
    """/tf, each foot's truth and pred WrenchStamped and each source's MarkerArray: one message per control frame,
    log_time and header stamps equal to the frame's; /tf_static and /robot_description once at the first stamp
    with the latched QoS; /rosout one Log per event at its stamp, level and text."""
    h, topics, t = recorded["header"], recorded["topics"], recorded["control"].t_ns.tolist()
    feet = list(h.robot_spec.feet)
    per_frame = [Topic.TF, *(wrench_topic(s, f) for s in ("truth", "pred") for f in feet),
                 wrench_markers_topic("truth"), wrench_markers_topic("pred")]
    for topic in per_frame:
        assert [lt for lt, _, _ in topics[topic]] == t, topic
        for lt, m, _ in topics[topic]:
            stamps = ([stamp_ns(tr.header.stamp) for tr in m.transforms] if topic == Topic.TF else
                      [stamp_ns(mk.header.stamp) for mk in m.markers] if "markers" in topic else
                      [stamp_ns(m.header.stamp)])
            assert set(stamps) == {lt}, topic
    for topic in (Topic.TF_STATIC, Topic.ROBOT_DESCRIPTION):
        ((lt, _, meta),) = topics[topic]
        assert lt == t[0] and "durability: 1" in meta["offered_qos_profiles"]
    logs = [(lt, stamp_ns(m.stamp), m.level, m.msg.split(" ", 1)[0]) for lt, m, _ in topics[Topic.ROSOUT]]
    assert logs == [(e.t_ns, e.t_ns, EVENT_LOG_LEVELS.get(e.kind, LOG_INFO), e.kind) for e in recorded["events"]]


def test_tf_tree_of_the_log_is_pinocchio_forward_kinematics(recorded: dict[str, Any]) -> None:
    """Every 10th frame: the log's /tf and /tf_static composed along each chain from ``world`` put every URDF link
    and every foot's wrench frame where Pinocchio's forward kinematics at the logged q does, to 1e-9 m."""
    h, topics, q = recorded["header"], recorded["topics"], recorded["control"].q
    pm = h.robot_spec.model().model
    data = pm.createData()
    ((_, static, _),) = topics[Topic.TF_STATIC]
    frames = [f.name for f in pm.frames if f.type == pin.FrameType.BODY] + [
        c.name for c in wrench_frames(h.robot_spec).values()]
    for k in range(0, len(q), 10):
        pose = {"world": pin.SE3.Identity()}
        pending = list(topics[Topic.TF][k][1].transforms) + list(static.transforms)
        while pending:
            ready = [tr for tr in pending if tr.header.frame_id in pose]
            assert ready, [tr.child_frame_id for tr in pending]
            for tr in ready:
                tt, r = tr.transform.translation, tr.transform.rotation
                local = pin.XYZQUATToSE3(np.array([tt.x, tt.y, tt.z, r.x, r.y, r.z, r.w]))
                pose[tr.child_frame_id] = pose[tr.header.frame_id] * local
            pending = [tr for tr in pending if tr.child_frame_id not in pose]
        pin.framesForwardKinematics(pm, data, q[k])
        for name in frames:
            expected = data.oMf[pm.getFrameId(name)]
            np.testing.assert_allclose(pose[name].translation, expected.translation, atol=POSITION_ATOL_M, err_msg=name)
            np.testing.assert_allclose(pose[name].rotation, expected.rotation, atol=POSITION_ATOL_M, err_msg=name)


def test_foot_wrenches_agree_with_the_replay_and_pinocchio(recorded: dict[str, Any]) -> None:
    """Every 3rd frame: the recorded truth and pred forces are the replay's per-foot truth and eq-17 prediction
    (world) rotated into each foot's frame (rotation from Pinocchio), and the truth moment is Pinocchio's Force
    algebra on the logged ground-truth points; the markers' arrows are the force times the channel's scale."""
    h, topics, q, truth = recorded["header"], recorded["topics"], recorded["control"].q, recorded["truth"]
    pm = h.robot_spec.model().model
    data = pm.createData()
    frames = wrench_frames(h.robot_spec)
    feet = list(h.robot_spec.feet)
    replayed = {s: np.concatenate([b.result.forces_N[s] for b in recorded["replay"]]) for s in ("truth", "pred")}
    foot_of = {p: f for f, pts in h.robot_spec.feet.items() for p in pts}
    for source in ("truth", "pred"):
        scale = float(topics[wrench_markers_topic(source)][0][2]["arrow_scale_m_per_N"])
        for k in range(0, len(q), 3):
            pin.framesForwardKinematics(pm, data, q[k])
            markers = topics[wrench_markers_topic(source)][k][1].markers
            for i, foot in enumerate(feet):
                m = topics[wrench_topic(source, foot)][k][1]
                assert m.header.frame_id == frames[foot].name
                oMf = data.oMf[pm.getFrameId(frames[foot].name)]
                f = np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
                np.testing.assert_allclose(f, oMf.rotation.T @ replayed[source][k, i], atol=FORCE_ATOL_N)
                end = markers[i].points[1]
                np.testing.assert_allclose([end.x, end.y, end.z], scale * f, rtol=1e-15, atol=1e-300)
                if source == "truth":
                    ref = pin.Force.Zero()
                    for p, name in enumerate(h.truth_point_names):
                        if foot_of.get(name) == foot:
                            fp, xp = truth.force[k, p], truth.position[k, p]
                            ref += oMf.actInv(pin.Force(fp, np.cross(xp, fp)))
                    torque = [m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
                    np.testing.assert_allclose(torque, ref.angular, atol=WRENCH_ATOL)
                    np.testing.assert_allclose(f, ref.linear, atol=WRENCH_ATOL)
