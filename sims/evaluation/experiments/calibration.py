"""Model calibration in closed loop (issue 16, not in the paper): identify the controller's model from a realistic
log, re-run the controller with it, measure what changed against the plant's true model.

1. **Record** ``biped_excitation`` (:data:`CALIBRATION_SCENARIO`: an identification's excitation trajectory, both feet
   down) with PD+FF on the realistic plant, seed 0: its controller's model carries the seed's per-body errors, the
   plant keeps the URDF (a planned run of the evaluation, reused when current).
2. **Identify** from that log alone (:func:`pipeline.identify.calibrate.calibrate`, :data:`IDENTIFY`), the prior being
   the model the log's controller used (the erroneous one), the truth the plant's URDF.
3. **Re-run** the slow squat (:data:`CLOSED_LOOP_SCENARIO`, PD+FF, realistic plant, seed 0: the same plant, sensor
   noise and variation as the plan's run) with the calibrated URDF as the controller's model (its gains are designed
   from it, as a robot's would be); the plan's run of the same seed is the *before*.
4. **Measure**, before and after: the feedforward error (eq 15 with the controller's model minus eq 15 with the
   plant's true model, both at the logged state, desired acceleration and contact set: the model's own share of the
   feedforward's error; RMS over joints and frames, N m), the tracking RMS per joint, falls; and of the
   identification: combinations identified, the held-out residual (prior, identified, and the truth's: the floor the
   sensors leave), the identified directions' largest distance to the truth in the identification's metric (``0.01``:
   1 % of a body's mass distribution) against the prior's.

:data:`IDENTIFY`'s choices, each measured on the realistic plant (README, "Model calibration"): the zero-phase
smoothing at 3 Hz (the base-state estimator's velocity error, differentiated, left the true model a 4.5-5 N m
held-out residual at 20 Hz; 3 Hz passes the 0.27-0.6 Hz excitation: 0.011 N m on the ideal plant); joints slower than
0.03 rad/s taken as in stiction (:func:`pipeline.identify.collect.locked_joint_rows`: the stuck joints' unknown
friction biased identified directions by 5-15 deviations); and a direction identified when its deviation is below
0.05 (on three seeds of this log every direction below it had its estimate within 2.2 deviations, at most 0.06, of
the truth).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..figures import new_figure
from ..plan import CALIBRATION_SCENARIO, Run
from .common import JOINTS, Experiment, FigureInputs, Measured, claims_md, fmt, rms_over_joints, select

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from pipeline.identify.run import IdentificationResult, IdentifyConfig

__all__ = ["CALIBRATION_CONTROLLER", "CALIBRATION_SCENARIO", "CLOSED_LOOP_SCENARIO", "EXPERIMENT", "closed_loop",
           "feedforward_error_Nm", "identify_config", "truth_errors"]

KEY = "calibration"
CLOSED_LOOP_SCENARIO = "biped_squat_slow"
CALIBRATION_CONTROLLER = "pdff"
SMOOTH_HZ = 3.0  # the identification's zero-phase smoothing cut-off (module docstring)
STICK_RADPS = 0.03  # joints slower than this: in stiction
IDENTIFIED_STD = 0.05  # a direction is identified below this deviation


def identify_config() -> IdentifyConfig:
    """The identification of the closed loop (module docstring)."""
    from pipeline.identify.run import IdentifyConfig
    from pipeline.replay import ReplayConfig

    return IdentifyConfig(acceleration="smooth", replay=ReplayConfig(force_cutoff_hz=SMOOTH_HZ),
                          stick_radps=STICK_RADPS, identified_std=IDENTIFIED_STD)


def feedforward_error_Nm(log: str | Path) -> float:
    """RMS over joints and frames of ``tau_eq15(controller's model) - tau_eq15(true model)`` at each frame's logged
    ``q``, ``v``, ``qdd_des`` and contact set (eq 15 with the log's weights; the controller's model is the one the
    log records, the true model the URDF's), N m."""
    from pipeline.dynamics.decomposition import inverse_dynamics
    from pipeline.replay import ReplayConfig
    from pipeline.replay.context import ReplayContext
    from pipeline.replay.sources import open_source
    from pipeline.replay.steps import contact_sets

    sq, n = 0.0, 0
    with open_source(log, ReplayConfig().robot) as src:
        ctx_c = ReplayContext.build(src.context, ReplayConfig(), False)
        ctx_t = ReplayContext.build(src.context, ReplayConfig(model_mass_scale=1.0), False)
        for b in src.batches(1024):
            assert b.qdd_des is not None
            sets = contact_sets(ctx_c, b).per_frame
            tau = []
            for ctx in (ctx_c, ctx_t):
                fd = ctx.model.batch_dynamics(b.q, b.v, sets)
                tau.append(inverse_dynamics(fd.M, fd.h, fd.J_c, b.qdd_des, ctx.weights).tau)
            d = tau[0] - tau[1]
            sq += float(np.sum(d**2))
            n += d.size
    return float(np.sqrt(sq / n)) if n else float("nan")


def truth_errors(res: IdentificationResult, true_xml: str, coulomb_Nm: Mapping[str, float | None],
                 viscous_Nms: Mapping[str, float | None]) -> dict[str, Any]:
    """The identified directions against the truth (the plant's URDF ``true_xml`` and friction), in the metric
    coordinates ``z``: the largest ``|u_i^T (z - z_true)|`` of the identification and of the prior over the identified
    directions, and the true model's held-out residual (N m RMS)."""
    from pipeline import RobotModel
    from pipeline.identify.accumulate import RowFactor
    from pipeline.identify.bodies import body_list

    true = RobotModel.from_urdf(true_xml)
    pi = np.concatenate([b.prior for b in body_list(true.model, true_xml)])
    x_true = pi
    if res.space.friction:
        x_true = np.concatenate([pi, [coulomb_Nm.get(j) or 0.0 for j in res.space.joints],
                                 [viscous_Nms.get(j) or 0.0 for j in res.space.joints]])
    z_true = np.linalg.lstsq(res.space.T, x_true - res.space.x0, rcond=None)[0]
    d = res.directions
    D = d.D[:, d.identified]
    test = RowFactor.merged([lr.test for lr in res.logs], res.space.T.shape[0] + 1)
    return {"identified_max_error": float(np.max(np.abs(D.T @ (res.solution.z - z_true)))) if D.size else None,
            "prior_max_error": float(np.max(np.abs(D.T @ z_true))) if D.size else None,
            "max_error_in_deviations": float(np.max(np.abs(D.T @ (res.solution.z - z_true)) / d.std[d.identified]))
            if D.size else None,
            "held_out_truth_Nm": test.rms(x_true)}


def _log_entry(log: Path) -> dict[str, Any]:
    from pipeline.replay import log_metrics

    m = log_metrics(log)
    return {"ff_error_rms_Nm": feedforward_error_Nm(log), "rms_rad": m["rms_tracking_rad"], "fell": m["fell"]}


def closed_loop(excitation_log: str, before_log: str, after_log: str, out_dir: str, duration_s: float | None = None,
                seed: int = 0) -> dict[str, Any]:
    """Steps 2-4 of the module docstring (a pool job: plain values in and out). Writes ``out_dir``'s
    ``biped_calibrated.urdf``, ``.md`` (the identification's report) and ``.json`` (its summary) and records the
    re-run to ``after_log``; ``duration_s``: the re-run's length (default the scenario's; the before log's must be
    the same); ``seed``: the re-run's (the before log's, and the excitation log's for the same model error)."""
    from pipeline import RobotModel, body_inertias, open_log
    from pipeline.identify.calibrate import calibrate

    from ...run import prepare, record
    from ...scenarios import SCENARIOS

    cpu0 = time.process_time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    urdf = out / "biped_calibrated.urdf"
    res, s = calibrate([excitation_log], identify_config(), urdf, report=urdf.with_suffix(".md"),
                       summary_path=urdf.with_suffix(".json"))
    with open_log(excitation_log) as lg:
        spec, plant = lg.header.robot_spec, lg.header.parameters["plant"]["resolved"]
    truth = truth_errors(res, spec.urdf_xml, plant["coulomb_friction_Nm"], plant["viscous_friction_Nms_per_rad"])
    bodies = body_inertias(RobotModel.from_urdf(urdf.read_text(encoding="utf-8"), spec.all_contacts).model)
    d = SCENARIOS[CLOSED_LOOP_SCENARIO].duration_s if duration_s is None else duration_s
    run = Run(CLOSED_LOOP_SCENARIO, CALIBRATION_CONTROLLER, d, profile="realistic", seed=seed)
    setup = prepare(run.scenario_value(), CALIBRATION_CONTROLLER, duration_s=d, controller_inertias=bodies)
    record(setup, after_log, overwrite=True)
    ident = s["identifiability"]
    return {"identify": {"identified": ident["identified"], "not_excited": ident["not_excited"],
                         "hidden_by_contact": ident["hidden_by_contact"], "structural": ident["structural"],
                         "frames": {k: res.logs[0].frames[k] for k in ("train", "test")},
                         "held_out_Nm": s["residual_Nm"]["test"],
                         "config": {"smooth_hz": SMOOTH_HZ, "stick_radps": STICK_RADPS,
                                    "identified_std": IDENTIFIED_STD}, **truth},
            "before": _log_entry(Path(before_log)), "after": _log_entry(Path(after_log)),
            "cpu_s": time.process_time() - cpu0}


# ----------------------------------------------------------------------------------------------- results
def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    c = m.extra.get(KEY)
    if not c:
        return None
    b, a = c["before"], c["after"]
    entry = {"calibration_scenario": CALIBRATION_SCENARIO, "scenario": CLOSED_LOOP_SCENARIO,
             "controller": CALIBRATION_CONTROLLER, **c,
             "rms_paper_joints_rad": {k: select(c[k]["rms_rad"], JOINTS) for k in ("before", "after")},
             "rms_all_joints_rad": {k: rms_over_joints(c[k]["rms_rad"]) for k in ("before", "after")}}
    entry["claims"] = {
        "feedforward_error_reduced": {
            "statement": "the calibrated model's feedforward is closer to the true model's than the seeded model's",
            "paper": None, "ours": a["ff_error_rms_Nm"] < b["ff_error_rms_Nm"]},
        "tracking_improved": {
            "statement": "tracking (RMS over all joints) is better with the calibrated model", "paper": None,
            "ours": entry["rms_all_joints_rad"]["after"] < entry["rms_all_joints_rad"]["before"]},
        "no_fall": {"statement": "no fall with the calibrated model", "paper": None, "ours": not a["fell"]},
    }
    return entry


def markdown(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    i, b = e["identify"], e["before"]
    held = i["held_out_Nm"]
    worst = max(b["rms_rad"], key=lambda j: b["rms_rad"][j])
    L = ["## Model calibration in closed loop (issue 16, not in the paper)", "",
         f"Identified (`fbid identify`, smoothing {fmt(i['config']['smooth_hz'])} Hz, stiction below "
         f"{fmt(i['config']['stick_radps'])} rad/s, identified below a deviation of "
         f"{fmt(i['config']['identified_std'])}) from the realistic {e['calibration_scenario']} log (seed 0) with its "
         f"controller's seeded-error model as the prior; {e['scenario']} with {e['controller']} re-run on the same "
         "realistic plant and seed with the calibrated URDF as the controller's model. Feedforward error: eq 15 with "
         "the controller's model minus eq 15 with the plant's true model at the logged state, desired acceleration "
         "and contacts (RMS over joints and frames).", "",
         f"Identification: {i['identified']} combinations identified ({i['not_excited']} not excited, "
         f"{i['hidden_by_contact']} hidden by contact, {i['structural']} structural); held-out residual "
         f"{fmt(held['prior'])} -> {fmt(held['identified'])} N m (the true model: {fmt(i['held_out_truth_Nm'])}); "
         f"identified directions' largest error to the truth {fmt(i['identified_max_error'])} (the prior's "
         f"{fmt(i['prior_max_error'])}; {fmt(i['max_error_in_deviations'], '.2f')} deviations).", "",
         f"| controller model | feedforward error RMS (N m) | RMS hip / knee / ankle (rad) | RMS {worst} (rad) "
         "| RMS all joints (rad) | falls |", "|---|---|---|---|---|---|"]
    for name, k in (("seeded error (before)", "before"), ("calibrated (after)", "after")):
        x = e[k]
        L.append(f"| {name} | {fmt(x['ff_error_rms_Nm'])} | "
                 f"{' / '.join(fmt(e['rms_paper_joints_rad'][k][j]) for j in JOINTS)} | "
                 f"{fmt(x['rms_rad'][worst])} | {fmt(e['rms_all_joints_rad'][k])} | {fmt(x['fell'])} |")
    L.append("")
    L.append(f"Identification and re-run: {fmt(e['cpu_s'], '.1f')} CPU s.")
    return [*L, *claims_md(e["claims"]), ""]


def calibration_figure(e: Mapping[str, Any]) -> Figure:
    """Feedforward error and tracking RMS per joint, with the seeded-error and the calibrated controller model."""
    fig = new_figure(11, 4.5)
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 4]})
    names = ("before", "after")
    labels = ("seeded error", "calibrated")
    ax1.bar(labels, [e[k]["ff_error_rms_Nm"] for k in names], color=["tab:gray", "tab:blue"])
    ax1.set_ylabel("feedforward error RMS vs true model (N m)")
    joints = list(e["before"]["rms_rad"])
    x = np.arange(len(joints))
    for k, (name, label) in enumerate(zip(names, labels, strict=True)):
        ax2.bar(x + (k - 0.5) * 0.4, [e[name]["rms_rad"][j] for j in joints], 0.4, label=label)
    ax2.set_xticks(x, joints, rotation=60, fontsize=7)
    ax2.set_yscale("log")
    ax2.set_ylabel("RMS tracking error (rad)")
    ax2.legend(fontsize=8)
    fig.suptitle(f"{e['scenario']} ({e['controller']}, realistic plant): controller model seeded vs calibrated")
    return fig


def figures(e: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"calibration": calibration_figure(e)}


EXPERIMENT = Experiment(KEY, "Model calibration in closed loop", None, results, markdown, figures)
