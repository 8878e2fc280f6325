"""Stepping with pushes under eq 19-20 balance (Mistry et al. 2010, Section IV-D, Fig. 9).

``biped_stepping``: a stepping pattern every 3 s (double, right, double, left) with a 2 Hz squat. Paper: the robot
with the inverse dynamics survives the pushes while stepping (PD only is not reported).

Ours is a sweep: one lateral push of 150 ms per run, of each magnitude of the plan's matrix, toward +y (the robot's
left) and -y, at an onset the seed draws uniformly over one stepping period (every phase of the pattern); 0 N is
the no-push control of the same seed and length. A push is survived when no fall follows within
:data:`~sims.evaluation.plan.PUSH_SURVIVAL_S` of its end; a fall before the push starts counts as not survived
(``fell_before_push``). Both controllers get the balance task (the fair ablation of the feedforward): eq 19-20 gives
the accelerations ``qdd_d`` that PD+FF realises through the inverse dynamics, and both controllers' PD tracks the
plan corrected by the same task at the position level (``Scenario.balance_reference``), so the feedforward is the
only difference between them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import sims.robots
from pipeline import open_log

from ...control.motions import sample_index
from ...scenarios import CONTROL_DT_NS, SCENARIOS, SEEDED_VARIATION, Scenario
from ..figures import COLOR, LABEL, fall_time, mark_fall, new_figure, read_run
from ..plan import PROFILES, PUSH_DURATION_S, PUSH_FIRST_S, PUSH_ONSET_WINDOW_S, PUSH_SURVIVAL_S, Run
from .common import (
    JOINTS,
    Experiment,
    FigureInputs,
    Measured,
    aggregate,
    claim,
    claims_md,
    feasibility_line,
    fmt,
    seeds_text,
    spread,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "PAPER", "planned_base_xy", "push_outcome", "pushes_survived", "scheduled_pushes",
           "stepping_base_xy"]

KEY = "biped_stepping"
PAPER: dict[str, Any] = {
    "pushes_survived_all": {"pd": None, "pdff": True},  # PD only is not reported for stepping
}
DIRECTION = {-1: "-y", 1: "+y", 0: "none"}


def scheduled_pushes(sc: Scenario, run_s: float) -> int:
    """Pushes the scenario schedules within a run of ``run_s`` (whether or not the robot is still up)."""
    return 0 if sc.pushes is None else sc.pushes.scheduled(run_s)


def pushes_survived(events: list[tuple[float, str, dict[str, Any]]]) -> tuple[int, int]:
    """(pushes met, pushes survived) from a log's events ``(t_s, kind, detail)``: a push is survived
    when it ended and no fall follows within :data:`PUSH_SURVIVAL_S` of its end."""
    fall = next((t for t, k, _ in events if k == "fall"), None)
    ends = [t for t, k, _ in events if k == "push_end"]
    starts = [t for t, k, _ in events if k == "push_start"]
    survived = sum(1 for t1 in ends[:len(starts)] if fall is None or fall > t1 + PUSH_SURVIVAL_S)
    return len(starts), survived


def push_outcome(run: Run, fall_time_s: float | None) -> dict[str, Any]:
    """One sweep run's outcome: its push's onset (s), survived, fell before the push (the 0 N control: survived
    when it does not fall within the same window)."""
    assert run.seed is not None
    from dataclasses import replace

    onset = PUSH_FIRST_S + replace(SEEDED_VARIATION, push_onset_s=PUSH_ONSET_WINDOW_S).push_delay_s(run.seed)
    end = onset + PUSH_DURATION_S
    before = fall_time_s is not None and fall_time_s < onset
    return {"onset_s": onset, "fell_before_push": before,
            "survived": fall_time_s is None or (not before and fall_time_s > end + PUSH_SURVIVAL_S)}


def planned_base_xy(log: str | Path) -> tuple[np.ndarray | None, np.ndarray]:
    """The motion's planned base x-y (F, 2) at every frame of ``log`` (rebuilt from its scenario; None if
    the motion plans no base) and the log's q (F, nq)."""
    with open_log(log) as reader:
        h = reader.header
        c = reader.read_control()
    sc = SCENARIOS[h.scenario].for_controller(h.controller)
    spec = sims.robots.load(sc.robot)
    dt = CONTROL_DT_NS * 1e-9
    plan = sc.motion.base_xy(spec, spec.model(), dt, sc.duration_s, float(h.parameters["run_duration_s"]))
    if plan is None:
        return None, c.q
    return np.array([plan[sample_index(t, dt, len(plan))][0] for t in c.t_ns * 1e-9]), c.q


def _base_xy_rms(log: str | Path, planned: np.ndarray | None) -> float | None:
    """RMS distance (m) of the base x-y from the motion's planned base x-y (None if the motion plans none)."""
    if planned is None:
        return None
    with open_log(log) as reader:
        q = reader.read_control().q
    return float(np.sqrt(np.mean(np.sum((q[:, :2] - planned) ** 2, axis=1))))


def _sweep(m: Measured, profile: str) -> dict[str, Any] | None:
    """The sweep under one profile: per seed, per controller and sweep point, the outcome; aggregated."""
    runs = [r for r in m.runs if r.scenario == KEY and r.profile == profile and r.push_N is not None]
    if not runs:
        return None
    seeds = sorted({r.seed for r in runs if r.seed is not None})
    per_seed = []
    for seed in seeds:
        e: dict[str, Any] = {"survived": {}, "fell_before_push": {}, "base_xy_rms_m": {}, "rms_rad": {},
                             "feasible": {}, "id_limited_episodes": {}, "torque_clamp_episodes": {}}
        for r in (r for r in runs if r.seed == seed):
            mm = m.replay(r)["metrics"]
            out = push_outcome(r, mm["fall_time_s"])
            d, mag = DIRECTION[r.push_dir], f"{r.push_N:g}"
            for key in ("survived", "fell_before_push"):
                e[key].setdefault(r.controller, {}).setdefault(d, {})[mag] = out[key]
            ch = m.replay(r).get("checks")
            if ch is not None:
                e["feasible"].setdefault(r.controller, {}).setdefault(d, {})[mag] = all(
                    ch[k] == 0 for k in ("torque_over_limit_frames", "pulling_frames", "outside_cone_frames"))
            e["id_limited_episodes"].setdefault(r.controller, {}).setdefault(d, {})[mag] = \
                mm["events"].get("id_limited_start", 0)
            e["torque_clamp_episodes"].setdefault(r.controller, {}).setdefault(d, {})[mag] = \
                mm["events"].get("torque_clamp_start", 0)
            if r.push_N == 0:
                e["base_xy_rms_m"][r.controller] = _base_xy_rms(mm["log"], m.planned.get(r.stem))
                e["rms_rad"][r.controller] = {j: mm["rms_tracking_rad"][jj] for j, jj in JOINTS.items()}
        per_seed.append(e)
    med, dist = aggregate(per_seed)
    mags = sorted({r.push_N for r in runs if r.push_N})
    out = {"profile": profile, "seeds": seeds, **med, "distribution": dist}
    out["max_push_survived_all_seeds_N"] = {
        c: {d: max([0.0, *(x for x in mags if dist["survived"][c][d][f"{x:g}"]["count"] == len(seeds))])
            for d in ("-y", "+y") if d in dist["survived"][c]} for c in dist["survived"]}
    out["claims"] = _claims(out, mags)
    return out


def _claims(e: Mapping[str, Any], mags: list[float]) -> dict[str, Any]:
    sv = e["distribution"]["survived"]
    cells = [(d, f"{x:g}") for d in ("-y", "+y") for x in mags if "pd" in sv and d in sv.get("pdff", {})]
    holding = sum(sv["pdff"][d][k]["count"] >= sv["pd"][d][k]["count"] for d, k in cells)
    return {
        "pdff_steps_without_push": claim("PD+FF steps without falling when not pushed (0 N control)", True,
                                         sv.get("pdff", {}).get("none", {}).get("0")),
        "pdff_at_least_as_robust": {
            "statement": "PD+FF survives on at least as many seeds as PD at every push magnitude and direction (the "
                         "feedforward ablation)", "paper": None, "ours": bool(cells) and holding == len(cells),
            "cells_holding": holding, "cells": len(cells)},
    }


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    per = {p: s for p in PROFILES if (s := _sweep(m, p)) is not None}
    if "realistic" not in per:
        return None
    mags = sorted({r.push_N for r in m.runs if r.scenario == KEY and r.push_N})
    e = {"scenario": KEY, "controllers": list(SCENARIOS[KEY].controllers), "push_magnitudes_N": mags,
         "push_duration_s": PUSH_DURATION_S, "push_onset_window_s": [PUSH_FIRST_S, PUSH_FIRST_S + PUSH_ONSET_WINDOW_S],
         "push_survival_s": PUSH_SURVIVAL_S, **per["realistic"]}
    if "ideal" in per:
        e["ideal"] = per["ideal"]
    e["paper"] = PAPER
    return e


def _survival_table(e: Mapping[str, Any], label: str, magnitudes_N: list[float]) -> list[str]:
    sv = e["distribution"]["survived"]
    mags = [f"{x:g}" for x in magnitudes_N]
    L = [f"| {label} | 0 N | " + " | ".join(f"{d} {x} N" for d in ("-y", "+y") for x in mags) + " |",
         "|---|---|" + "---|" * (2 * len(mags))]
    for c in sv:
        cells = [spread(sv[c].get("none", {}).get("0"))]
        cells += [spread(sv[c].get(d, {}).get(x)) for d in ("-y", "+y") for x in mags]
        L.append(f"| {LABEL.get(c, c)} | " + " | ".join(cells) + " |")
    return L


def _why(e: Mapping[str, Any]) -> str:
    text = ("The paper reports the robot with the inverse dynamics surviving its pushes while stepping, at one "
            "magnitude and not PD only. Ours sweeps the magnitude and both directions over seeds.")
    for c, label in (("pdff", "PD+FF"), ("pd", "PD only")):
        mx = e["max_push_survived_all_seeds_N"].get(c)
        if mx:
            text += (f" {label} survives every seed up to {fmt(mx.get('-y'), '.0f')} N toward -y and "
                     f"{fmt(mx.get('+y'), '.0f')} N toward +y.")
    if "ideal" in e:
        mx = e["ideal"]["max_push_survived_all_seeds_N"].get("pdff", {})
        text += (f" On the ideal plant PD+FF holds {fmt(mx.get('-y'), '.0f')} N / {fmt(mx.get('+y'), '.0f')} N on "
                 "every seed.")
    text += (" A lateral push is held by the ankle strategy only while the capture point stays inside the support: "
             "toward the swing foot in single support the margin is a few cm, so the phase the seed draws decides "
             "and survival falls with the magnitude; the direction matters because the pattern is not symmetric "
             "at a given instant.")
    return text


def markdown(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    L = ["## Stepping with pushes, eq 19-20 (Fig. 9)", "",
         f"One push of {fmt(e['push_duration_s'])} s per run, onset drawn per seed in "
         f"{fmt(e['push_onset_window_s'][0])}-{fmt(e['push_onset_window_s'][1])} s (one stepping period); survived: "
         f"no fall within {fmt(e['push_survival_s'])} s of its end. Seeds survived / seeds, realistic plant "
         f"({seeds_text(e['seeds'])}):", "", *_survival_table(e, "realistic", e["push_magnitudes_N"])]
    if "ideal" in e:
        L += ["", f"Ideal plant ({seeds_text(e['ideal']['seeds'])}):", "",
              *_survival_table(e["ideal"], "ideal", e["push_magnitudes_N"])]
    d = e["distribution"]
    L += ["", "| no push (0 N control) | base x-y RMS vs plan (m) | hip / knee / ankle RMS (rad) |", "|---|---|---|"]
    for c in d.get("base_xy_rms_m", {}):
        L.append(f"| {LABEL.get(c, c)} | {spread(d['base_xy_rms_m'][c])} | "
                 f"{' / '.join(spread(d['rms_rad'][c][j]) for j in JOINTS)} |")
    return [*L, *claims_md(e["claims"]), *feasibility_line(d.get("feasible")), "", "Why it differs: " + _why(e), ""]


def stepping_base_xy(runs: Mapping[str, str | Path], planned: Mapping[str, np.ndarray]) -> Figure:
    """Fig. 9: base x and y, measured vs planned (``planned[ctrl]``: (F, 2) at the log's frames); pushes
    shaded, contact switches as thin lines, falls as thick ones."""
    data = {c: read_run(p) for c, p in runs.items()}
    fig = new_figure(11, 6)
    axes = fig.subplots(2, len(data), sharex=True, squeeze=False)
    for col, (ctrl, r) in enumerate(data.items()):
        starts = [t for t, kind, _ in r["events"] if kind == "push_start"]
        ends = [t for t, kind, _ in r["events"] if kind == "push_end"]
        fall = fall_time(r)
        for row, ax_name in enumerate("xy"):
            ax = axes[row, col]
            if ctrl in planned:
                ax.plot(r["t_s"], planned[ctrl][:, row], "k--", lw=1, label="planned")
            ax.plot(r["t_s"], r["q"][:, row], color=COLOR.get(ctrl), lw=1.2, label="measured")
            for a, b in zip(starts, [*ends, r["t_s"][-1]], strict=False):
                ax.axvspan(a, b, color="orange", alpha=0.4)
            for t, kind, _ in r["events"]:
                if kind == "contact_switch":
                    ax.axvline(t, color="grey", lw=0.5)
            mark_fall(ax, fall)
            ax.set_ylabel(f"base {ax_name} (m)")
            ax.set_title(f"{LABEL.get(ctrl, ctrl)}: base {ax_name}" + (f", falls at {fall:.2f} s" if fall else ""),
                         fontsize=9)
            if row == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Stepping with eq 19-20 balance, realistic plant, seed 0: base x-y (cf. paper Fig. 9); push shaded")
    return fig


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    ctrls = [c for c in SCENARIOS[KEY].controllers if inputs.log(KEY, c).exists()]
    planned = {c: inputs.planned[f"{KEY}_{c}"] for c in ctrls if f"{KEY}_{c}" in inputs.planned}
    return {"fig9_stepping_base_xy": stepping_base_xy({c: inputs.log(KEY, c) for c in ctrls}, planned)}


EXPERIMENT = Experiment(KEY, "Stepping with pushes, eq 19-20 (Fig. 9)", PAPER, results, markdown, figures)
