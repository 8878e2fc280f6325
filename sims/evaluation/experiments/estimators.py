"""The contact-force estimators under noise (not in the paper): ``fbid compare-estimators`` on the evaluation logs.

The first seconds of the headline slow-squat (steady double support) and stepping (contact switches, a push, slips)
logs with PD+FF (realistic plant, seed 0: ``<scenario>_pdff.mcap``), replayed with seeded Gaussian noise on the
joint velocities (and, at the last level, on positions and torques too): per estimator the per-foot RMS force error
against the simulator's truth (median and range over seeds) and its time per frame. Written as
``estimators.{md,parquet,png}`` beside results.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import pandas as pd

from pipeline.replay.compare import DEFAULT_LEVELS, aggregate, compare_estimators, figure, markdown, write_comparison
from pipeline.replay.config import ReplayConfig

from .common import Experiment, FigureInputs, Measured, claims_md

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT"]

KEY = "estimators"
LOGS = (("biped_squat_slow", "pdff"), ("biped_stepping", "pdff"))
SEGMENT_S = 6.0  # of each log: enough for two squat cycles and a push, small in wall time
SEEDS = 2
BOUND_N = 10.0  # the momentum estimate at sigma_v = 5e-3 rad/s on the squat (tests/pipeline/replay asserts < 5 N)


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    # the headline log of each (realistic, seed 0: the one the README's command names), not every seed and sweep point
    logs = [m.replays[run.stem]["summary"]["log"] for run in m.runs
            if run.figure and (run.scenario, run.controller) in LOGS]
    if not logs:
        return None
    rows = compare_estimators(logs, DEFAULT_LEVELS, SEEDS, max_frames=int(SEGMENT_S * 500))
    write_comparison(rows, m.replay_dir.parent)
    agg = aggregate(rows)
    table = {log: {est: {lv: part[(part["estimator"] == est) & (part["noise"] == lv)]["rms_N"].iloc[0]
                         for lv in dict.fromkeys(part["noise"])} for est in dict.fromkeys(part["estimator"])}
             for log, part in agg.groupby("log", sort=False)}
    us = {est: float(part["us_per_frame"].median()) for est, part in agg.groupby("estimator", sort=False)}
    squat = next((v for k, v in table.items() if k.startswith("biped_squat_slow")), None)
    claims: dict[str, Any] = {}
    if squat is not None:
        mom, diff = squat["momentum"]["v=0.005"], squat["eq17-diff"]["v=0.005"]
        claims["momentum_10x_better_than_forward_difference"] = {
            "statement": f"at sigma_v = 5e-3 rad/s on the slow squat the momentum estimate is within {BOUND_N:g} N "
                         "(per-foot RMS) and at least 10x better than eq 17 with the forward difference",
            "paper": None, "ours": bool(mom < BOUND_N and 10 * mom <= diff), "momentum_N": mom,
            "eq17_diff_N": diff}
    return {"rms_N": table, "us_per_frame": us, "segment_s": SEGMENT_S, "seeds": SEEDS, "claims": claims,
            "force_cutoff_hz": ReplayConfig().force_cutoff_hz,
            "aggregate": agg.to_dict("records"), "files": ["estimators.md", "estimators.parquet", "estimators.png"]}


def section(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    agg = pd.DataFrame(e["aggregate"])
    return ["## Contact forces under noise: the estimators side by side (not in the paper)", "",
            f"`fbid compare-estimators` on the first {e['segment_s']:g} s of each log, {e['seeds']} seeds per noisy "
            "level: seeded Gaussian noise on every joint velocity (v, rad/s), at the last level also on the joint "
            "positions (q, rad) and torques (tau, N m); the base state exact. Per-foot RMS error against the "
            "simulator's truth (N), median (range over seeds).", "", markdown(agg),
            f"`momentum` and `eq17-smooth` share the {e['force_cutoff_hz']:g} Hz window: velocity noise reaches both "
            "alike, torque noise only "
            "eq17-smooth (momentum integrates the torque). eq 6 needs no acceleration and ignores velocity noise, but "
            "assumes rigid, non-slipping contacts (stepping) and amplifies torque noise.",
            *claims_md(e["claims"]), ""]


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"estimators_noise": figure(pd.DataFrame(entry["aggregate"]))}


EXPERIMENT = Experiment(KEY, "Contact-force estimators under noise", None, results, section, figures)
