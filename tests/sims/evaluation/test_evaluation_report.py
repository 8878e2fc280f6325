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
import re
from pathlib import Path

import pytest

from pipeline.io.reader import open_log
from sims.evaluation import EXPERIMENTS, MASS_SCALES, NOTEBOOKS, evaluate, execute_notebooks, main
from sims.evaluation.experiments import FigureInputs
from sims.evaluation.experiments.common import aggregate
from sims.evaluation.plan import Matrix
from sims.scenarios import SCENARIOS

DURATION_SCALE = 0.1
SCENARIO_NAMES = [s for s in SCENARIOS if s not in ("quadruped_obstacles", "quadruped_rockboard", "biped_stand")]
JOINTS = ("hip", "knee", "ankle")
NOTEBOOK_DIR = Path(__file__).resolve().parents[3] / "notebooks"
# the smallest matrix that exercises every experiment under both profiles: one seed each; the stepping sweep's
# no-push control and one push (its runs last to a second after the push, whatever the duration scale)
TEST_MATRIX = Matrix(seeds={"biped_squat_slow": {"realistic": 1, "ideal": 1},
                            "biped_squat_fast": {"realistic": 1, "ideal": 1},
                            "biped_knee_sparing": {"realistic": 1, "ideal": 1},
                            "biped_stepping": {"realistic": 1},
                            "biped_excitation": {"realistic": 1},
                            "quadruped_flat": {"realistic": 1, "ideal": 1}},
                     push_magnitudes_N=(0.0, 100.0), push_directions=(-1,), quadruped_s=2.0, figure_push=(100.0, -1))
# numbers results.md may show that are labels, not measurements: equation, figure and section numbers, the paper
LABELS = re.compile(r"\b(?:eqs?|Figs?\.|Section|issue)[ -]?[\d\-]+|Mistry, Buchli & Schaal \d{4}|\(\d{4}\)")
# a number: not inside a name (s0, push-y150), possibly a ratio's "3.0x" or a sentence's last word
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?=x(?!\w)|[^\w.]|\.(?!\d)|$)")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaluation")
    res = evaluate(root / "out", root / "logs", DURATION_SCALE, scenarios=SCENARIO_NAMES, matrix=TEST_MATRIX, jobs=2)
    return root, res


def test_results_json_has_the_documented_keys(evaluation):
    """results.json (strict JSON, no NaN) holds, per experiment, the realistic profile's values under the README's
    keys (medians over seeds, their distributions, the seeds), the ideal profile's under ``<exp>.ideal`` with the
    same keys, and the paper's."""
    root, res = evaluation
    out = root / "out"
    text = (out / "results.json").read_text()
    disk = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c} in results.json"))
    assert disk == json.loads(json.dumps(res))
    slow = disk["biped_squat_slow"]
    for entry in (slow, slow["ideal"]):
        assert entry["seeds"] == [0]
        for c in ("pd", "pdff"):
            for j in JOINTS:
                assert isinstance(entry["rms_rad"][c][j], float) and entry["rms_rad"][c][j] > 0
                assert entry["distribution"]["rms_rad"][c][j]["median"] == entry["rms_rad"][c][j]
                assert entry["ratio_to_paper"][c][j] == pytest.approx(entry["rms_rad"][c][j]
                                                                      / slow["paper"]["rms_rad"][c][j])
        assert set(entry["ratio_pd_over_pdff"]) == set(JOINTS) and set(entry["ratio_within_2x_of_paper"]) == set(JOINTS)
    assert slow["profile"] == "realistic" and slow["ideal"]["profile"] == "ideal"
    assert disk["biped_squat_slow"]["paper"]["rms_rad"]["pdff"]["knee"] == 0.011
    assert set(slow["friction_offset_rad"]) == set(JOINTS)
    fast = disk["biped_squat_fast"]
    assert set(fast["fall_time_s"]) == {"pd", "pdff"} and fast["paper"]["fall_time_s"]["pd"] == 1.0
    assert fast["distribution"]["fell"]["pd"]["n"] == 1
    ks = disk["biped_knee_sparing"]
    for key in ("torque_ratio_weighted_over_identity", "ff_ratio_weighted_over_identity"):
        assert set(ks[key]) == {"l_knee", "l_ankle", "r_hip", "r_knee"} and set(ks["ideal"][key]) == set(ks[key])
    assert ks["paper"]["torque_ratio_weighted_over_identity"]["l_knee"] == pytest.approx(1 / 3.0)
    st = disk["biped_stepping"]
    assert st["push_magnitudes_N"] == [100.0] and st["seeds"] == [0] and "ideal" not in st
    assert set(st["survived"]) == {"pd", "pdff"} and set(st["survived"]["pdff"]) == {"none", "-y"}
    assert set(st["base_xy_rms_m"]) == {"pd", "pdff"}
    flat = disk["quadruped"]["quadruped_flat"]
    for c in ("pd", "pdff"):
        assert set(flat[c]) >= {"distance_m", "fell", "fall_time_s", "rms_rad", "ff_share", "ff_chatter_ratio",
                                "contact_switches", "realtime_factor"}
        assert flat[c]["realtime_factor"] > 0
    assert "quadruped_flat" in disk["quadruped"]["ideal"]
    # each robot's plant rate, as its logs' headers have it (the quadruped's plant steps at 2 kHz)
    rates = {}
    for path in (root / "logs").rglob("*.mcap"):
        with open_log(path) as log:
            rates[log.header.robot_spec.name] = 1e9 / log.header.sim_dt_ns
    assert disk["meta"]["sim_rates_hz"] == rates == {"biped": 1000.0, "quadruped": 2000.0}


def test_logs_replays_studies_and_report_have_the_documented_keys(evaluation):
    """Per log its replay numerics and feasibility checks and its simulation speed; the plant profiles with their
    sources; the model-error study (its feedforward error measured at every scale, the true one included); every
    claim's fields; figures that exist; and a results.md section per experiment (its own markdown)."""
    root, _ = evaluation
    out = root / "out"
    disk = json.loads((out / "results.json").read_text())
    for stem in disk["logs"]:
        r = disk["replay"][stem]
        assert set(r["contact_force_error_rms_N"]) == {"pred", "est", "momentum", "eq17-diff", "eq17-smooth", "eq6",
                                                       "feasible"}
        assert set(r["checks"]) >= {"torque_over_limit_frames", "pulling_frames", "outside_cone_frames"}
        assert disk["speed"][stem]["realtime_factor"] > 0 and disk["speed"][stem]["cpu_s"] > 0
    for robot in ("biped", "quadruped"):
        assert disk["realism"][robot]["realistic"]["name"] == "realistic" and disk["realism"][robot]["sources"]
    me = disk["model_error"]
    assert me["mass_scales"] == sorted([*MASS_SCALES, 1.0])
    assert set(me["rms_rad"]) == {f"{s:g}" for s in me["mass_scales"]}
    assert me["ff_error_rms_Nm"]["1"] < 1e-9 and all(me["ff_error_rms_Nm"][f"{s:g}"] > 1e-3 for s in MASS_SCALES)
    for exp in ("biped_squat_slow", "biped_squat_fast", "biped_knee_sparing", "biped_stepping", "quadruped",
                "contact_forces", "continuity", "model_error", "feasibility", "estimators", "calibration"):
        for name, claim in disk[exp]["claims"].items():
            assert set(claim) >= {"statement", "paper", "ours"} and isinstance(claim["ours"], bool), (exp, name)
    for name in disk["figures"].values():
        if name.endswith(".png"):
            assert (out / name).stat().st_size > 10_000, name
    md = (out / "results.md").read_text()
    for title in ("Plant profiles", "Slow squat", "Fast squat", "Knee-sparing", "Stepping", "Quadruped",
                  "Contact forces", "Continuity", "Model error", "Why it differs", "Feasibility"):
        assert title in md, title
    for exp in EXPERIMENTS:  # every experiment module ran: its entry, its section, its figure
        assert exp.key in disk and "\n".join(exp.markdown(disk[exp.key], disk)) in md, exp.key
        assert exp.figures(disk[exp.key], FigureInputs(root / "logs", out, {})), exp.key


def _allowed_numbers(results: object) -> tuple[set[str], list[str]]:
    """Every way results.md may show a number of results.json: each numeric leaf in the formats the report uses
    (``fmt``, ``spread``: .3g, .2g, .2f, .1f, .0f, +.2f, g; ``factor``: 1/x with .1f), each list's length (seed
    counts);
    and every string leaf (claim statements, sources: shown verbatim)."""
    nums: set[str] = set()
    strings: list[str] = []

    def walk(x: object) -> None:
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            nums.add(str(len(x)))
            for v in x:
                walk(v)
        elif isinstance(x, bool):
            return
        elif isinstance(x, int | float):
            for spec in (".3g", ".2g", ".2f", ".1f", ".0f", "+.2f", "g"):
                nums.add(format(x, spec))
            if x:
                nums.add(format(1 / x, ".1f"))
        elif isinstance(x, str):
            strings.append(x)

    walk(results)
    return nums, sorted(strings, key=len, reverse=True)


def test_every_number_in_the_report_comes_from_the_results(evaluation):
    """Each number in results.md (its prose and tables; headings and equation, figure and section labels aside) is
    a value of results.json as the report formats it, a count of its lists, or part of a text results.json holds
    (a claim's statement, a source): nothing is typed into the prose."""
    root, _ = evaluation
    md = (root / "out" / "results.md").read_text()
    nums, strings = _allowed_numbers(json.loads((root / "out" / "results.json").read_text()))
    body = "\n".join(line for line in md.splitlines() if not line.startswith("#"))
    for text in strings:
        if len(text) > 12:
            body = body.replace(text, " ")
    body = LABELS.sub(" ", body)
    # (a sign may be the text's: "+-0.2", "ours - paper")
    tokens = {m.group() for m in NUMBER.finditer(body)}
    stray = sorted(t for t in tokens if t not in nums and t.lstrip("+-") not in nums)
    assert not stray, f"numbers in results.md that results.json does not hold: {stray}"


def test_every_claim_of_the_paper_points_the_same_way(evaluation):
    """Directions (the short runs, realistic plant): PD+FF tracks hip, knee and ankle better than PD on the slow
    squat; on the fast squat PD falls (before the 3 s run ends) and PD+FF does not; the knee-sparing weight lowers
    the left knee's feedforward and applied torque and raises the left ankle's, right hip's and right knee's; PD+FF
    steps without a push; the quadruped's PD+FF torque is mostly feedforward on flat ground on the ideal plant;
    and results.json's ``ours`` flags say the same."""
    _, res = evaluation
    slow = res["biped_squat_slow"]
    assert all(slow["rms_rad"]["pdff"][j] < slow["rms_rad"]["pd"][j] for j in JOINTS), slow["rms_rad"]
    assert slow["claims"]["pdff_tracks_better_than_pd"]["ours"]
    assert slow["ideal"]["claims"]["pdff_tracks_better_than_pd"]["ours"]

    fast = res["biped_squat_fast"]
    assert fast["fell"]["pd"] == 1.0 and fast["fell"]["pdff"] == 0.0, fast["fell"]
    assert fast["fall_time_s"]["pd"] < SCENARIOS["biped_squat_fast"].duration_s
    assert fast["claims"]["pd_falls_first"]["ours"] and fast["claims"]["pdff_survives"]["ours"]

    ks = res["biped_knee_sparing"]
    for key in ("torque_ratio_weighted_over_identity", "ff_ratio_weighted_over_identity"):
        r = ks[key]
        assert r["l_knee"] < 1 and r["l_ankle"] > 1 and r["r_hip"] > 1 and r["r_knee"] > 1, (key, r)
    assert ks["claims"]["weighted_knee_torque_lower"]["ours"] and ks["claims"]["weighted_knee_ff_lower"]["ours"]

    st = res["biped_stepping"]
    assert st["survived"]["pdff"]["none"]["0"] == 1.0 and st["claims"]["pdff_steps_without_push"]["ours"]

    flat = res["quadruped"]["ideal"]["quadruped_flat"]
    assert flat["pdff"]["ff_share"] > 0.5 and flat["pdff"]["fell"] == 0.0, flat

    me = res["model_error"]
    assert me["claims"]["pdff_with_model_error_beats_pd"]["ours"], me["rms_rad"]
    for stem, r in res["replay"].items():  # eq 15 reproduced wherever the controller used it
        assert r["tau_ff_max_error_Nm"] is None or r["tau_ff_max_error_Nm"] < 1e-9, stem
        assert all(v is None or math.isfinite(v) for v in r["contact_force_error_rms_N"].values()), stem


def test_seeds_are_aggregated_as_medians_ranges_and_fractions():
    """Per-seed entries become medians (numbers), fractions of seeds (booleans), medians over the seeds that have a
    value (a fall time), with their distributions; lists are kept."""
    per = [{"x": {"a": 1.0}, "fell": True, "t": 2.0, "names": ["p"]},
           {"x": {"a": 3.0}, "fell": False, "t": None, "names": ["p"]},
           {"x": {"a": 2.0}, "fell": True, "t": 4.0, "names": ["p"]}]
    med, dist = aggregate(per)
    assert med == {"x": {"a": 2.0}, "fell": pytest.approx(2 / 3), "t": 3.0, "names": ["p"]}
    assert dist["x"]["a"] == {"median": 2.0, "min": 1.0, "max": 3.0, "n": 3}
    assert dist["fell"] == {"fraction": pytest.approx(2 / 3), "count": 2, "n": 3}
    assert dist["t"]["n"] == 2


def test_current_logs_are_reused_and_changed_ones_recorded(evaluation, tmp_path):
    """A second evaluation with the same logs records nothing (every log current); a log whose
    fingerprint no longer matches (here: the manifest entry edited) is recorded again."""
    root, _ = evaluation
    logs = root / "logs"
    again = evaluate(tmp_path / "a", logs, DURATION_SCALE, scenarios=["biped_knee_sparing"], matrix=TEST_MATRIX,
                     jobs=1, figures=False)
    assert again["meta"]["logs_recorded"] == 0 and again["meta"]["logs_reused"] == 4
    manifest = json.loads((logs / "evaluation.json").read_text())
    manifest["biped_knee_sparing_pdff"]["fingerprint"] = "stale"
    (logs / "evaluation.json").write_text(json.dumps(manifest))
    third = evaluate(tmp_path / "b", logs, DURATION_SCALE, scenarios=["biped_knee_sparing"], matrix=TEST_MATRIX,
                     jobs=1, figures=False)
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
