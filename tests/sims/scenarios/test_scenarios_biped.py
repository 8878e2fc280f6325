"""The biped in DART: short runs of the paper's experiments (Section IV A-D) against the plant's ground truth.

Runs come from the session's ``sim_run`` (tests/sims/conftest.py): a run two tests read is simulated once.
"""

from __future__ import annotations

import numpy as np
import pytest

import sims.robots

G = 9.81


def _rms(sink, joints=("l_hip_flex", "l_knee_flex", "l_ankle_flex")) -> np.ndarray:
    model = sims.robots.load("biped").model()
    q, q_des = sink.array("q"), sink.array("q_des")
    idx = [model.joint_index(j) for j in joints]
    return np.sqrt(np.mean((q[:, 7:][:, idx] - q_des[:, idx]) ** 2, axis=0))


@pytest.fixture(scope="module")
def standing(sim_run):
    return sim_run("biped_stand", "pdff", 2.0)


def test_standing_ground_forces_sum_to_weight(standing):
    """Standing with PD+FF: the plant's summed vertical force equals m g within 1% (after settling)."""
    result, sink, _ = standing
    assert not result.fell
    mg = sims.robots.load("biped").model().total_mass_kg * G
    fz = sink.array("truth_force")[:, :, 2].sum(axis=1)
    settled = fz[250:]  # after 0.5 s
    np.testing.assert_allclose(settled, mg, rtol=0.01)


def test_standing_eq17_forces_match_the_plant_per_foot(standing):
    """The controller's eq-17 forces, summed per foot, match the plant's per-foot forces.

    Tolerance: 2% of m g per foot and axis. eq 17 predicts the force the rigid-contact model needs
    for qdd_des; the plant's feet are springs (2 mm sink) whose small motions and the 2 ms control
    period leave a residual of a few newtons (measured ~1 N once settled).
    """
    _, sink, _ = standing
    mg = sims.robots.load("biped").model().total_mass_kg * G
    pred = sink.array("predicted_forces")[250:].reshape(-1, 8, 3)
    truth = sink.array("truth_force")[250:]
    for foot in range(2):
        sl = slice(4 * foot, 4 * foot + 4)
        np.testing.assert_allclose(pred[:, sl].sum(axis=1), truth[:, sl].sum(axis=1), atol=0.02 * mg)


@pytest.mark.slow  # simulates seconds of a motion
def test_slow_squat_feedforward_tracks_3x_better_with_the_same_gains(sim_run):
    """Slow squat, same gains: PD+FF tracks hip, knee and ankle flexion at least 3x better (RMS) than PD."""
    _, pd, _ = sim_run("biped_squat_slow", "pd", 3.0)
    _, ff, _ = sim_run("biped_squat_slow", "pdff", 3.0)
    rms_pd, rms_ff = _rms(pd), _rms(ff)
    assert np.all(rms_ff * 3 < rms_pd), (rms_pd, rms_ff)


@pytest.mark.slow  # simulates seconds of a motion
def test_feedforward_keeps_accuracy_with_4x_lower_stiffness(sim_run):
    """Compliance at equal accuracy: PD+FF with a quarter of the stiffness (half the damping) still tracks
    better than PD at full gains."""
    _, pd, _ = sim_run("biped_squat_slow", "pd", 3.0)
    _, soft, _ = sim_run("biped_squat_slow", "pdff", 3.0, gain_scale=0.25)
    assert np.all(_rms(soft) < _rms(pd)), (_rms(soft), _rms(pd))


@pytest.mark.slow  # simulates seconds of a motion
def test_fast_squat_pd_falls_and_feedforward_does_not(sim_run):
    """Fast (5x) squat: PD only falls (a fall event is recorded); PD+FF stays up for the whole 3 s run."""
    r_pd, sink_pd, _ = sim_run("biped_squat_fast", "pd", 3.0)
    r_ff, _, _ = sim_run("biped_squat_fast", "pdff", 3.0)
    assert r_pd.fell and any(kind == "fall" for _, kind, _ in sink_pd.events)
    assert not r_ff.fell


@pytest.mark.slow
def test_stepping_survives_two_pushes_and_every_contact_switch_for_10_s(sim_run):
    """Stepping with eq 19-20 balance (PD+FF), the first 10 s of the scenario (ideal plant, seed 0): the 200 N /
    150 ms pushes at 4 and 9 s (toward -y: in double support at the right foot's touch-down, in double support
    mid-shift) and all 12 contact switches are survived; the base tracks its planned x-y to 0.04 m RMS (measured
    0.009 m) and tilts less than 0.15 rad (measured 0.018 rad). One run of a contact-rich motion: the evaluation
    reports the survival over seeds and push magnitudes (``biped_stepping.survived``); this is the nominal run's."""
    r, sink, setup = sim_run("biped_stepping", "pdff", 10.0)
    assert not r.fell
    pushes = [t for t, kind, _ in r.events if kind == "push_start"]
    assert pushes == [4_000_000_000, 9_000_000_000]
    switches = [t for t, kind, _ in r.events if kind == "contact_switch"]
    assert len(switches) == 12
    assert sum(t > pushes[-1] for t in switches) >= 1  # the last push is followed by a touch-down
    q = sink.array("q")
    planned = np.array([setup.motion(t * 1e-9).base_xy[0] for t in sink.t_ns])
    rms = np.sqrt(np.mean(np.sum((q[:, :2] - planned) ** 2, axis=1)))
    tilt = 2 * np.arcsin(np.clip(np.hypot(q[:, 3], q[:, 4]), 0.0, 1.0))
    assert rms < 0.04, rms
    assert tilt.max() < 0.15, tilt.max()


@pytest.mark.slow
def test_stepping_pd_only_falls(sim_run):
    """Stepping with PD only (no feedforward, so no eq 19-20 balance): it falls (measured at 6.0 s,
    2 s after the push at 4 s) before 8 s. (The run is 10 s long like the PD+FF run's, so it tracks the plan
    that run tracks, built once; a fall ends the run.)"""
    r, sink, _ = sim_run("biped_stepping", "pd", 10.0)
    assert r.fell and any(kind == "fall" for _, kind, _ in sink.events)
    assert r.fall_time_s < 8.0
