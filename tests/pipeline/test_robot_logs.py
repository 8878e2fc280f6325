"""Robot logs (issue 12): reduced copies of our own logs with standard messages only, in every ROS format, replayed
without fbid's metadata, against the ground truth of the log they came from; bad input; the pieces (decoder,
locking, profile file, contact detection)."""

from __future__ import annotations

import functools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
from robot_logs import compare_with_truth, with_foot_sensors

from pipeline.cli import main
from pipeline.io.ros.layout import TopicDecoder
from pipeline.replay.config import ReplayConfig
from pipeline.replay.run import replay_frames, run_replay
from pipeline.replay.sources import open_source
from pipeline.robot.model import RobotModel
from pipeline.robot.profile_file import load_profile_file
from pipeline.robot.urdf import continuous_as_revolute, lock_joints
from pipeline.state.contacts import ContactThresholds, force_contacts, hysteresis
from pipeline.state.estimate import StateOptions
from pipeline.state.source import RobotLogOptions
from sims.robots import ROBOTS_DIR
from sims.ros_export import (
    EPOCH_NS,
    FORMATS,
    ExportNoise,
    StandardTopics,
    export_fbid_log,
    standard_topics_of_log,
    write_standard_log,
)

BIPED_PROFILE = ROBOTS_DIR / "biped.profile.toml"
FEET = ("l_foot", "r_foot")
EXT = {"ros2-mcap": ".mcap", "ros1": ".bag"}
#: An IMU's noise (seeded): accelerometer white noise and bias (a MEMS IMU, 100 ug/sqrt(Hz) at 500 Hz), gyro.
IMU_NOISE = {"accel_mps2": 0.02, "accel_bias_mps2": 0.02, "gyro_radps": 0.002}
#: The noise of the noisy copies (seeded): encoder-level joint positions, velocities, efforts; motion capture
#: (0.5 mm, 2 mrad white); the IMU's.
NOISE = ExportNoise(q_rad=2e-4, v_radps=0.02, tau_Nm=0.5, base_position_m=5e-4, base_rotation_rad=2e-3, **IMU_NOISE,
                    seed=1)
# Bounds: per-foot force error RMS over the frames, as a fraction of m g (589 N). Stepping is bounded by the
# smoothing (20 Hz) of the accelerations at the controller's torque steps and by contact switches; the squat
# (both feet down) by the ground's compliance.
STEPPING_EST_BOUND, STEPPING_EQ6_BOUND = 0.03, 0.035  # measured 0.020, 0.024
# The stepping's model residual (RMS, the worst joint): the smoothing of the accelerations across the lift-off and
# the touch-down (0.3 N m further than 50 ms from them); tau - tau_id is 8.8 N m, the internal force.
STEPPING_MODEL_RESIDUAL_NM = 3.0  # measured 2.1
SQUAT_EST_BOUND = 0.001  # measured 0.0005 (0.0003 with --base-acceleration derivative)
NOISY_STEPPING_EST_BOUND, NOISY_SQUAT_EST_BOUND = 0.035, 0.02  # measured 0.024, 0.016
SOLVER_GAP_N = 1e-7  # the feasible projection's interior-point tolerance, 1e-10 of a frame's ~1e3 N scale
CONTACT_AGREEMENT = 0.98  # the issue's: the contact set of 98% of the frames


def _replay(path: Path, out: Path, **robot: object) -> tuple[pd.DataFrame, dict]:
    config = ReplayConfig(robot=RobotLogOptions(profile=BIPED_PROFILE, **robot))  # type: ignore[arg-type]
    summary = run_replay(path, config, table=out.with_suffix(".parquet"), summary=out.with_suffix(".json"))
    return pd.read_parquet(out.with_suffix(".parquet")), summary


@pytest.fixture(scope="module")
def logs(short_log):
    """The fbid logs the copies come from: 3 s of stepping (one step: a lift-off, a touch-down) and of squatting."""
    return {"stepping": short_log("biped_stepping", "pdff", 3.0), "squat": short_log("biped_squat_slow", "pdff", 3.0)}


@pytest.fixture(scope="module")
def stepping_copies(logs, tmp_path_factory):
    """The stepping log as a robot's log in every format (pose at 250 Hz, 2% of the joint-state frames dropped:
    uneven stamps): ``{format: path}``."""
    root = tmp_path_factory.mktemp("stepping_copies")
    return {fmt: export_fbid_log(logs["stepping"], root / f"stepping_{fmt}{EXT.get(fmt, '')}", fmt, pose_every=2,
                                 drop_fraction=0.02) for fmt in FORMATS}


@pytest.fixture(scope="module")
def stepping_replay(stepping_copies, tmp_path_factory):
    """The ROS 1 copy replayed: ``(table, summary)``."""
    return _replay(stepping_copies["ros1"], tmp_path_factory.mktemp("stepping_replay") / "ros1")


def _decoded(path: Path) -> dict[str, np.ndarray]:
    """Every array the source decodes from ``path`` (the frames, before any estimation), concatenated."""
    with open_source(path, RobotLogOptions(profile=BIPED_PROFILE)) as src:
        parts = list(src.log.batches(4096))  # type: ignore[attr-defined]
    names = [n for n in parts[0].__dataclass_fields__ if getattr(parts[0], n) is not None]
    return {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}


@pytest.mark.slow  # simulates seconds of a motion
def test_every_format_decodes_to_the_same_frames(stepping_copies):
    """The four formats of the same copy (ROS 2 MCAP file, rosbag2 sqlite3 and mcap folders, ROS 1 bag) decode to
    the same frames bit for bit: the same stamps, joints, pose, IMU (and so, the replay being a function of them,
    the same table)."""
    ref = _decoded(stepping_copies["ros1"])
    assert set(ref) >= {"t_ns", "q", "v", "tau", "base_position", "base_quat", "imu_quat", "imu_gyro", "imu_acc"}
    for fmt in FORMATS[:-1]:
        other = _decoded(stepping_copies[fmt])
        assert set(other) == set(ref), fmt
        for name, values in ref.items():
            np.testing.assert_array_equal(other[name], values, err_msg=f"{fmt}: {name}")


@pytest.mark.slow
def test_stepping_copy_finds_the_contacts_forces_and_residuals(logs, stepping_replay):
    """The stepping log's copy (standard topics only: /joint_states with efforts, /tf, /imu, /robot_description)
    gives the truth's contact set on >= 98% of the frames and the per-foot forces within the stated bounds. Its
    measured torques differ from the least-norm ID torques mostly by the internal force between the feet in double
    support: the model residual (what no consistent torque explains) is a fraction of ``tau - tau_id``."""
    table, summary = stepping_replay
    c = compare_with_truth(logs["stepping"], table, FEET, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= STEPPING_EST_BOUND, c.rms_fraction("eq17_smooth")
    assert c.rms_fraction("eq6") <= STEPPING_EQ6_BOUND, c.rms_fraction("eq6")
    rl = summary["robot_log"]
    assert rl["contacts"] == {f: "forces from the joint efforts" for f in FEET}
    assert rl["base"]["linear_velocity"] == "derivative of the poses /tf"
    assert rl["base"]["angular_velocity"] == "gyro /imu"
    assert rl["base"]["linear_acceleration"] == "accelerometer /imu"
    assert summary["log_events"]["contact_switch"] >= 2  # the lift-off and the touch-down
    model = max(summary["tau_model_residual_rms_Nm"].values())
    assert model <= STEPPING_MODEL_RESIDUAL_NM, model
    assert max(summary["tau_residual_rms_Nm"].values()) >= 3 * model
    assert max(summary["tau_internal_rms_Nm"].values()) >= 3 * model


@pytest.mark.slow
def test_squat_copy_recovers_the_forces_and_the_applied_torques(logs, tmp_path):
    """With both feet down, eq 17 on the smoothed accelerations and the logged efforts gives the truth's foot
    forces within 0.1% of m g, and the eq-15 torque the applied one within 0.2 N m RMS on every joint (the
    residual: the ground's compliance and the smoothing)."""
    path = export_fbid_log(logs["squat"], tmp_path / "squat.bag", "ros1")
    table, summary = _replay(path, tmp_path / "squat")
    c = compare_with_truth(logs["squat"], table, FEET, EPOCH_NS)
    assert c.agreement == 1.0
    assert c.rms_fraction("eq17_smooth") <= SQUAT_EST_BOUND, c.rms_fraction("eq17_smooth")
    assert max(summary["tau_residual_rms_Nm"].values()) < 0.2, summary["tau_residual_rms_Nm"]
    assert [col for col in table if col.startswith("tau_residual_")] == [
        f"tau_residual_{j}_Nm" for j in summary["tau_residual_rms_Nm"]]
    assert {f"f_eq17_smooth_{f}_m{a}_Nm" for f in FEET for a in "xyz"} <= set(table)  # 6-D feet: the moments too


@pytest.mark.slow
@pytest.mark.parametrize("log, bound", [("stepping", NOISY_STEPPING_EST_BOUND), ("squat", NOISY_SQUAT_EST_BOUND)])
def test_noisy_copies_stay_within_the_noisy_bounds(logs, tmp_path, log, bound):
    """Seeded noise on the joint positions (2e-4 rad), velocities (0.02 rad/s) and efforts (0.5 N m), on the
    motion-capture pose (0.5 mm, 2 mrad) and the IMU (accelerometer 0.02 m/s^2 white and bias, gyro 0.002 rad/s),
    uneven stamps: the contact set on >= 98% of the frames, the force error within the noisy bound."""
    path = export_fbid_log(logs[log], tmp_path / f"{log}.mcap", "ros2-mcap", noise=NOISE, pose_every=2,
                           drop_fraction=0.05)
    table, _ = _replay(path, tmp_path / log)
    c = compare_with_truth(logs[log], table, FEET, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= bound, c.rms_fraction("eq17_smooth")



def _part(data: StandardTopics, t0_s: float, t1_s: float) -> StandardTopics:
    """The frames of ``data`` from ``t0_s`` to ``t1_s`` (s after its first)."""
    t = (data.t_ns - data.t_ns[0]) * 1e-9
    keep = (t >= t0_s) & (t <= t1_s)
    return replace(data, t_ns=data.t_ns[keep], q=data.q[keep], v=data.v[keep],
                   tau=None if data.tau is None else data.tau[keep])


def test_batches_of_any_size_give_the_same_replay(logs, tmp_path):
    """Streamed 97 frames at a time or 4096, the estimated state and every result are the same numbers (the
    derivatives take their neighbours as context, from one time origin): 1.2 s of the stepping around the lift-off,
    2 % of the frames dropped."""
    path = write_standard_log(tmp_path / "part.bag", _part(standard_topics_of_log(logs["stepping"]), 1.2, 2.4),
                              "ros1", pose_every=2, drop_fraction=0.02)
    tables = []
    for frames in (97, 4096):
        config = ReplayConfig(batch_frames=frames, robot=RobotLogOptions(profile=BIPED_PROFILE))
        with open_source(path, config.robot) as src:
            tables.append(pd.concat([b.table for b in replay_frames(src, config)], ignore_index=True))
    exact = [c for c in tables[0] if not c.startswith(("jump", "f_feasible_", "f_err_feasible", "feasible_"))]
    pd.testing.assert_frame_equal(tables[0][exact], tables[1][exact], check_exact=False, rtol=0, atol=1e-9)
    # the feasible projection is a cone program over a batch's infeasible frames at once: the interior-point
    # solver's gap tolerance (1e-10 of each frame's scale, ~1e3 N) is what two batchings can differ by
    solved = [c for c in tables[0] if c.startswith(("f_feasible_", "f_err_feasible", "feasible_"))]
    assert solved
    pd.testing.assert_frame_equal(tables[0][solved], tables[1][solved], check_exact=False, rtol=0,
                                  atol=SOLVER_GAP_N)


def test_fbid_log_read_by_its_standard_topics(logs, tmp_path):
    """``--source ros`` replays an fbid log from its /joint_states, /tf, /base/twist and /robot_description alone:
    the twist is taken from the log (no derivative of the poses) and the contacts match the truth."""
    table, summary = _replay(logs["squat"], tmp_path / "as_ros", source="ros")
    assert summary["robot_log"]["base"]["linear_velocity"] == "twist /base/twist"
    c = compare_with_truth(logs["squat"], table, FEET, 0)
    assert c.agreement == 1.0 and c.rms_fraction("eq17_smooth") <= SQUAT_EST_BOUND


@pytest.mark.slow  # simulates seconds of a motion
def test_inspect_names_roles_rates_and_what_is_missing(stepping_copies, capsys):
    """``fbid inspect`` on a rosbag2 folder: the role of each topic, its rate and jitter, the missing roles."""
    path = stepping_copies["rosbag2-sqlite3"]
    assert main(["inspect", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["roles"]["joint_states"]["topic"] == "/joint_states"
    assert info["roles"]["base_pose"]["rate_hz"] == pytest.approx(250.0)
    assert info["roles"]["imu"]["gaps"] == 0
    assert "base_twist" in info["missing"]
    assert main(["inspect", str(path)]) == 0
    assert "missing: base_twist" in capsys.readouterr().out


def test_cli_replay_writes_table_summary_and_recording(logs, tmp_path, capsys):
    """``fbid replay`` on a ROS 1 bag (0.6 s of the stepping) with a profile writes the table, the summary and the
    .rrd."""
    path = write_standard_log(tmp_path / "head.bag", _part(standard_topics_of_log(logs["stepping"]), 0.0, 0.6),
                              "ros1")
    out = tmp_path / "r"
    code = main(["replay", str(path), "--profile", str(BIPED_PROFILE), "--quiet", "--table", f"{out}.parquet",
                 "--summary", f"{out}.json", "--rrd", f"{out}.rrd"])
    assert code == 0
    assert all(Path(f"{out}{s}").is_file() for s in (".parquet", ".json", ".rrd"))


# ------------------------------------------------------------------------------------------------ other sources
MOCAP_NOISE = ExportNoise(base_position_m=5e-4, **IMU_NOISE, seed=2)
MOCAP_SQUAT_EST_BOUND = 0.01  # measured 0.0036 with the accelerometer; 0.12 from the poses' second derivative


def _copy(log: Path, path: Path, data: StandardTopics | None = None, **options: object) -> Path:
    fmt = "ros1" if path.suffix == ".bag" else "ros2-mcap"
    return write_standard_log(path, data or standard_topics_of_log(log), fmt, **options)  # type: ignore[arg-type]


@pytest.mark.slow
def test_foot_sensor_topics_give_the_contacts(logs, tmp_path):
    """A force/torque sensor on the left foot (WrenchStamped, the link's axes) and a contact flag on the right
    (Bool): each foot's contacts come from its topic (threshold with hysteresis on the sensor's normal force in the
    world; the flag as is), the right foot's are the truth's on every frame, and the forces stay within bounds."""
    data = with_foot_sensors(logs["stepping"], standard_topics_of_log(logs["stepping"]), ["l_foot"], ["r_foot"])
    table, summary = _replay(_copy(logs["stepping"], tmp_path / "sensors.bag", data, drop_fraction=0.02),
                             tmp_path / "sensors")
    assert summary["robot_log"]["contacts"] == {"l_foot": "force /l_foot/wrench", "r_foot": "flags /r_foot/contact"}
    c = compare_with_truth(logs["stepping"], table, FEET, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    right = compare_with_truth(logs["stepping"], table, ["r_foot"], EPOCH_NS)
    assert right.agreement == 1.0
    assert c.rms_fraction("eq17_smooth") <= STEPPING_EST_BOUND, c.rms_fraction("eq17_smooth")


def test_force_contacts_switch_with_hysteresis():
    """A normal force ramping up and down through the thresholds (2 % and 0.8 % of m g): touch-down above 2 %,
    lift-off below 0.8 %, the state kept in between; a foot without a sensor (NaN) never touches."""
    weight = 500.0
    f = np.array([0.0, 5.0, 9.0, 11.0, 6.0, 4.5, 3.9, 6.0, 9.9, 10.1, np.nan])[:, None]
    states = force_contacts(f, weight, np.array([False]), ContactThresholds())[:, 0]
    np.testing.assert_array_equal(states, [0, 0, 0, 1, 1, 1, 0, 0, 0, 1, 0])


@pytest.mark.slow
def test_imu_only_base_from_the_leg_kinematics(logs, tmp_path):
    """No base pose, only the IMU: orientation and gyro from it, the linear velocity from the stance feet's leg
    kinematics (through the step: the stance changes twice), the acceleration from its accelerometer; the contacts
    and forces within the stepping bounds."""
    table, summary = _replay(_copy(logs["stepping"], tmp_path / "imu_only.bag", pose=False, drop_fraction=0.02),
                             tmp_path / "imu_only")
    base = summary["robot_log"]["base"]
    assert base == {**base, "orientation": "imu", "linear_velocity": "leg kinematics of the stance feet",
                    "angular_velocity": "gyro /imu", "linear_acceleration": "accelerometer /imu"}
    c = compare_with_truth(logs["stepping"], table, FEET, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= STEPPING_EST_BOUND, c.rms_fraction("eq17_smooth")


@pytest.mark.slow
def test_resampled_frames_on_a_fixed_grid(stepping_copies, logs, tmp_path):
    """``resample_hz=250`` on the copy with dropped frames: frames every 4 ms exactly, the joint states
    interpolated onto them, the contacts and forces within the stepping bounds."""
    path = stepping_copies["ros1"]
    table, _ = _replay(path, tmp_path / "resampled", resample_hz=250.0)
    assert set(np.diff(table["t_ns"].to_numpy())) == {4_000_000}
    assert len(table) >= 0.99 * 3.0 * 250
    c = compare_with_truth(logs["stepping"], table, FEET, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= STEPPING_EST_BOUND, c.rms_fraction("eq17_smooth")


@pytest.mark.slow
def test_motion_capture_noise_is_carried_by_the_accelerometer(logs, tmp_path):
    """0.5 mm white noise on the motion-capture position (and a realistic IMU's noise): with the accelerometer
    (``auto``) the squat's forces stay within 1 % of m g; the second derivative of the poses (``derivative``) is ten
    times worse, the reason the accelerometer is the default."""
    path = _copy(logs["squat"], tmp_path / "mocap.bag", noise=MOCAP_NOISE)
    errors = {}
    for mode in ("auto", "derivative"):
        table, summary = _replay(path, tmp_path / mode, state=StateOptions(base_acceleration=mode))
        errors[mode] = compare_with_truth(logs["squat"], table, FEET, EPOCH_NS).rms_fraction("eq17_smooth")
        expected = "accelerometer /imu" if mode == "auto" else "derivative of the base velocity"
        assert summary["robot_log"]["base"]["linear_acceleration"] == expected
    assert errors["auto"] <= MOCAP_SQUAT_EST_BOUND, errors
    assert errors["derivative"] >= 10 * errors["auto"], errors


def _with_imu_link(xml: str, xyz: str) -> str:
    return xml.replace("</robot>", f"""<link name="imu_link"/>
  <joint name="imu_joint" type="fixed"><parent link="pelvis"/><child link="imu_link"/>
    <origin xyz="{xyz}" rpy="3.14159265359 0 1.57079632679"/></joint>
</robot>""")


@pytest.mark.slow
def test_imu_on_a_link_fixed_to_the_base(logs, tmp_path, biped_spec):
    """An IMU mounted 0.62 m off the pelvis and rotated (a fixed link of the URDF), on the stepping log: its
    readings are carried to the base (axes; the lever arm's omegadot x r + omega x (omega x r) out of the
    accelerometer) and the contacts and forces are within the stepping bounds; a URDF that puts the IMU at the
    pelvis origin (the lever arm ignored) gets them wrong."""
    urdf = _with_imu_link(biped_spec.urdf_xml, "0.3 -0.2 0.5")
    data = replace(standard_topics_of_log(logs["stepping"]), urdf=urdf)
    path = _copy(logs["stepping"], tmp_path / "imu_link.bag", data, imu_frame="imu_link")
    results = {}
    for label, xml in (("mounted", urdf), ("no lever arm", _with_imu_link(biped_spec.urdf_xml, "0 0 0"))):
        (tmp_path / "imu.urdf").write_text(xml)
        table, summary = _replay(path, tmp_path / "imu_link", urdf=tmp_path / "imu.urdf")
        results[label] = compare_with_truth(logs["stepping"], table, FEET, EPOCH_NS)
        if label == "mounted":
            base = summary["robot_log"]["base"]
            assert base["imu_frame"] == "imu_link" and base["imu_offset_m"] == pytest.approx([0.3, -0.2, 0.5])
    c = results["mounted"]
    assert c.agreement >= CONTACT_AGREEMENT and c.rms_fraction("eq17_smooth") <= STEPPING_EST_BOUND, (c.agreement,
                                                                                             c.rms_fraction("eq17_smooth"))
    wrong = results["no lever arm"]
    assert wrong.agreement < CONTACT_AGREEMENT and wrong.rms_fraction("eq17_smooth") > 2 * STEPPING_EST_BOUND


# ------------------------------------------------------------------------------------------------ bad input
def _topics(log: Path) -> StandardTopics:
    return standard_topics_of_log(log)


def _fails(argv: list[str], capsys, *expected: str) -> None:
    assert main(argv) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(e in err[0] for e in expected), err


def test_bad_input_is_one_line_with_exit_4(logs, tmp_path, capsys):
    """No joint states, neither a pose nor an IMU, a URDF of other joints, stamps going backwards, a foot frame the
    URDF lacks: each one line naming what is missing and what was found, exit 4."""
    data = _topics(logs["squat"])
    prof = ["--profile", str(BIPED_PROFILE), "--quiet"]
    blind = write_standard_log(tmp_path / "blind.bag", data, "ros1", imu=False, pose=False)
    _fails(["replay", str(blind), *prof], capsys, "neither a base pose", "nor an IMU", "/joint_states")
    no_js = write_standard_log(tmp_path / "no_js.mcap", data, "ros2-mcap", joint_states=False)
    _fails(["replay", str(no_js), *prof], capsys, "no joint states", "/imu (sensor_msgs/msg/Imu)")
    _fails(["replay", str(blind), *prof, "--urdf", str(ROBOTS_DIR / "quadruped.urdf")], capsys,
           "names joints the URDF 'quadruped' lacks", "fl_hip_abd")
    t = data.t_ns.copy()
    t[100], t[101] = t[101], t[100]
    back = write_standard_log(tmp_path / "back.bag", data, "ros1", header_stamps_ns=t)
    _fails(["replay", str(back), *prof], capsys, "/joint_states stamps go backwards")
    _fails(["replay", str(back), "--feet", "l_sole:6d", "--quiet"], capsys, "foot frame 'l_sole' is not a link",
           "l_foot")


# ------------------------------------------------------------------------------------------------ the pieces
def _joint_state_messages(store, cdr: bool) -> list[bytes]:
    """7 serialized JointStates: 5 of joints a, bb; one of bb, a; one of a, bb, c (no efforts)."""
    T = store.types
    rng = np.random.default_rng(0)
    out = []
    for k, names in enumerate([["a", "bb"]] * 5 + [["bb", "a"], ["a", "bb", "c"]]):
        stamp = T["builtin_interfaces/msg/Time"](sec=k, nanosec=7)
        header = T["std_msgs/msg/Header"](**({} if cdr else {"seq": k}), stamp=stamp, frame_id="")
        n = len(names)
        msg = T["sensor_msgs/msg/JointState"](header=header, name=names, position=rng.normal(size=n),
                                              velocity=rng.normal(size=n), effort=np.zeros(0))
        ser = store.serialize_cdr if cdr else store.serialize_ros1
        out.append(bytes(ser(msg, "sensor_msgs/msg/JointState")))
    return out


def test_fixed_layout_decoder_equals_the_generic_one_and_falls_back():
    """JointState messages in CDR and ROS 1: the batch decoder gives the generic decoder's numbers; a message
    with the names in another order gets a layout of its own (two groups), a third shape too."""
    from rosbags.typesys import Stores, get_typestore

    for store, cdr in ((get_typestore(Stores.ROS2_HUMBLE), True), (get_typestore(Stores.ROS1_NOETIC), False)):
        de = store.deserialize_cdr if cdr else store.deserialize_ros1
        raws = _joint_state_messages(store, cdr)
        dec = TopicDecoder("/js", "sensor_msgs/msg/JointState", store.fielddefs,
                           functools.partial(de, typename="sensor_msgs/msg/JointState"), cdr, "test")
        groups = dec.decode(raws)
        assert [list(g.index) for g in groups] == [[0, 1, 2, 3, 4], [5], [6]]
        for g in groups:
            for row, i in enumerate(g.index):
                ref = de(raws[i], "sensor_msgs/msg/JointState")
                np.testing.assert_array_equal(g.arrays["position"][row], ref.position)
                assert g.arrays["header.stamp.sec"][row] == i
                assert "effort" not in g.arrays  # an empty sequence has no field
        assert dec.generic_messages == 0


def test_locked_joints_give_pinocchios_reduced_model(biped_spec):
    """Joints locked in the URDF (fixed at their values) give the model ``pinocchio.buildReducedModel`` makes of
    the full model at those values: the same M and h at random states (an independent reference)."""
    lock = {"l_knee_flex": 0.7, "torso_abd": -0.3, "r_hip_rot": 0.2}
    reduced = RobotModel.from_urdf(lock_joints(biped_spec.urdf_xml, lock))
    full = pin.buildModelFromXML(biped_spec.urdf_xml, pin.JointModelFreeFlyer())
    q_ref = pin.neutral(full)
    for j, val in lock.items():
        q_ref[full.joints[full.getJointId(j)].idx_q] = val
    ref = pin.buildReducedModel(full, [full.getJointId(j) for j in lock], q_ref)
    assert tuple(ref.names[2:]) == reduced.joint_names
    rng = np.random.default_rng(3)
    data = ref.createData()
    for _ in range(5):
        q = pin.randomConfiguration(ref, -np.ones(ref.nq), np.ones(ref.nq))
        v = rng.normal(size=ref.nv)
        np.testing.assert_allclose(reduced.mass_matrix(q), pin.crba(ref, data, q), atol=1e-12)
        np.testing.assert_allclose(reduced.bias(q, v), pin.nonLinearEffects(ref, data, q, v), atol=1e-11)


def test_continuous_joints_are_revolute_with_the_same_dynamics(biped_spec):
    """A continuous joint (Pinocchio: cos, sin) read as an unlimited revolute joint gives the same M and h at the
    same angle."""
    xml = biped_spec.urdf_xml.replace('name="torso_abd" type="revolute"', 'name="torso_abd" type="continuous"')
    assert 'type="continuous"' in xml
    cont = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    rev_xml, names = continuous_as_revolute(xml)
    assert names == ["torso_abd"]
    rev = RobotModel.from_urdf(rev_xml)
    rng = np.random.default_rng(4)
    q = rev.neutral()
    q[7:] = rng.uniform(-0.5, 0.5, rev.n_joints)
    qc = np.concatenate([q[:7], np.zeros(cont.nq - 7)])
    for j, name in enumerate(rev.joint_names):
        jm = cont.joints[cont.getJointId(name)]
        qc[jm.idx_q: jm.idx_q + jm.nq] = [np.cos(q[7 + j]), np.sin(q[7 + j])] if jm.nq == 2 else q[7 + j]
    v = rng.normal(size=rev.nv)
    data = cont.createData()
    np.testing.assert_allclose(rev.mass_matrix(q), pin.crba(cont, data, qc), atol=1e-12)
    np.testing.assert_allclose(rev.bias(q, v), pin.nonLinearEffects(cont, data, qc, v), atol=1e-11)


def test_shipped_profiles_and_profile_errors(tmp_path):
    """The two shipped profiles load (the biped's feet are 6-D with its sole); a profile with an unknown key or a
    bad value is one InputError naming the file and the key."""
    from pipeline.errors import InputError

    biped = load_profile_file(BIPED_PROFILE)
    assert [f.kind for f in biped.feet] == ["6d", "6d"] and len(biped.feet[0].sole_m) == 4
    assert [f.frame for f in load_profile_file(ROBOTS_DIR / "quadruped.profile.toml").feet] == [
        "fl_shank", "fr_shank", "hl_shank", "hr_shank"]
    bad = tmp_path / "bad.toml"
    bad.write_text('[feet.a]\nframe = "x"\ncolour = 3\n')
    with pytest.raises(InputError, match=r"bad\.toml: unknown key\(s\) \['colour'\] in \[feet\.a\]"):
        load_profile_file(bad)
    bad.write_text('[robot]\nfriction_coefficient = -1\n')
    with pytest.raises(InputError, match=r"robot\.friction_coefficient must be > 0"):
        load_profile_file(bad)


def test_hysteresis_holds_between_the_thresholds():
    """A state turns on where ``on`` holds and off where ``off`` holds, and keeps its value in between (the
    initial state before the first decisive frame)."""
    on = np.array([0, 1, 0, 0, 0, 0], bool)[:, None]
    off = np.array([0, 0, 0, 1, 0, 0], bool)[:, None]
    np.testing.assert_array_equal(hysteresis(on, off, np.array([True]))[:, 0], [1, 1, 1, 0, 0, 0])
