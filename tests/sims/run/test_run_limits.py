"""A controller within its limits, recorded and replayed: its departures from eq 15 are events, and the replay tells
eq 15's frames (reproduced to rounding) from the limited ones (counted, with how far they moved the feedforward)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import RobotProfile, open_log
from pipeline.replay import run_replay
from sims.run import prepare, record
from sims.scenarios import get_scenario

MACHINE_NM = 1e-9  # the replay's eq-15 torque against the logged feedforward: rounding of the same computation


@pytest.fixture(scope="module")
def limited_log(tmp_path_factory):
    """0.6 s of the knee-sparing squat with the knee weighted (ideal plant): eq 16 puts the feet's centres of
    pressure near the sole's edge, where the contact-force limits make the controller redistribute."""
    path = tmp_path_factory.mktemp("limits") / "knee_sparing_weighted.mcap"
    result = record(prepare(get_scenario("biped_knee_sparing"), "pdff_weighted", duration_s=0.6), path)
    return path, result


def test_limited_frames_are_logged_and_told_apart_by_the_replay(limited_log):
    """The log has ``id_limited_start`` / ``_end`` pairs; every command is within the torque limits; the replay
    reproduces the logged feedforward to rounding outside those episodes and counts the frames inside them (their
    durations at 500 Hz), where eq 15 differs from the logged feedforward."""
    path, result = limited_log
    starts = [e for e in result.events if e[1] == "id_limited_start"]
    ends = [e for e in result.events if e[1] == "id_limited_end"]
    assert starts and len(starts) == len(ends)
    assert {d["status"] for _, _, d in starts} <= {"redistributed", "no_force_limits", "clamped"}
    with open_log(path) as log:
        c = log.read_control()
        effort = RobotProfile.from_spec(log.header.robot_spec).effort_limit_Nm
    assert np.all(np.abs(c.tau_ff + c.tau_fb) <= effort * (1 + 1e-12))
    s = run_replay(path)
    assert s["tau_ff_max_error_Nm"] < MACHINE_NM
    lim = s["tau_ff_limited"]
    assert lim["episodes"] == len(starts)
    assert lim["frames"] == sum(round(d["duration_s"] / 0.002) for _, _, d in ends)
    assert lim["max_difference_Nm"] > MACHINE_NM
