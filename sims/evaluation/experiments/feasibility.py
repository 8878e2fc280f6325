"""Feasibility of every replayed log (issue 14's checks, not in the paper): frames whose forces or torques no robot
could produce. Per log from the replay summary: the controller's predicted forces (``pred``) and the replay's
estimate (``est``) against the unilateral, friction-cone and centre-of-pressure constraints, the applied torques
and the joint velocities against the URDF limits."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..figures import new_figure
from .common import Experiment, FigureInputs, Measured, claims_md, fmt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "experiment_note", "infeasible_logs"]

KEY = "feasibility"
CHECKS = ("unilateral", "cone", "cop")


def _counts(summary: Mapping[str, Any]) -> dict[str, Any] | None:
    feas = summary.get("feasibility")
    if not feas:
        return None
    est = summary.get("force_estimator")
    checks = feas["checks"]
    out: dict[str, Any] = {"frames": summary["frames"], "est": est, "mu": feas["mu"]}
    for src, name in (("pred", "pred"), (est, "est")):
        for c in CHECKS:
            out[f"{c}_{name}"] = (checks.get(f"{c}:{src}") or {}).get("frames_violated")
    for c in ("torque", "velocity"):
        out[c] = checks[c]["frames_violated"]
        out[f"{c}_worst_ratio"] = checks[c]["worst_ratio"]
        out[f"{c}_worst_joint"] = checks[c]["joint"]
    return out


def infeasible_logs(res: Mapping[str, Any], what: str = "torque") -> list[str]:
    """The logs of the results whose ``what`` check (``torque``, ``velocity``, ``unilateral_pred``, ...) fails."""
    return sorted(s for s, v in (res.get(KEY) or {}).get("per_log", {}).items() if v.get(what))


def experiment_note(r: Mapping[str, Any], entry: Mapping[str, Any]) -> list[str]:
    """A line under a paper experiment's section naming its logs whose torques exceed the limits or whose
    controller relied on pulling predicted forces (its claims rest on what the robot could not do there)."""
    per_log = (r.get(KEY) or {}).get("per_log", {})
    scenarios = {entry["scenario"]} if "scenario" in entry else {k for k in entry if isinstance(entry[k], Mapping)}
    notes = []
    for stem, info in (r.get("logs") or {}).items():
        v = per_log.get(stem)
        if v is None or info.get("scenario") not in scenarios or info.get("mass_scale", 1.0) != 1.0:
            continue
        parts = []
        if v["torque"]:
            parts.append(f"applied torques over the URDF limits in {v['torque']} of {v['frames']} frames "
                         f"({v['torque_worst_joint']} {v['torque_worst_ratio']:.2f}x its limit)")
        if v["unilateral_pred"]:
            parts.append(f"the controller's eq-17 forces pulling in {v['unilateral_pred']} frames")
        if parts:
            notes.append(f"{stem}: " + "; ".join(parts))
    if not notes:
        return []
    return ["**Feasibility:** results here relied on forces or torques the robot could not produce: "
            + " - ".join(notes) + " (see the feasibility section).", ""]


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    per_log = {run.stem: c for run in m.runs if run.mass_scale == 1.0
               and (c := _counts(m.replays[run.stem]["summary"])) is not None}
    if not per_log:
        return None
    torque_bad = sorted(s for s, v in per_log.items() if v["torque"])
    pulling = sorted(s for s, v in per_log.items() if v["unilateral_pred"])
    return {
        "per_log": per_log,
        "claims": {
            "torques_within_limits": {
                "statement": "every log's applied torques stay within the URDF effort limits", "paper": None,
                "ours": not torque_bad, "logs_over_limits": torque_bad},
            "predicted_forces_push": {
                "statement": "the controller never relies on a pulling contact force (eq 17 predicted normal force "
                             ">= 0)", "paper": None, "ours": not pulling, "logs_pulling": pulling},
        },
    }


def section(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    L = ["## Feasibility: forces and torques a robot could produce (not in the paper)", "",
         "Frames violating each check (`fbid replay`'s feasibility; force checks of the controller's prediction "
         "`pred` and of the replay's estimate `est`; exact Coulomb cone with the ground's mu; CoP inside each flat "
         "sole; applied torque and joint velocity against the URDF limits). A result from a log with violations "
         "relied on forces or torques the robot could not produce.", "",
         "| log | frames | pred pulling / cone / CoP | est pulling / cone / CoP | torque (worst / limit, joint) | "
         "velocity (worst / limit) |", "|---|---|---|---|---|---|"]
    for s, v in e["per_log"].items():
        pred = " / ".join(fmt(v[f"{c}_pred"], "d") for c in CHECKS)
        est = " / ".join(fmt(v[f"{c}_est"], "d") for c in CHECKS)
        L.append(f"| {s} | {v['frames']} | {pred} | {est} | {v['torque']} ({fmt(v['torque_worst_ratio'], '.2f')}, "
                 f"{v['torque_worst_joint']}) | {v['velocity']} ({fmt(v['velocity_worst_ratio'], '.2f')}) |")
    return [*L, *claims_md(e["claims"]), ""]


def feasibility_counts(per_log: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Per log, the share of frames violating each check (pred's and est's force checks, the limits)."""
    names = list(per_log)
    keys = [*(f"{c}_pred" for c in CHECKS), *(f"{c}_est" for c in CHECKS), "torque", "velocity"]
    fig = new_figure(max(8, 0.6 * len(names) + 3), 5)
    ax = fig.subplots()
    x = np.arange(len(names))
    width = 0.8 / len(keys)
    for k, key in enumerate(keys):
        share = [100.0 * (per_log[n][key] or 0) / max(per_log[n]["frames"], 1) for n in names]
        ax.bar(x + width * (k - len(keys) / 2 + 0.5), share, width, label=key)
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("frames violating (%)")
    ax.legend(fontsize=7, ncol=4)
    ax.set_title("Feasibility: frames whose forces or torques a robot could not produce")
    return fig


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"feasibility_counts": feasibility_counts(entry["per_log"])}


EXPERIMENT = Experiment(KEY, "Feasibility of forces and torques", None, results, section, figures)
