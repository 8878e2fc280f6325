"""Outcomes over seeds (:mod:`sims.evaluation.outcomes`): the chatter measure, the force checks and the
distributions, against analytic cases and hand-counted frames (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sims.evaluation.outcomes import (
    FORCE_TOL_N,
    _force_checks,
    distribution,
    markdown,
    second_difference_ratio,
    summarize,
)

ROUNDING = 1e-12  # sums of a few hundred O(1) products


def test_second_difference_ratio_of_analytic_signals():
    """Columns with a closed-form second difference: a sinusoid ``sin(w k)`` has ``d2 = -4 sin^2(w/2) x``,
    so the ratio is ``4 sin^2(w/2) RMS(x[1:-1]) / RMS(x)``; a period-2 alternation (chatter at the frame
    rate) has ratio 4, a ramp 0 (a smooth change is not chatter), a zero column NaN."""
    k = np.arange(500.0)
    w = 2 * math.pi / 25  # 25 frames per period: 20 Hz at the 500 Hz control rate
    x = np.column_stack([np.sin(w * k), (-1.0) ** k, 0.3 * k - 2.0, np.zeros_like(k)])
    r = second_difference_ratio(x)
    sine = x[:, 0]
    ref = 4 * math.sin(w / 2) ** 2 * np.sqrt(np.mean(sine[1:-1] ** 2)) / np.sqrt(np.mean(sine**2))
    assert r[0] == pytest.approx(ref, rel=ROUNDING)
    assert r[0] == pytest.approx(0.0630, abs=5e-4)  # about the smooth crawl's 0.05-0.07
    assert r[1] == pytest.approx(4.0, rel=ROUNDING)
    assert abs(r[2]) < ROUNDING
    assert math.isnan(r[3])


def test_second_difference_ratio_sees_a_small_frame_rate_chatter_on_a_smooth_signal():
    """A smooth 1 Hz signal (amplitude 1) plus a period-2 alternation of amplitude ``a``: the second
    difference is the alternation's (``4 a``) plus the sinusoid's (tiny), so the ratio is
    ``4 a / sqrt(1/2 + a^2)`` to within the sinusoid's share, and 0.1 of chatter reads as ~0.56."""
    k = np.arange(1000.0)
    a = 0.1
    x = (np.sin(2 * math.pi * k / 500) + a * (-1.0) ** k)[:, None]
    ref = 4 * a / math.sqrt(0.5 + a**2)
    smooth_share = 4 * math.sin(math.pi / 500) ** 2 / a  # the sinusoid's d2 relative to the alternation's
    assert second_difference_ratio(x)[0] == pytest.approx(ref, rel=2 * smooth_share)
    assert 0.5 < ref < 0.6


def test_force_checks_count_pulling_and_out_of_cone_frames():
    """Hand-built frames (world point forces, 3 per contact), mu = 0.5:
    a frame with one contact at |f_t| / f_z = 0.4 and one at 0.5 (on the cone) is feasible;
    one with a contact at 0.6 is outside the cone; one with f_z = -1 N pulls (and its other
    contact, at 0.2, is inside); a zero force is neither; empty and non-finite frames are skipped.
    The worst ratio is the largest over pushing contacts (0.6), the pulling one excluded."""
    frames = [
        np.array([0.4, 0.0, 1.0, 0.0, 5.0, 10.0]),  # 0.4 and 0.5: inside / on the cone
        np.array([0.36, 0.48, 1.0]),  # |f_t| = 0.6: outside
        np.array([3.0, 4.0, -1.0, 0.2, 0.0, 1.0]),  # pulls; the other inside
        np.zeros(3),  # unloaded contact
        np.array([0.0, 0.0, -0.5 * FORCE_TOL_N]),  # rounding of a zero force: no pull
        np.zeros(0),  # no contact in the set
        np.array([np.nan, 0.0, 1.0]),  # a failed solve
    ]
    c = _force_checks(frames, mu=0.5)
    assert c["force_pulling_frames"] == 1
    assert c["force_outside_cone_frames"] == 1
    assert c["force_worst_tangential_ratio"] == pytest.approx(0.6, rel=ROUNDING)
    assert _force_checks(frames, mu=0.7)["force_outside_cone_frames"] == 0


def test_distribution_drops_missing_values_and_reports_median_and_range():
    """None and NaN are no value: the median, min and max are numpy's of the rest; none left gives n = 0."""
    d = distribution([0.3, None, 0.1, float("nan"), 0.4, 0.2])
    assert d == {"n": 4, "median": pytest.approx(0.25), "min": 0.1, "max": 0.4}
    assert distribution([None, float("nan")]) == {"n": 0, "median": None, "min": None, "max": None}


def _run(scenario, controller, seed, fell, distance, ratio, over=0, pull=0, cone=0):
    return {"scenario": scenario, "controller": controller, "seed": seed, "fell": fell,
            "fall_time_s": 7.5 if fell else None, "distance_m": distance, "ff_d2_ratio": {"fl_knee_flex": ratio},
            "tau_max_Nm": 2.0 + seed, "torque_over_limit_frames": over, "force_pulling_frames": pull,
            "force_outside_cone_frames": cone}


def test_summarize_groups_by_scenario_and_controller():
    """Per scenario / controller: the fall count, fall times only of the runs that fell, the knee's ratio
    without PD-only NaNs, and the limit and force counts summed over seeds; the table has one row each."""
    runs = [_run("quadruped_rockboard", "pdff", 0, False, 0.40, 0.07, over=2, cone=5),
            _run("quadruped_rockboard", "pdff", 1, True, 0.20, 0.09, pull=3, cone=1),
            _run("quadruped_rockboard", "pdff", 2, False, 0.38, 0.08),
            _run("quadruped_rockboard", "pd", 0, True, 0.05, float("nan"))]
    s = summarize(runs)
    ff = s["quadruped_rockboard/pdff"]
    assert (ff["runs"], ff["falls"], ff["seeds"]) == (3, 1, [0, 1, 2])
    assert ff["distance_m"] == {"n": 3, "median": 0.38, "min": 0.20, "max": 0.40}
    assert ff["fall_time_s"] == {"n": 1, "median": 7.5, "min": 7.5, "max": 7.5}
    assert ff["ff_d2_ratio"]["median"] == pytest.approx(0.08)
    assert (ff["torque_over_limit_frames"], ff["force_pulling_frames"], ff["force_outside_cone_frames"]) == (2, 3, 6)
    pd = s["quadruped_rockboard/pd"]
    assert (pd["runs"], pd["falls"], pd["ff_d2_ratio"]["n"]) == (1, 1, 0)
    table = markdown(s)
    assert len(table) == 2 + 2
    assert table[2].startswith("| quadruped_rockboard/pdff | 1 / 3 | 0.380 [0.200, 0.400] | 7.5 [7.5, 7.5] | 0.080")
    assert "| quadruped_rockboard/pd | 1 / 1 | 0.050 [0.050, 0.050] | 7.5 [7.5, 7.5] | - |" in table[3]
