"""Model error: the controller's link masses off by +-10% and +-20% (not in the paper).

The slow squat with PD+FF on the ideal plant (seed 0) whose controller model has its link masses x 0.8, 0.9, 1.1,
1.2 (the plant keeps the true ones): a uniform scale is a pure gain error of the feedforward (the realistic
profile's per-body errors are not: see the slow squat). Per mass scale: tracking, falls, the feedforward's share,
the feedback torque, the feedforward's error against the true model's eq-15 torque (the log replayed with
``model_mass_scale=1``), and how eq 17's force estimate degrades when the nominal log is replayed with
the wrong model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..figures import new_figure
from ..plan import MASS_SCALES, MODEL_ERROR_CONTROLLER, MODEL_ERROR_SCENARIO, Run, nominal_model_run
from .common import JOINTS, Experiment, FigureInputs, Measured, claims_md, fmt, select

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "model_error"]

KEY = "model_error"


def _rms_difference_Nm(table: Any, joints: Sequence[str], minuend: str, subtrahend: str) -> float:
    """RMS over joints and frames of ``tau_<minuend>_<j>_Nm - tau_<subtrahend>_<j>_Nm`` of a replay table
    (an empty name is the applied torque ``tau_<j>_Nm``)."""
    def col(kind: str, j: str) -> Any:
        return table[f"tau_{kind}_{j}_Nm" if kind else f"tau_{j}_Nm"]

    d = np.stack([col(minuend, j) - col(subtrahend, j) for j in joints], axis=1)
    return float(np.sqrt(np.mean(d**2)))


def _claims(me: Mapping[str, Any], pd_rms: Mapping[str, float] | None) -> dict[str, Any]:
    rms = me["rms_rad"]
    return {
        "pdff_with_model_error_beats_pd": {
            "statement": "with the controller's masses off by up to 20%, PD+FF still tracks every joint "
                         "better than PD only (no model)", "paper": None,
            "ours": pd_rms is not None and all(rms[f"{s:g}"][j] < pd_rms[j] for s in MASS_SCALES for j in JOINTS)},
        "error_grows_with_model_error": {
            "statement": "tracking is best with the true model (scale 1) and worse at +-20% than at +-10%",
            "paper": None,
            "ours": all(rms["1"][j] <= min(rms[f"{s:g}"][j] for s in MASS_SCALES) * 1.001 for j in JOINTS)
            and all(max(rms["0.8"][j], rms["1.2"][j]) >= max(rms["0.9"][j], rms["1.1"][j]) for j in JOINTS)},
        "no_falls": {"statement": "no fall at any model error", "paper": None, "ours": not any(me["fell"].values())},
    }


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    import pandas as pd

    if not any(k.startswith("wrong_model:") for k in m.extra):  # (m.extra also holds the calibration's)
        return None
    scales = sorted([*MASS_SCALES, 1.0])
    d = nominal_model_run(m.duration_scale).duration_s
    me: dict[str, Any] = {"scenario": MODEL_ERROR_SCENARIO, "controller": MODEL_ERROR_CONTROLLER,
                          "mass_scales": scales, "rms_rad": {}, "fell": {}, "ff_share": {},
                          "rms_tau_fb_Nm": {}, "ff_error_rms_Nm": {}, "replay_wrong_model": {}}
    for s in scales:
        run = Run(MODEL_ERROR_SCENARIO, MODEL_ERROR_CONTROLLER, d, s, profile="ideal", seed=0)
        mm = m.replays[run.stem]["metrics"]
        k = f"{s:g}"
        me["rms_rad"][k] = select(mm["rms_tracking_rad"], JOINTS)
        me["fell"][k] = mm["fell"]
        me["ff_share"][k] = mm["ff_share"]
        joints = list(mm["rms_torque_Nm"])
        me["rms_tau_fb_Nm"][k] = _rms_difference_Nm(pd.read_parquet(m.replay_dir / f"{run.stem}.parquet"), joints,
                                                    "", "ff")
        if s == 1.0:  # the controller's model is the true one: its own replay is the true model's
            me["ff_error_rms_Nm"][k] = _rms_difference_Nm(pd.read_parquet(m.replay_dir / f"{run.stem}.parquet"),
                                                          joints, "id", "ff")
            me["replay_wrong_model"][k] = {"contact_force_error_rms_N":
                                           res["replay"][run.stem]["contact_force_error_rms_N"]}
            continue
        me["ff_error_rms_Nm"][k] = _rms_difference_Nm(pd.read_parquet(m.replay_dir / f"{run.stem}_truemodel.parquet"),
                                                      joints, "id", "ff")
        me["replay_wrong_model"][k] = {
            "contact_force_error_rms_N": m.extra[f"wrong_model:{k}"]["summary"]["contact_force_error_rms_N"]}
    pd_rms = res.get("biped_squat_slow", {}).get("ideal", {}).get("rms_rad", {}).get("pd")
    me["pd_rms_rad"] = pd_rms
    me["claims"] = _claims(me, pd_rms)
    me["worst_rms_rad"] = max((me["rms_rad"][f"{s:g}"][j] for s in MASS_SCALES for j in JOINTS), default=None)
    return me


def markdown(me: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    L = ["## Model error: the controller's masses off by +-10% and +-20% (not in the paper)", "",
         f"{me['scenario']} with {me['controller']}; the plant keeps the true masses. Feedforward error: RMS over "
         "joints and frames of the logged feedforward minus the true model's eq-15 torque (a replay with "
         "`model_mass_scale=1`). Wrong-model replay: the nominal log replayed with the wrong model (how the replay's "
         "force estimate `est`, the momentum estimator, degrades).", "",
         "| mass scale | RMS hip / knee / ankle (rad) | falls | ff share | feedback RMS (N m) | feedforward error "
         "RMS (N m) | replay with this model: est / eq 6 force error (N) |", "|---|---|---|---|---|---|---|"]
    for s in me["mass_scales"]:
        k = f"{s:g}"
        w = me["replay_wrong_model"][k]["contact_force_error_rms_N"]
        L.append(f"| {k} | {' / '.join(fmt(me['rms_rad'][k][j]) for j in JOINTS)} | {fmt(me['fell'][k])} | "
                 f"{fmt(me['ff_share'][k], '.2f')} | {fmt(me['rms_tau_fb_Nm'][k])} | "
                 f"{fmt(me['ff_error_rms_Nm'][k])} | "
                 f"{fmt(w['est'])} / {fmt(w['eq6'])} |")
    if me.get("pd_rms_rad"):
        L.append(f"| PD only (no model) | {' / '.join(fmt(me['pd_rms_rad'][j]) for j in JOINTS)} | | | | | |")
    return [*L, *claims_md(me["claims"]), ""]


def model_error(scales: Sequence[float], rms_rad: Mapping[str, Sequence[float]], ff_error_Nm: Sequence[float],
                pd_rms_rad: Mapping[str, float] | None = None) -> Figure:
    """Tracking RMS and the feedforward's error against the true model's ID vs the controller's mass scale."""
    fig = new_figure(11, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    for j, vals in rms_rad.items():
        line = ax1.plot(scales, vals, "o-", label=f"PD+FF {j}")[0]
        if pd_rms_rad is not None and j in pd_rms_rad:
            ax1.axhline(pd_rms_rad[j], color=line.get_color(), ls=":", label=f"PD only {j}")
    ax1.set_yscale("log")
    ax1.set_xlabel("controller model mass / true mass")
    ax1.set_ylabel("RMS tracking error (rad)")
    ax1.legend(fontsize=7)
    ax2.plot(scales, ff_error_Nm, "o-")
    ax2.set_xlabel("controller model mass / true mass")
    ax2.set_ylabel("RMS |tau_ff - ID(true model)| (N m)")
    fig.suptitle("Slow squat, PD+FF with a wrong model: tracking and feedforward error")
    return fig


def figures(me: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    sc = me["mass_scales"]
    return {"model_error": model_error(sc, {j: [me["rms_rad"][f"{s:g}"][j] for s in sc] for j in JOINTS},
                                       [me["ff_error_rms_Nm"][f"{s:g}"] for s in sc], me.get("pd_rms_rad"))}


EXPERIMENT = Experiment(KEY, "Model error: the controller's masses off by +-10% and +-20%", None, results, markdown,
                        figures)
