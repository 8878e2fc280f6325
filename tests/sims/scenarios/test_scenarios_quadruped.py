"""The quadruped crawl over unperceived terrain (Mistry et al. 2010, Section IV E), in short DART runs.

Runs are a few seconds of the 20 s scenarios (the plan is the first part of the same crawl); the
measured values quoted in the docstrings are from these short runs (seed 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sims.robots

FLAT_S = 5.2  # settle 0.5 s + five steps: every leg has swung once, the first again


def _distance_m(sink) -> float:
    q = sink.array("q")
    return float(q[-1, 0] - q[0, 0])


def _rms_rad(sink) -> float:
    return float(np.sqrt(np.mean((sink.array("q")[:, 7:] - sink.array("q_des")) ** 2)))


def _count(result, kind: str) -> int:
    return sum(1 for e in result.events if e[1] == kind)


@pytest.fixture(scope="module")
def flat_pdff(sim_run):
    return sim_run("quadruped_flat", "pdff", FLAT_S)


@pytest.mark.slow  # simulates seconds of a motion
def test_flat_ground_pdff_walks_forward_without_falling(flat_pdff):
    """Compliant PD + feedforward on flat ground: no fall, and the base walks at least 7 cm forward
    in 5.2 s (the plan: 0.5 s standing, then 0.08 m per 3.6 s cycle, the body shifting ahead of the
    feet at first; measured 10.3 cm), staying within 1 cm of the planned height (measured 3 mm)
    and within 5 degrees of upright (measured 1.3)."""
    result, sink, _ = flat_pdff
    assert not result.fell
    assert _distance_m(sink) > 0.07, _distance_m(sink)
    q = sink.array("q")
    nominal = sims.robots.load("quadruped").nominal_base_height_m
    assert np.all(np.abs(q[:, 2] - nominal) < 0.01)
    tilt = np.arccos(np.clip(1 - 2 * (q[:, 3] ** 2 + q[:, 4] ** 2), -1, 1))
    assert tilt.max() < math.radians(5)
    assert _count(result, "contact_switch") == 10  # five steps: a lift-off and a touch-down each


@pytest.mark.slow  # simulates seconds of a motion
def test_feedforward_carries_most_of_the_torque_on_flat_ground(flat_pdff):
    """Paper Fig. 11: the feedforward is the main contributor. Share
    ``sum |tau_ff| / (sum |tau_ff| + sum |tau_fb|)`` over the run above 0.55 (measured 0.69 here and
    0.64 over the full 20 s at the compliant gains; 0.91 at 50x softer gains; the rest is feedback
    on footfall transients and front-foot slips)."""
    _, sink, _ = flat_pdff
    ff, fb = np.abs(sink.array("tau_ff")).sum(), np.abs(sink.array("tau_fb")).sum()
    assert ff / (ff + fb) > 0.55, ff / (ff + fb)


@pytest.mark.slow
def test_pdff_tracks_the_joints_better_than_pd_with_the_same_gains(flat_pdff, sim_run):
    """Same (compliant) gains, same plan: RMS joint tracking error with the feedforward is below
    PD only's by at least a third (measured 0.0052 vs 0.0129 rad): the feedback no longer has to
    hold the weight."""
    _, ff, _ = flat_pdff
    _, pd, _ = sim_run("quadruped_flat", "pd", FLAT_S, overrides={"controller_overrides": {}})
    assert _rms_rad(ff) < 0.67 * _rms_rad(pd), (_rms_rad(ff), _rms_rad(pd))


@pytest.mark.slow
def test_obstacles_low_gain_pdff_keeps_walking(sim_run):
    """Over the unperceived obstacle field the compliant PD+FF robot stumbles on boxes it cannot
    see yet keeps walking: no fall and at least 6 cm forward in 7 s (measured 9.3 cm, 3 stumbles);
    the stiff PD robot over the same field is in ``make evaluate`` (results.md)."""
    result, sink, _ = sim_run("quadruped_obstacles", "pdff", 7.0)
    assert not result.fell
    assert _distance_m(sink) > 0.06, _distance_m(sink)
    assert _count(result, "stumble") >= 1  # the terrain was met: the plan never knew about it


@pytest.mark.slow
def test_rockboard_swing_stops_on_the_relief_and_the_id_uses_the_sensed_contact(sim_run):
    """The front-left foot's first swing (1.9-2.3 s in the plan) comes down on the unperceived rock board:
    its load cell senses the touch-down before the plan's (an "early" touch-down, the foot 2-4 cm above the
    plan's flat ground); from then on the controller's eq-15 contact set has the foot, though the plan
    still has it in swing; it holds there (within 5 mm over the next 0.3 s) instead of being pushed down
    to the believed ground; and the feedforward does not chatter (second-difference ratio of the knee
    below 0.15; measured 0.09 here, 0.70 on the rock board before issue 14)."""
    result, sink, setup = sim_run("quadruped_rockboard", "pdff", 2.6)
    assert not result.fell
    (t_td_ns, _, detail), *_ = [e for e in result.events if e[1] == "touchdown" and e[2]["foot"] == "fl_foot"]
    t_td = t_td_ns * 1e-9
    assert detail["timing"] == "early" and t_td < 2.29, (t_td, detail)
    t = sink.array("t_ns") * 1e-9
    k_td = int(np.searchsorted(t, t_td))
    z = sink.array("truth_position")[:, setup.plant.point_names.index("fl_foot"), 2]
    assert 0.02 <= z[k_td] <= 0.045, z[k_td]
    assert np.all(np.abs(z[k_td:k_td + 150] - z[k_td]) < 0.005)
    planned = [setup.motion.stance_at(x) for x in t]
    held = [k for k in range(k_td, len(t)) if "fl_foot" not in planned[k]]
    assert held and all("fl_foot" in sink.contacts[k] for k in held)
    knee = setup.controller.model.joint_names.index("fl_knee_flex")
    ff = sink.array("tau_ff")[:, knee]
    assert np.sqrt(np.mean(np.diff(ff, 2) ** 2)) < 0.15 * np.sqrt(np.mean(ff**2))
