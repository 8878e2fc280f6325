"""The evaluation's feasibility study: a paper experiment whose logs relied on infeasible torques or forces says so
in results.md, naming the log, the frames and the worst joint; a feasible one says nothing."""

from __future__ import annotations

from sims.evaluation.experiments.feasibility import experiment_note


def _counts(torque: int, pulling: int) -> dict:
    return {"frames": 100, "torque": torque, "torque_worst_ratio": 3.52, "torque_worst_joint": "l_ankle_abd",
            "unilateral_pred": pulling}


def test_experiment_note_names_the_infeasible_logs_only() -> None:
    """Only the experiment's own nominal logs count; the note gives frames and the worst ratio and joint."""
    r = {"feasibility": {"per_log": {"biped_stepping_pdff": _counts(69, 154), "biped_stepping_pd": _counts(0, 0),
                                     "biped_squat_slow_pdff": _counts(5, 5)}},
         "logs": {"biped_stepping_pdff": {"scenario": "biped_stepping", "mass_scale": 1.0},
                  "biped_stepping_pd": {"scenario": "biped_stepping", "mass_scale": 1.0},
                  "biped_squat_slow_pdff": {"scenario": "biped_squat_slow", "mass_scale": 1.0}}}
    (line, _) = experiment_note(r, {"scenario": "biped_stepping"})
    assert "biped_stepping_pdff: applied torques over the URDF limits in 69 of 100 frames (l_ankle_abd 3.52x" in line
    assert "pulling in 154 frames" in line and "biped_stepping_pd:" not in line and "squat" not in line
    r["feasibility"]["per_log"]["biped_stepping_pdff"] = _counts(0, 0)
    assert experiment_note(r, {"scenario": "biped_stepping"}) == []
