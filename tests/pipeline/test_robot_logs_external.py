"""Robots we did not make (issue 12, Prove it): ``example-robot-data``'s Solo 12 (point feet) and Talos (flat feet,
arms, head and grippers locked) moved in DART by the PD + feedforward controller, exported with standard topics only
(the URDF as shipped, meshes and Gazebo sensors included; Talos's /joint_states without the locked joints) and
replayed like a user would: ``--feet`` on the command line for Solo, the robot profile file for Talos. The forces
are checked against the simulator's truth, the ID torques against the applied ones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
from robot_logs import compare_with_truth, moment_rms_fraction

from pipeline.cli import main
from pipeline.robot.model import RobotModel
from pipeline.robot.urdf import lock_joints, parse_urdf, strip_mesh_files
from sims.plant.bridge import DartPinocchioMap, load_skeleton
from sims.robots.external import EXTERNAL_ROBOTS, export_external_log, external_spec, external_urdf
from sims.ros_export import EPOCH_NS

DURATION_S = 2.0  # the sway's first 2 s: the ramp-in and most of a 0.5 Hz period
CONTACT_AGREEMENT = 0.98
# Per-foot force error RMS over the frames, as a fraction of m g (Solo 24.5 N, Talos 886 N): the feet never leave
# the ground, so the error is the smoothing (20 Hz) of the accelerations and the ground's compliance (the soles
# roll a few mm/s on the 2 mm-deep penalty ground, which eq 15-17's rigid contact does not model).
SOLO_EST_BOUND = 0.01  # measured 0.0034 (eq17-smooth), 0.0033 (eq6)
TALOS_EST_BOUND = 0.01  # measured 0.0036 (eq17-smooth), 0.0028 (eq6)
TALOS_MOMENT_BOUND = 0.02  # sole moments as a fraction of m g x 0.119 m (the sole corner's distance); measured 0.005
# The model residual (the part of the applied torque no dynamics-consistent torque has; the ideal model leaves the
# smoothing and the compliance): RMS per joint, N m.
SOLO_MODEL_RESIDUAL_NM = 0.01  # measured 0.0022 (torques of 0.1-1 N m)
TALOS_MODEL_RESIDUAL_NM = 1.5  # measured 0.77 on the torso (torques up to 110 N m)


@pytest.fixture(scope="module")
def recordings(short_log):
    """Each robot's sway, recorded by ``fbid-sim``'s runner (an fbid log with the simulator's truth)."""
    return {"solo12": short_log("solo12_sway", "pdff", DURATION_S), "talos_reduced": short_log("talos_squat", "pdff",
                                                                                               DURATION_S)}


def _replay(argv: list[str], out: Path) -> tuple[pd.DataFrame, dict]:
    code = main(["replay", *argv, "--quiet", "--table", f"{out}.parquet", "--summary", f"{out}.json"])
    assert code == 0
    return pd.read_parquet(f"{out}.parquet"), json.loads(Path(f"{out}.json").read_text())


def test_shipped_urdfs_load_cleanly_and_the_plant_is_their_locked_model():
    """Both URDFs as shipped: Talos's 32 moving joints are found (its ``<transmission>`` joints and Gazebo
    ``<sensor type="depth|imu">`` elements are not joints), its four massless camera frames are the only links the
    plant drops (DART would warn about their zero mass), and the plant's model, in DART and in Pinocchio, has the
    mass matrix and bias of ``pinocchio.buildReducedModel`` of the shipped URDF at the locked values."""
    talos = parse_urdf(strip_mesh_files(external_urdf("talos_reduced"))[0])
    assert len(talos.joints) == 32 and all(t == "revolute" for t in talos.joints.values())
    for name, robot in EXTERNAL_ROBOTS.items():
        spec = external_spec(name)
        links = set(parse_urdf(spec.urdf_xml).links)
        dropped = set(parse_urdf(strip_mesh_files(external_urdf(name))[0]).links) - links
        assert dropped == ({f"rgbd_{k}_frame" for k in ("depth", "depth_optical", "rgb", "rgb_optical")}
                           if name == "talos_reduced" else set())
        model = spec.model()
        skel = load_skeleton(spec.urdf_xml, name)
        bridge = DartPinocchioMap(skel, model)  # checks the joints and the total mass
        assert all(skel.getBodyNode(i).getMass() > 0 for i in range(skel.getNumBodyNodes()))
        full = pin.buildModelFromXML(strip_mesh_files(external_urdf(name))[0], pin.JointModelFreeFlyer())
        q_lock = pin.neutral(full)
        for j, val in robot.locked.items():
            q_lock[full.joints[full.getJointId(j)].idx_q] = val
        ref = pin.buildReducedModel(full, [full.getJointId(j) for j in robot.locked], q_lock)
        assert tuple(ref.names[2:]) == model.joint_names
        data = ref.createData()
        rng = np.random.default_rng(5)
        for _ in range(3):
            q = pin.randomConfiguration(ref, -np.ones(ref.nq), np.ones(ref.nq))
            v = rng.normal(size=ref.nv)
            np.testing.assert_allclose(model.mass_matrix(q), pin.crba(ref, data, q), atol=1e-11)
            np.testing.assert_allclose(model.bias(q, v), pin.nonLinearEffects(ref, data, q, v), atol=1e-10)
            bridge.set_dart_state(skel, q, v)
            M_dart, h_dart = bridge.dynamics_to_pinocchio(q, v, skel.getMassMatrix(),
                                                          skel.getCoriolisAndGravityForces())
            np.testing.assert_allclose(M_dart, pin.crba(ref, data, q), atol=1e-10)
            np.testing.assert_allclose(h_dart, pin.nonLinearEffects(ref, data, q, v), atol=1e-9)
        # the replay's locking (a fixed joint at the value) is the same model
        locked = RobotModel.from_urdf(lock_joints(strip_mesh_files(external_urdf(name))[0], robot.locked))
        np.testing.assert_allclose(locked.mass_matrix(q), pin.crba(ref, data, q), atol=1e-11)


@pytest.mark.slow
def test_solo12_replayed_with_feet_on_the_command_line(recordings, tmp_path):
    """Solo 12 as a ROS 2 MCAP file (2 % of the joint-state frames dropped, the pose at 250 Hz), replayed with
    ``--feet FL_FOOT FR_FOOT HL_FOOT HR_FOOT``: all four feet in contact on >= 98 % of the frames, per-foot forces
    within 1 % of m g of the truth, and the applied torque consistent with the dynamics within 0.01 N m RMS (its
    difference from the least-norm ID torque is the internal force between the four feet)."""
    path = export_external_log(recordings["solo12"], tmp_path / "solo.mcap", "ros2-mcap", pose_every=2,
                               drop_fraction=0.02)
    feet = [f.name for f in EXTERNAL_ROBOTS["solo12"].feet]
    table, summary = _replay([str(path), "--feet", *feet], tmp_path / "solo")
    c = compare_with_truth(recordings["solo12"], table, feet, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= SOLO_EST_BOUND, c.rms_fraction("eq17_smooth")
    assert c.rms_fraction("eq6") <= SOLO_EST_BOUND, c.rms_fraction("eq6")
    assert summary["robot_log"]["meshes_ignored"] > 0 and summary["robot_log"]["locked_joints"] == {}
    assert max(summary["tau_model_residual_rms_Nm"].values()) <= SOLO_MODEL_RESIDUAL_NM
    assert max(summary["tau_internal_rms_Nm"].values()) > 10 * SOLO_MODEL_RESIDUAL_NM  # four feet: internal forces


@pytest.mark.slow
def test_talos_replayed_with_its_profile_and_locked_arms(recordings, tmp_path):
    """Talos as a rosbag2 folder whose /joint_states holds the legs and the torso only, replayed with the shipped
    profile (6-D soles; arms, head and grippers locked at half sitting): the 18 locked joints are listed, both feet
    in contact on >= 98 % of the frames, the per-foot forces within 1 % of m g and the sole moments within 2 % of
    m g x 0.119 m of the truth, and the applied torques consistent with the dynamics within 1.5 N m RMS."""
    robot = EXTERNAL_ROBOTS["talos_reduced"]
    path = export_external_log(recordings["talos_reduced"], tmp_path / "talos", "rosbag2-sqlite3", pose_every=2,
                               drop_fraction=0.02)
    table, summary = _replay([str(path), "--profile", str(robot.profile_path)], tmp_path / "talos")
    feet = [f.name for f in robot.feet]
    c = compare_with_truth(recordings["talos_reduced"], table, feet, EPOCH_NS)
    assert c.agreement >= CONTACT_AGREEMENT, c.agreement
    assert c.rms_fraction("eq17_smooth") <= TALOS_EST_BOUND, c.rms_fraction("eq17_smooth")
    assert c.rms_fraction("eq6") <= TALOS_EST_BOUND, c.rms_fraction("eq6")
    moment = moment_rms_fraction(recordings["talos_reduced"], table, feet, EPOCH_NS)
    assert moment <= TALOS_MOMENT_BOUND, moment
    rl = summary["robot_log"]
    assert rl["locked_joints"] == dict(robot.locked) and rl["log_joints"] == list(robot.log_joints)
    assert max(summary["tau_model_residual_rms_Nm"].values()) <= TALOS_MODEL_RESIDUAL_NM
