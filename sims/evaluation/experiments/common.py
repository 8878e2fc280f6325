"""What every experiment module shares: the :class:`Experiment` record, what it reads (:class:`Measured`,
:class:`FigureInputs`), the aggregation over seeds and the helpers of its results entry and its results.md section.

An experiment module holds one experiment whole: the paper's numbers, the claims it checks, the
explanation of how ours differs, its results.json entry, its results.md section and its figure, and
ends with ``EXPERIMENT = Experiment(...)``.

Seeds and profiles. An entry's keys hold the headline profile (``realistic``) and ``entry["ideal"]`` the same keys
for the ideal plant; each value measured per seed is the **median over the seeds** (booleans: the fraction of
seeds for which it holds; a fall time: the median over the seeds that fell), and ``entry["distribution"]`` mirrors
those keys with ``{"median", "min", "max", "n"}`` (``{"fraction", "count", "n"}`` for booleans)
(:func:`aggregate`). Every number in results.md is formatted from the results (:func:`fmt`, :func:`factor`,
:func:`spread`), never typed.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...scenarios import SCENARIOS
from ..plan import PROFILES, Run

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["JOINTS", "Experiment", "FigureInputs", "Measured", "aggregate", "claim", "claims_md", "factor",
           "feasibility_line", "fmt",
           "pd_pdff_entry", "profile_entries", "ratio", "rms_over_joints", "seed_entry", "seeds_text", "select",
           "spread"]

JOINTS = {"hip": "l_hip_flex", "knee": "l_knee_flex", "ankle": "l_ankle_flex"}  # the paper's left-leg flexion


@dataclass(frozen=True)
class Measured:
    """Everything the evaluation measured: the runs, their replays and metrics, how they were recorded."""

    runs: Sequence[Run]
    replays: Mapping[str, Any]  # stem -> {"summary", "metrics": pipeline.replay.log_metrics, "checks": log_checks}
    extra: Mapping[str, Any]  # "true_model:<s>" / "wrong_model:<s>": model-error replays; "calibration": its job
    log_info: Mapping[str, Any]  # log stem -> manifest entry (speed, reused)
    replay_dir: Path  # <out>/replay: <stem>.json, <stem>.parquet
    duration_scale: float
    planned: Mapping[str, np.ndarray]  # log stem -> planned base x-y (F, 2) of a balance scenario's log

    def metrics(self, scenario: str, controller: str) -> dict[str, Any] | None:
        """The metrics of the headline run (realistic, seed 0) of ``scenario`` with ``controller``, if it was run."""
        for run in self.runs:
            if run.figure and run.scenario == scenario and run.controller == controller:
                return self.replays[run.stem]["metrics"]
        return None

    def seeds(self, scenario: str, profile: str, *, variant: str = "") -> list[int]:
        """The seeds of ``scenario`` run under ``profile`` (with the stepping sweep's ``variant``)."""
        return sorted({r.seed for r in self.runs if r.scenario == scenario and r.profile == profile
                       and r.mass_scale == 1.0 and r.seed is not None and r.variant == variant})

    def run_of(self, scenario: str, controller: str, profile: str, seed: int, variant: str = "") -> Run | None:
        for r in self.runs:
            if (r.scenario, r.controller, r.profile, r.seed, r.variant, r.mass_scale) == (
                    scenario, controller, profile, seed, variant, 1.0):
                return r
        return None

    def replay(self, run: Run) -> dict[str, Any]:
        return self.replays[run.stem]


@dataclass(frozen=True)
class FigureInputs:
    """Where an experiment's figure reads from: the logs, the output directory, the planned base x-y."""

    logs: Path
    out: Path
    planned: Mapping[str, np.ndarray]

    def log(self, scenario: str, controller: str) -> Path:
        """The headline log (realistic, seed 0) of ``scenario`` with ``controller``."""
        return self.logs / f"{scenario}_{controller}.mcap"


@dataclass(frozen=True)
class Experiment:
    """One experiment of the evaluation (a paper experiment or a study the paper did not make).

    - ``results(measured, results_so_far)``: its results.json entry, or None when its logs were not run;
    - ``markdown(entry, results)``: its results.md section;
    - ``figures(entry, inputs)``: its figures by name (a ``str`` value is a note stored as it is, such as
      the log a figure shows).

    The report calls ``markdown`` and ``figures`` only for an experiment whose entry is in the results.
    """

    key: str  # its results.json key
    title: str
    paper: Mapping[str, Any] | None  # the paper's numbers (Mistry, Buchli & Schaal 2010), None for a study
    results: Callable[[Measured, Mapping[str, Any]], dict[str, Any] | None]
    markdown: Callable[[Mapping[str, Any], Mapping[str, Any]], list[str]]
    figures: Callable[[Mapping[str, Any], FigureInputs], dict[str, Figure | str]]


def ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return a / b


def select(d: Mapping[str, float], names: Mapping[str, str]) -> dict[str, float]:
    """``{short: d[joint]}`` for the ``{short: joint}`` of ``names``."""
    return {short: d[j] for short, j in names.items()}


def rms_over_joints(rms_tracking_rad: Mapping[str, float]) -> float:
    """RMS over joints of per-joint RMS tracking errors (rad): the RMS over joints and frames."""
    return float(np.sqrt(np.mean(np.square(list(rms_tracking_rad.values())))))


# ------------------------------------------------------------------------------------ seeds
def _leaf(values: list[Any]) -> tuple[Any, Any]:
    """The aggregate of one leaf over seeds and its distribution (see the module docstring)."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        k = sum(present)
        return k / len(present), {"fraction": k / len(present), "count": k, "n": len(present)}
    nums = [float(v) for v in present if isinstance(v, int | float) and not isinstance(v, bool)]
    if nums and len(nums) == len(present):
        return statistics.median(nums), {"median": statistics.median(nums), "min": min(nums), "max": max(nums),
                                         "n": len(nums)}
    return (present[0] if present else None), None


def aggregate(per_seed: Sequence[Mapping[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(medians, distribution)`` of same-shaped nested dicts, one per seed (the module docstring's rules)."""
    keys: list[str] = []
    for d in per_seed:
        keys += [k for k in d if k not in keys]
    med: dict[str, Any] = {}
    dist: dict[str, Any] = {}
    for k in keys:
        vals = [d.get(k) for d in per_seed]
        if any(isinstance(v, Mapping) for v in vals):
            m, s = aggregate([v if isinstance(v, Mapping) else {} for v in vals])
            med[k] = m
            if s:
                dist[k] = s
        elif any(isinstance(v, list) for v in vals):
            med[k] = next(v for v in vals if v is not None)  # (lists: the same in every seed, e.g. names)
        else:
            med[k], s = _leaf(vals)
            if s is not None:
                dist[k] = s
    return med, dist


def seed_entry(m: Measured, scen: str, profile: str, seed: int, variant: str = "") -> dict[str, Any] | None:
    """The fields every scenario's entry has, per controller, for one seed (None if a controller was not run)."""
    sc = SCENARIOS[scen]
    runs = {c: m.run_of(scen, c, profile, seed, variant) for c in sc.controllers}
    if not all(runs.values()):
        return None
    mm = {c: m.replay(r)["metrics"] for c, r in runs.items() if r is not None}
    checks = {c: m.replay(r).get("checks") for c, r in runs.items() if r is not None}
    return {
        "duration_s": {c: v["duration_s"] for c, v in mm.items()},
        "fell": {c: v["fell"] for c, v in mm.items()},
        "fall_time_s": {c: v["fall_time_s"] for c, v in mm.items()},
        "rms_rad": {c: select(v["rms_tracking_rad"], JOINTS) for c, v in mm.items() if sc.robot == "biped"},
        "ff_share": {c: v["ff_share"] for c, v in mm.items()},
        "contact_switches": {c: v["events"].get("contact_switch", 0) for c, v in mm.items()},
        "torque_clamp_episodes": {c: v["events"].get("torque_clamp_start", 0) for c, v in mm.items()},
        "id_limited_episodes": {c: v["events"].get("id_limited_start", 0) for c, v in mm.items()},
        "feasibility": {c: _feasibility(ch) for c, ch in checks.items() if ch is not None},
    }


def _feasibility(ch: Mapping[str, Any]) -> dict[str, Any]:
    """A run's feasibility counts (:func:`~sims.evaluation.feasibility.log_checks`) and whether it was feasible."""
    keys = ("torque_over_limit_frames", "pulling_frames", "outside_cone_frames")
    out: dict[str, Any] = {k: ch[k] for k in keys}
    out["feasible"] = all(ch[k] == 0 for k in keys)
    return out


def profile_entries(m: Measured, scen: str, per_seed: Callable[[str, int], dict[str, Any] | None]
                    ) -> dict[str, dict[str, Any]]:
    """Per profile that was run, the aggregated entry of ``per_seed(profile, seed)`` over its seeds, with its
    ``seeds`` and ``distribution`` (see the module docstring)."""
    out = {}
    for profile in PROFILES:
        seeds = m.seeds(scen, profile)
        entries = [(s, e) for s in seeds if (e := per_seed(profile, s)) is not None]
        if not entries:
            continue
        med, dist = aggregate([e for _, e in entries])
        out[profile] = {"profile": profile, "seeds": [s for s, _ in entries], **med, "distribution": dist}
    return out


def pd_pdff_entry(m: Measured, scen: str, paper: Mapping[str, Any],
                  extend: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any] | None:
    """The realistic entry with ``ideal`` beside it and the paper's numbers, when PD and PD+FF were run.
    ``extend(per_seed_entry)`` adds an experiment's own per-seed fields (ratios, ...) before the aggregation."""
    def one(profile: str, seed: int) -> dict[str, Any] | None:
        e = seed_entry(m, scen, profile, seed)
        if e is not None and extend is not None:
            extend(e)
        return e

    per = profile_entries(m, scen, one)
    if "realistic" not in per:
        return None
    e = {"scenario": scen, "controllers": list(SCENARIOS[scen].controllers),
         "planned_duration_s": SCENARIOS[scen].duration_s, **per["realistic"]}
    if "ideal" in per:
        e["ideal"] = per["ideal"]
    e["paper"] = paper
    return e


def claim(statement: str, paper: Any, holds: Mapping[str, Any] | None, **extra: Any) -> dict[str, Any]:
    """A claim checked on every seed, from the distribution of its per-seed boolean (``{"count", "n"}``, see
    :func:`aggregate`): ``ours`` is True when it holds on all of them; ``seeds_holding`` of ``seeds`` counts."""
    k, n = (holds["count"], holds["n"]) if holds else (0, 0)
    return {"statement": statement, "paper": paper, "ours": n > 0 and k == n, "seeds_holding": k, "seeds": n,
            **extra}


# ------------------------------------------------------------------------------------ results.md
def fmt(x: Any, spec: str = ".3g") -> str:
    """A number for results.md: ``n/a`` for None, yes/no for booleans."""
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int):
        return format(x, spec)
    return str(x)


def spread(dist: Mapping[str, Any] | None, spec: str = ".3g") -> str:
    """``median (min-max)`` of a distribution entry, or the fraction ``k/n``; just the median for one seed."""
    if not dist:
        return "n/a"
    if "fraction" in dist:
        return f"{dist['count']}/{dist['n']}"
    if dist["n"] == 1 or dist["min"] == dist["max"]:
        return fmt(dist["median"], spec)
    return f"{fmt(dist['median'], spec)} ({fmt(dist['min'], spec)}-{fmt(dist['max'], spec)})"


def seeds_text(seeds: Sequence[Any]) -> str:
    """``"3 seeds"`` / ``"1 seed"``: how many seeds an entry aggregates."""
    return f"{len(seeds)} seed{'' if len(seeds) == 1 else 's'}"


def factor(r: float | None) -> str:
    """A ratio as ``3.0x lower`` / ``1.9x higher``."""
    if r is None:
        return "n/a"
    return f"{1 / r:.1f}x lower" if r < 1 else f"{r:.1f}x higher"


def _count_feasible(d: Any) -> tuple[int, int]:
    """(feasible runs, runs) summed over a nested distribution of per-run ``feasible`` booleans."""
    if isinstance(d, Mapping) and "fraction" in d:
        return int(d["count"]), int(d["n"])
    k = n = 0
    for v in (d.values() if isinstance(d, Mapping) else ()):
        a, b = _count_feasible(v)
        k, n = k + a, n + b
    return k, n


def feasibility_line(per_controller: Mapping[str, Any] | None) -> list[str]:
    """The sentence saying on how many of a section's runs each controller asked only for what a robot can do
    (``{controller: distribution of its runs' feasible flags}``); a claim resting on the others relied on a torque
    beyond a limit or an eq-17 force the ground cannot give (the feasibility table says which)."""
    if not per_controller:
        return []
    parts = []
    for c, d in per_controller.items():
        k, n = _count_feasible(d)
        parts.append(f"{c} {k}/{n}")
    return ["", "Runs within the robot's limits (no torque beyond its limit, no pulling or out-of-cone eq-17 force): "
            + ", ".join(parts) + "; claims resting on the other runs relied on forces or torques a robot could not "
            "produce there (see the feasibility table)."]


def claims_md(claims: Mapping[str, Any]) -> list[str]:
    """The claims table of a section: statement, the paper's answer, ours (and on how many seeds it holds)."""
    lines = ["", "| claim | paper | ours |", "|---|---|---|"]
    for c in claims.values():
        paper = "-" if c.get("paper") is None else fmt(c["paper"])
        seeds = f" ({c['seeds_holding']}/{c['seeds']} seeds)" if c.get("seeds", 0) > 1 else ""
        lines.append(f"| {c['statement']} | {paper} | **{fmt(c['ours'])}**{seeds} |")
    return lines
