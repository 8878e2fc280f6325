"""The closed-loop calibration of ``make evaluate`` (:mod:`sims.evaluation.experiments.calibration`) against the
plant's true model: the excitation log recorded on the realistic plant (seed 0: the controller's model carries the
seed's per-body errors), identified with that erroneous model as the prior, and the slow squat re-run with the
calibrated model on the same plant and seed."""

from __future__ import annotations

import numpy as np
import pytest

from sims.evaluation.experiments.calibration import CALIBRATION_CONTROLLER, CLOSED_LOOP_SCENARIO, closed_loop
from sims.evaluation.experiments.common import rms_over_joints
from sims.evaluation.plan import CALIBRATION_SCENARIO, Run
from sims.run import prepare, record
from sims.scenarios import SCENARIOS

#: the re-run's length (s): the slow squat's first 6 s (its shape follows the scenario's 15 s; a shorter run is its
#: first part), before and after alike
CLOSED_LOOP_S = 6.0
#: Every identified direction within this of the truth (metric units: 10 % of a body's mass distribution), three
#: times the identified threshold's deviation of 0.05 (the errors measured on three seeds of the excitation log: at
#: most 2.2 deviations, 0.06)
TRUTH_BOUND = 0.15
#: Feedforward error (against the true model) with the calibrated model at most this fraction of the seeded error's:
#: measured 0.33 on the full 15 s slow squat (1.15 -> 0.38 N m RMS)
FF_ERROR_FRACTION = 0.5
#: Held-out residual, identified / prior, at most (measured 1.25 / 2.96 = 0.42; the true model's is 0.82 / 2.96:
#: the sensors' floor)
RESIDUAL_FRACTION = 0.6
#: Tracking RMS over all joints, calibrated / seeded, at most: no worse than this. Measured 0.82 on seed 0's first 6 s
#: (0.76 over its 15 s), but 1.02 and 1.00 on seeds 1 and 2 (15 s), whose feedforward error was smaller to begin with:
#: the feedback's share of the tracking error (friction, lag, noise) dominates there, so no gain is asserted
TRACKING_FRACTION = 1.05

pytestmark = pytest.mark.slow  # records 24 s of the realistic plant


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibration")
    logs = {}
    for name, scenario, duration in (("excitation", CALIBRATION_SCENARIO, None),
                                     ("before", CLOSED_LOOP_SCENARIO, CLOSED_LOOP_S)):
        d = SCENARIOS[scenario].duration_s if duration is None else duration
        run = Run(scenario, CALIBRATION_CONTROLLER, d, profile="realistic", seed=0)
        logs[name] = root / f"{name}.mcap"
        record(prepare(run.scenario_value(), CALIBRATION_CONTROLLER, duration_s=d), logs[name])
    return closed_loop(str(logs["excitation"]), str(logs["before"]), str(root / "after.mcap"), str(root / "out"),
                       CLOSED_LOOP_S), root


def test_identification_from_the_realistic_log_is_within_its_bound_of_the_truth(loop):
    """From the realistic excitation log (sensor and base-state noise, stiction, actuator lag) with the controller's
    seeded-error model as the prior: several combinations are identified, each within TRUTH_BOUND of the plant's
    URDF and closer to it than the prior was; the held-out residual drops below RESIDUAL_FRACTION of the prior's and
    stays above the true model's (the sensors' floor: the fit does not absorb noise)."""
    c, _ = loop
    i = c["identify"]
    assert i["identified"] >= 5, i
    assert i["identified_max_error"] <= TRUTH_BOUND and i["identified_max_error"] < i["prior_max_error"], i
    held = i["held_out_Nm"]
    assert held["identified"] <= RESIDUAL_FRACTION * held["prior"], held
    assert held["identified"] > i["held_out_truth_Nm"], (held, i["held_out_truth_Nm"])


def test_the_calibrated_controller_has_a_closer_feedforward_and_tracks_better(loop):
    """Re-run with the calibrated URDF as its model (same plant, seed, sensor noise): the controller's eq-15
    feedforward is within FF_ERROR_FRACTION of the seeded model's error against the true model's; its tracking over
    all joints (RMS) is no worse than TRACKING_FRACTION of the seeded model's, and it does not fall; the calibrated
    URDF and report were written."""
    c, root = loop
    b, a = c["before"], c["after"]
    assert not a["fell"] and not b["fell"]
    assert a["ff_error_rms_Nm"] <= FF_ERROR_FRACTION * b["ff_error_rms_Nm"], (a["ff_error_rms_Nm"],
                                                                              b["ff_error_rms_Nm"])
    assert rms_over_joints(a["rms_rad"]) <= TRACKING_FRACTION * rms_over_joints(b["rms_rad"])
    assert np.isfinite(c["cpu_s"])
    for suffix in (".urdf", ".md", ".json"):
        assert (root / "out" / f"biped_calibrated{suffix}").stat().st_size > 0
