"""The report: ``results.json`` assembled from the experiments' entries, ``results.md`` from their sections,
and the figures saved as PNG.

results.json (stable keys, documented in the README): one entry per paper experiment
(:data:`~sims.evaluation.experiments.PAPER_EXPERIMENTS`, when its logs were run), ``replay`` (per log:
the replay summary's numbers), one entry per study (:data:`~sims.evaluation.experiments.STUDIES`),
``speed`` and ``logs`` (per log: how it was recorded), ``meta`` and ``figures``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .cache import clean_json, write_text
from .experiments import EXPERIMENTS, PAPER_EXPERIMENTS, STUDIES, FigureInputs, Measured
from .experiments.common import fmt
from .experiments.feasibility import experiment_note

__all__ = ["SCHEMA", "build_results", "results_markdown", "write_figures", "write_results"]

SCHEMA = 2  # results.json layout version (2: realistic keys, <exp>.ideal, seeds and distributions)


def _replay_table(m: Measured) -> dict[str, Any]:
    """Per log, the replay summary's numbers the studies read."""
    rep: dict[str, Any] = {}
    for run in m.runs:
        s = m.replays[run.stem]["summary"]
        rep[run.stem] = {
            "frames": s["frames"],
            "frames_per_s": s["replay"]["frames_per_s"],
            "tau_ff_max_error_Nm": s["tau_ff_max_error_Nm"],
            "contact_force_error_rms_N": s["contact_force_error_rms_N"],
            "force_estimator": s.get("force_estimator"),
            "jump_events": s["jump_events"],
            "max_jump_same_contacts": s["max_jump_same_contacts"],
            "underactuated_frames": s["underactuated_frames"],
            "max_cond_A": s["max_cond_A"],
            "tau_ff_limited": s.get("tau_ff_limited"),
            "checks": {k: v for k, v in (m.replays[run.stem].get("checks") or {}).items() if k != "ff_chatter_ratio"},
        }
    return rep


def realism_table() -> dict[str, Any]:
    """Per robot, the realistic profile's values (the preset, and per joint what they resolve to) and their
    sources (:mod:`sims.plant.realism`): what ``results.md`` lists beside the results."""
    import numpy as np

    import sims.robots
    from pipeline import RobotProfile

    from ..plant.realism import PRESETS, SOURCES

    out: dict[str, Any] = {}
    for robot, presets in PRESETS.items():
        prof = presets["realistic"]
        rp = RobotProfile.from_spec(sims.robots.load(robot))
        coulomb, viscous = prof.friction.per_joint(rp.effort_limit_Nm, rp.velocity_limit_radps)

        def rng(a: np.ndarray) -> list[float]:
            return [float(np.min(a)), float(np.max(a))]

        out[robot] = {"realistic": prof.to_json(), "sources": SOURCES[robot],
                      "resolved": {"effort_limit_Nm": rng(rp.effort_limit_Nm), "coulomb_friction_Nm": rng(coulomb),
                                   "viscous_friction_Nms_per_rad": rng(viscous),
                                   "encoder_resolution_rad": prof.sensors.resolution_rad}}
    return out


def build_results(m: Measured) -> dict[str, Any]:
    """results.json without ``meta`` and ``figures``: the experiments' entries, the replay table, the logs."""
    res: dict[str, Any] = {}
    for exp in PAPER_EXPERIMENTS:
        if (entry := exp.results(m, res)) is not None:
            res[exp.key] = entry
    res["replay"] = _replay_table(m)
    for exp in STUDIES:
        if (entry := exp.results(m, res)) is not None:
            res[exp.key] = entry
    res["speed"] = {stem: {"realtime_factor": info.get("realtime_factor"), "wall_s": info.get("wall_s"),
                           "cpu_s": info.get("cpu_s"), "simulated_s": info.get("simulated_s"),
                           "reused": info.get("reused")}
                    for stem, info in m.log_info.items()}
    res["logs"] = {run.stem: run.to_json() for run in m.runs}
    res["realism"] = realism_table()
    res["feasibility_runs"] = feasibility_table(res)  # per cell (results["feasibility"]: per log, the replay's checks)
    return res


def write_figures(r: Mapping[str, Any], inputs: FigureInputs) -> dict[str, str]:
    """Every experiment's figures as ``<out>/<name>.png`` (110 dpi): ``{name: file name}`` (and its notes)."""
    made: dict[str, str] = {}
    for exp in (e for e in EXPERIMENTS if e.key in r):
        for name, fig in exp.figures(r[exp.key], inputs).items():
            if isinstance(fig, str):
                made[name] = fig
                continue
            path = inputs.out / f"{name}.png"
            fig.savefig(path, dpi=110)
            made[name] = path.name
    return made


def _rates(rates: Mapping[str, float]) -> str:
    """``{robot: Hz}`` as prose: ``1000 Hz (biped), 2000 Hz (quadruped)``."""
    return ", ".join(f"{fmt(hz)} Hz ({robot})" for robot, hz in rates.items()) or "n/a"


def _speed_md(r: Mapping[str, Any]) -> list[str]:
    sp = r.get("speed", {})
    if not sp:
        return []
    meta = r.get("meta", {})
    rt = meta.get("realtime_factor", {})
    load = meta.get("load_average_1min", {})
    return ["## Simulation speed", "",
            "Simulated / wall-clock seconds while recording (DART at "
            f"{_rates(meta.get('sim_rates_hz', {}))} + control at {fmt(meta.get('control_rate_hz'))} Hz + MCAP): "
            f"{fmt(rt.get('min'), '.2f')} to {fmt(rt.get('max'), '.2f')}"
            f"x real time (CPU {fmt(meta.get('cpu_s_per_simulated_s'), '.2f')} s per simulated s) over "
            f"{rt.get('logs')} logs, {meta.get('jobs')} recording at a time on {meta.get('cpus')} CPUs "
            f"(1-minute load average {fmt(load.get('start'), '.1f')} at the start, "
            f"{fmt(load.get('end'), '.1f')} at the end: the speed is the machine's, "
            "not only ours; reused logs keep the speed measured when they were recorded).", ""]


def _realism_md(r: Mapping[str, Any]) -> list[str]:
    """The plant profiles' values and their sources (every number from ``results["realism"]``)."""
    L = ["## Plant profiles", "",
         "`realistic` (the headline) and `ideal` (the controller's model exactly: every effect off). A run's "
         "seed draws its sensor noise, its model error and its physical variation (initial posture; the "
         "stepping push's onset; the quadruped's terrain instance); the ideal profile's seeds vary the same "
         "physical variation.", ""]
    for robot, v in r.get("realism", {}).items():
        p, res, src = v["realistic"], v["resolved"], v["sources"]
        a, f, se, b, me = p["actuator"], p["friction"], p["sensors"], p["base"], p["model_error"]
        rows = [
            ("torque saturation", f"at the URDF effort limits ({fmt(res['effort_limit_Nm'][0])}-"
                                  f"{fmt(res['effort_limit_Nm'][1])} N m), clamps logged", src["actuator.saturate"]),
            ("actuator delay", f"{fmt(a['delay_s'])} s", src["actuator.delay_s"]),
            ("actuator bandwidth", f"{fmt(a['bandwidth_hz'])} Hz, first order", src["actuator.bandwidth_hz"]),
            ("joint friction", f"Coulomb {fmt(f['coulomb_fraction'])} x effort ({fmt(res['coulomb_friction_Nm'][0])}-"
                               f"{fmt(res['coulomb_friction_Nm'][1])} N m), viscous {fmt(f['viscous_fraction'])} x "
                               f"effort / velocity limit ({fmt(res['viscous_friction_Nms_per_rad'][0])}-"
                               f"{fmt(res['viscous_friction_Nms_per_rad'][1])} N m s/rad)", src["friction"]),
            ("joint sensors", f"{se['encoder_bits']}-bit encoders ({fmt(res['encoder_resolution_rad'])} rad), q noise "
                              f"{fmt(se['q_noise_rad'])} rad, v noise {fmt(se['v_noise_radps'])} rad/s, torque "
                              f"noise {fmt(se['torque_noise_fraction'])} x effort", src["sensors"]),
            ("base state", f"{b['source']}: position {fmt(b['position_std_m'])} m, orientation "
                           f"{fmt(b['orientation_std_rad'])} rad ({fmt(b['position_correlation_s'])} s), linear "
                           f"velocity {fmt(b['linear_velocity_std_mps'])} m/s "
                           f"({fmt(b['linear_velocity_correlation_s'])} s), angular velocity "
                           f"{fmt(b['angular_velocity_std_radps'])} rad/s", src["base"]),
            ("model error", f"per body mass +-{fmt(me['mass_fraction'])}, centre of mass +-{fmt(me['com_m'])} m, "
                            f"inertia +-{fmt(me['inertia_fraction'])} (relative)", src["model_error"]),
        ]
        L += [f"### {robot}", "", "| effect | value | source |", "|---|---|---|",
              *[f"| {name} | {val} | {why} |" for name, val, why in rows], ""]
    return L


def feasibility_table(r: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per scenario, plant and controller: the runs, and how many of them (with how many frames) asked for what a
    robot cannot do (``results["replay"]``'s checks, :mod:`~sims.evaluation.feasibility`); the frames where the
    controller left eq 15 to stay within its limits."""
    cells: dict[tuple[str, str, str], list[Any]] = {}
    for stem, run in r.get("logs", {}).items():
        rep = r["replay"].get(stem, {})
        if run.get("mass_scale") != 1.0 or not rep.get("checks"):
            continue
        cells.setdefault((run["scenario"], run["profile"], run["controller"]), []).append(rep)
    out = []
    for (scen, prof, ctrl), reps in sorted(cells.items()):
        row: dict[str, Any] = {"scenario": scen, "profile": prof, "controller": ctrl, "runs": len(reps)}
        for key in ("torque_over_limit_frames", "pulling_frames", "outside_cone_frames"):
            row[key] = {"runs": sum(1 for x in reps if x["checks"][key]), "frames": sum(x["checks"][key] for x in reps)}
        row["eq15_left_frames"] = sum((x.get("tau_ff_limited") or {}).get("frames") or 0 for x in reps)
        out.append(row)
    return out


def _feasibility_md(r: Mapping[str, Any]) -> list[str]:
    rows = r.get("feasibility_runs") or []
    if not rows:
        return []
    L = ["## Feasibility of what the runs asked for", "",
         "Per cell: runs, then runs (frames) with the applied torque beyond the URDF effort limit, with an eq-17 "
         "predicted normal force that pulls, with a predicted force outside the friction cone; and frames where "
         "the controller left eq 15 to stay within its limits (redistributed, or clamped where nothing "
         "else was feasible). A claim resting on runs with such frames relied on forces or torques a robot could "
         "not produce there: the cells say which. The centre of pressure is not checked here (per-foot moments "
         "are not in the replay table).", "",
         "| scenario | plant | controller | runs | torque over limit | pulling force | outside cone | eq 15 left "
         "(frames) |", "|---|---|---|---|---|---|---|---|"]
    for x in rows:
        cells = [f"{x[k]['runs']} ({x[k]['frames']})" for k in ("torque_over_limit_frames", "pulling_frames",
                                                                 "outside_cone_frames")]
        L.append(f"| {x['scenario']} | {x['profile']} | {x['controller']} | {x['runs']} | {' | '.join(cells)} | "
                 f"{x['eq15_left_frames']} |")
    return [*L, ""]


def _matrix_md(r: Mapping[str, Any]) -> list[str]:
    """How many seeds each cell ran and why (every number from ``results["meta"]``)."""
    meta = r.get("meta", {})
    mx = meta.get("matrix")
    if not mx:
        return []
    L = ["## Seeds per cell", "",
         f"Chaotic outcomes are distributions over seeds (median and range). The issue's aim is "
         f"{meta.get('seeds_aim')} seeds per cell; `make evaluate` must finish within "
         f"{fmt(meta.get('budget_wall_s'), '.0f')} s on {meta.get('budget_cpus')} cores, and the whole matrix costs "
         f"about {fmt(meta.get('cpu_s_per_simulated_s'), '.2f')} CPU s per simulated s to record (this run's "
         f"logs), so the realistic headline gets the seeds the budget allows and the ideal plant (the exact-model "
         f"upper bound, no noise or model error) one or two. This run: {meta.get('runs')} logs, "
         f"{fmt(meta.get('simulated_s'), '.0f')} simulated s; stepping sweep "
         f"{', '.join(fmt(m, '.0f') for m in mx['push_magnitudes_N'])} N in each of "
         f"{len(mx['push_directions'])} directions; quadruped runs of {fmt(mx['quadruped_s'], '.0f')} s. A fresh run "
         f"costs about {fmt(meta.get('fresh_cpu_s'), '.0f')} CPU s (recording "
         f"{fmt(meta.get('record_cpu_s_all_logs'), '.0f')}, the rest replays, analysis and figures; measured under "
         f"the load below, which inflates it): {fmt(meta.get('fresh_cpu_s_per_budget_cpu'), '.0f')} s on "
         f"{meta.get('budget_cpus')} cores at best.", "",
         "| scenario | realistic seeds | ideal seeds |", "|---|---|---|"]
    for scen, per in mx["seeds"].items():
        L.append(f"| {scen} | {per.get('realistic', 0)} | {per.get('ideal', 0)} |")
    return [*L, ""]


def results_markdown(r: Mapping[str, Any]) -> str:
    """The side-by-side tables of ``results.json`` as Markdown: a section per experiment, speed, figures."""
    meta = r.get("meta", {})
    L = ["# Evaluation: ours beside Mistry, Buchli & Schaal 2010", "",
         f"Generated by `python -m sims.evaluation` (duration scale {meta.get('duration_scale')}; "
         f"{meta.get('logs_recorded')} logs recorded, {meta.get('logs_reused')} reused; "
         f"{fmt(meta.get('wall_s'), '.0f')} s wall). Tracking errors are RMS over the run of the left leg's "
         "flexion joints (rad); torques are RMS applied torques (N m). Ratios are ours / paper.", ""]
    L += _realism_md(r)
    L += _matrix_md(r)
    for exp in (e for e in EXPERIMENTS if e.key in r):
        L += exp.markdown(r[exp.key], r)
        if exp in PAPER_EXPERIMENTS:
            L += experiment_note(r, r[exp.key])
    L += _feasibility_md(r)
    L += _speed_md(r)
    if r.get("figures"):
        L += ["## Figures", ""] + [f"- `{v}`" for v in r["figures"].values() if str(v).endswith(".png")] + [""]
    return "\n".join(L)


def write_results(out: Path, results: Mapping[str, Any]) -> dict[str, Any]:
    """``<out>/results.json`` (strict JSON: NaN and inf become null) and ``<out>/results.md``; the cleaned results."""
    clean = clean_json(results)
    write_text(out / "results.json", json.dumps(clean, indent=2, allow_nan=False))
    write_text(out / "results.md", results_markdown(clean))
    return clean
