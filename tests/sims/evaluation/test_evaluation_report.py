"""``make evaluate`` end to end on shortened runs: results.json's structure, the direction of every claim
of the paper the evaluation compares, log reuse, and the notebooks executed against the short results.

The runs are ``DURATION_SCALE`` of each scenario's length, but never shorter than the claim needs
(:func:`sims.evaluation.run_duration_s`): the fast squat keeps its 3 s (PD falls at about 2.4 s), the
stepping run its first push plus 1 s. What the claims look like at full length is in
``out/evaluation/results.md`` (``make evaluate``): a claim that holds here but not over the full run
(measured: the quadruped's feedforward share on rough terrain, and PD+FF walking every terrain: over 20 s
it trips and falls on the obstacle field or the rock board, which one decided by rounding-level changes)
is recorded there as not reproduced; this test checks only what the short runs measure.
To keep the test short it leaves out the scenarios no experiment module needs of its own: the two
rough-terrain quadruped scenarios (their structure is the flat one's) and the standing biped (the
contact-force study has the squats' and knee sparing's logs whose feet stay put). Every experiment
module (:data:`sims.evaluation.EXPERIMENTS`) is exercised.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sims.evaluation import EXPERIMENTS, MASS_SCALES, NOTEBOOKS, evaluate, execute_notebooks, main
from sims.evaluation.experiments import FigureInputs
from sims.scenarios import SCENARIOS

DURATION_SCALE = 0.1
SCENARIO_NAMES = [s for s in SCENARIOS if s not in ("quadruped_obstacles", "quadruped_rockboard", "biped_stand")]
JOINTS = ("hip", "knee", "ankle")
NOTEBOOK_DIR = Path(__file__).resolve().parents[3] / "notebooks"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaluation")
    res = evaluate(root / "out", root / "logs", DURATION_SCALE, scenarios=SCENARIO_NAMES, jobs=2)
    return root, res


def test_results_json_has_the_documented_keys(evaluation):
    """results.json (strict JSON, no NaN) holds, per experiment and controller, our values and the
    paper's under the README's keys, the replay numerics, the model-error study, the simulation speed
    of every log, and names figures that exist; results.md has a section per experiment."""
    root, res = evaluation
    out = root / "out"
    text = (out / "results.json").read_text()
    disk = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c} in results.json"))
    assert disk == json.loads(json.dumps(res))
    slow = disk["biped_squat_slow"]
    for c in ("pd", "pdff"):
        for j in JOINTS:
            assert isinstance(slow["rms_rad"][c][j], float) and slow["rms_rad"][c][j] > 0
            assert isinstance(slow["paper"]["rms_rad"][c][j], float)
            assert slow["ratio_to_paper"][c][j] == pytest.approx(slow["rms_rad"][c][j] / slow["paper"]["rms_rad"][c][j])
    assert disk["biped_squat_slow"]["paper"]["rms_rad"]["pdff"]["knee"] == 0.011
    fast = disk["biped_squat_fast"]
    assert set(fast["fall_time_s"]) == {"pd", "pdff"} and fast["paper"]["fall_time_s"]["pd"] == 1.0
    assert set(fast["paper"]["rms_rad"]["pdff"]) == set(JOINTS)
    ks = disk["biped_knee_sparing"]
    assert set(ks["torque_ratio_weighted_over_identity"]) == {"l_knee", "l_ankle", "r_hip", "r_knee"}
    assert ks["paper"]["torque_ratio_weighted_over_identity"]["l_knee"] == pytest.approx(1 / 3.0)
    st = disk["biped_stepping"]
    for key in ("pushes", "pushes_survived", "contact_switches", "base_xy_rms_m", "fall_time_s"):
        assert set(st[key]) == {"pd", "pdff"}, key
    flat = disk["quadruped"]["quadruped_flat"]
    for c in ("pd", "pdff"):
        assert set(flat[c]) >= {"distance_m", "fell", "fall_time_s", "rms_rad", "ff_share", "contact_switches",
                                "realtime_factor"}
        assert flat[c]["realtime_factor"] > 0
    for stem in disk["logs"]:
        r = disk["replay"][stem]
        assert set(r["contact_force_error_rms_N"]) == {"pred", "est", "momentum", "eq17-diff", "eq17-smooth", "eq6",
                                                       "feasible"}
        assert disk["speed"][stem]["realtime_factor"] > 0
    me = disk["model_error"]
    assert me["mass_scales"] == sorted([*MASS_SCALES, 1.0])
    assert set(me["rms_rad"]) == {f"{s:g}" for s in me["mass_scales"]}
    assert me["ff_error_rms_Nm"]["1"] == 0.0 and all(me["ff_error_rms_Nm"][f"{s:g}"] > 0 for s in MASS_SCALES)
    for exp in ("biped_squat_slow", "biped_squat_fast", "biped_knee_sparing", "biped_stepping", "quadruped",
                "contact_forces", "continuity", "model_error", "feasibility", "estimators"):
        for name, claim in disk[exp]["claims"].items():
            assert set(claim) >= {"statement", "paper", "ours"} and isinstance(claim["ours"], bool), (exp, name)
    for name in disk["figures"].values():
        if name.endswith(".png"):
            assert (out / name).stat().st_size > 10_000, name
    md = (out / "results.md").read_text()
    for title in ("Slow squat", "Fast squat", "Knee-sparing", "Stepping", "Quadruped", "Contact forces",
                  "Continuity", "Model error", "Why it differs"):
        assert title in md, title
    for exp in EXPERIMENTS:  # every experiment module ran: its entry, its section, its figure
        assert exp.key in disk and "\n".join(exp.markdown(disk[exp.key], disk)) in md, exp.key
        assert exp.figures(disk[exp.key], FigureInputs(root / "logs", out, {})), exp.key


def test_every_claim_of_the_paper_points_the_same_way(evaluation):
    """Directions (the short runs): PD+FF tracks hip, knee and ankle better than PD on the slow squat;
    on the fast squat PD falls (before the 3 s run ends) and PD+FF does not; the knee-sparing weight
    lowers the left knee's RMS torque and raises the left ankle's, right hip's and right knee's; PD+FF
    survives every push the shortened stepping run schedules (the first); the quadruped's PD+FF torque
    is mostly feedforward on flat ground; and results.json's ``ours`` flags say the same."""
    _, res = evaluation
    slow = res["biped_squat_slow"]
    assert all(slow["rms_rad"]["pdff"][j] < slow["rms_rad"]["pd"][j] for j in JOINTS), slow["rms_rad"]
    assert slow["claims"]["pdff_tracks_better_than_pd"]["ours"]

    fast = res["biped_squat_fast"]
    assert fast["fell"]["pd"] and not fast["fell"]["pdff"], fast["fell"]
    assert fast["fall_time_s"]["pd"] < SCENARIOS["biped_squat_fast"].duration_s
    assert fast["claims"]["pd_falls_first"]["ours"] and fast["claims"]["pdff_survives"]["ours"]

    ratio = res["biped_knee_sparing"]["torque_ratio_weighted_over_identity"]
    assert ratio["l_knee"] < 1 and ratio["l_ankle"] > 1 and ratio["r_hip"] > 1 and ratio["r_knee"] > 1, ratio
    assert res["biped_knee_sparing"]["claims"]["weighted_knee_torque_lower"]["ours"]

    st = res["biped_stepping"]
    assert st["pushes_scheduled"] >= 1 and st["pushes_survived"]["pdff"] == st["pushes_scheduled"], st
    assert st["claims"]["pdff_survives_pushes"]["ours"]

    flat = res["quadruped"]["quadruped_flat"]
    assert flat["pdff"]["ff_share"] > 0.5 and not flat["pdff"]["fell"], flat

    me = res["model_error"]
    assert me["claims"]["pdff_with_model_error_beats_pd"]["ours"], me["rms_rad"]
    assert res["contact_forces"]["claims"]["feedforward_reproduced"]["ours"]
    for stem, r in res["replay"].items():
        assert r["tau_ff_max_error_Nm"] is None or r["tau_ff_max_error_Nm"] < 1e-9, stem
        assert all(v is None or math.isfinite(v) for v in r["contact_force_error_rms_N"].values()), stem


def test_current_logs_are_reused_and_changed_ones_recorded(evaluation, tmp_path):
    """A second evaluation with the same logs records nothing (every log current); a log whose
    fingerprint no longer matches (here: the manifest entry edited) is recorded again."""
    root, _ = evaluation
    logs = root / "logs"
    again = evaluate(tmp_path / "a", logs, DURATION_SCALE, scenarios=["biped_knee_sparing"], jobs=1, figures=False)
    assert again["meta"]["logs_recorded"] == 0 and again["meta"]["logs_reused"] == 2
    manifest = json.loads((logs / "evaluation.json").read_text())
    manifest["biped_knee_sparing_pdff"]["fingerprint"] = "stale"
    (logs / "evaluation.json").write_text(json.dumps(manifest))
    third = evaluate(tmp_path / "b", logs, DURATION_SCALE, scenarios=["biped_knee_sparing"], jobs=1, figures=False)
    assert third["meta"]["logs_recorded"] == 1 and third["speed"]["biped_knee_sparing_pdff"]["reused"] is False


def test_notebooks_execute_against_the_short_results(evaluation, tmp_path):
    """Every notebook (one per experiment) runs headless without error on the short logs and results;
    the committed notebooks carry no outputs."""
    import nbformat

    root, _ = evaluation
    committed = sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb"))
    assert committed == sorted(NOTEBOOKS)
    for p in NOTEBOOK_DIR.glob("*.ipynb"):
        nb = nbformat.read(p, as_version=4)
        assert all(not c.get("outputs") and c.get("execution_count") is None for c in nb.cells
                   if c.cell_type == "code"), p
    done = execute_notebooks(NOTEBOOK_DIR, tmp_path, root / "out", root / "logs")
    assert sorted(p.stem for p in done) == committed
    for p in done:
        nb = nbformat.read(p, as_version=4)
        outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"], p
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{p}: no figure"


def test_cli_notebooks_only_needs_results(tmp_path, capsys):
    """``python -m sims.evaluation --notebooks-only`` without results.json: exit code 2 and one line
    naming the missing file."""
    assert main(["--notebooks-only", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "results.json" in err and "make evaluate" in err and err.count("\n") == 1
