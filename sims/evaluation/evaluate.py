"""``make evaluate``: record (or reuse), replay, compare with the paper, write the report.

1. **Record** every run of :func:`~sims.evaluation.plan.plan_runs` to ``<logs>/<stem>.mcap``, or reuse
   it when it is current (:mod:`~sims.evaluation.cache`), longest first on ``jobs`` processes.
2. **Replay** every log with :func:`pipeline.replay.run_replay` (summary JSON and Parquet table under
   ``<out>/replay/``) and read its experiment metrics with :func:`pipeline.replay.log_metrics`; the
   model-error logs are also replayed with the true model (``model_mass_scale=1``: how wrong the
   feedforward was), and the nominal slow-squat log with the wrong ones (how the eq-17 force estimate
   degrades); the planned base x-y of every balance scenario's log is rebuilt; the closed-loop calibration
   identifies the controller's model from the excitation log and re-runs the slow squat with it
   (:mod:`~sims.evaluation.experiments.calibration`).
3. **Write** ``<out>/results.json``, ``<out>/results.md`` and the PNG figures (:mod:`~sims.evaluation.report`,
   one section per :mod:`experiment <sims.evaluation.experiments>`).
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..scenarios import CONTROL_DT_NS, SCENARIOS, PlannedSource
from .cache import Manifest
from .experiments import FigureInputs, Measured
from .experiments.calibration import CALIBRATION_CONTROLLER, CLOSED_LOOP_SCENARIO
from .plan import (
    AIM_FACTOR,
    BUDGET_CPUS,
    BUDGET_WALL_S,
    CALIBRATION_SCENARIO,
    FULL,
    MASS_SCALES,
    MODEL_ERROR_SCENARIO,
    PUSH_SURVIVAL_S,
    QUICK,
    SEEDS_AIM,
    Matrix,
    Run,
    nominal_model_run,
    plan_runs,
)
from .pool import calibration_job, planned_job, pool, record_job, replay_job
from .report import SCHEMA, build_results, write_figures, write_results

__all__ = ["evaluate"]

Say = Callable[[str], None]


def _speed_summary(log_info: Mapping[str, Any]) -> dict[str, Any]:
    """The recordings' speed: real-time factors' range and the CPU seconds per simulated second (all logs)."""
    rts = [v["realtime_factor"] for v in log_info.values() if v.get("realtime_factor")]
    cpu = sum(v.get("cpu_s") or 0.0 for v in log_info.values())
    sim = sum(v.get("simulated_s") or 0.0 for v in log_info.values() if v.get("cpu_s"))
    return {"realtime_factor": {"min": min(rts, default=None), "max": max(rts, default=None), "logs": len(rts)},
            "cpu_s_per_simulated_s": cpu / sim if sim else None}


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and its reaped children (the pool's workers, once it closed)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _cost(log_info: Mapping[str, Any], cpu_s: float) -> dict[str, float]:
    """What this evaluation cost (``cpu_s``: reused logs cost nothing here) and what a fresh one would: every log's
    recording CPU (a reused log's as measured when it was recorded) plus this run's replays, analysis and figures,
    and that CPU spread over the budget's cores (a lower bound of the fresh wall time there)."""
    record_all = sum(v.get("cpu_s") or 0.0 for v in log_info.values())
    record_now = sum(v.get("cpu_s") or 0.0 for v in log_info.values() if not v.get("reused"))
    fresh = record_all + cpu_s - record_now
    return {"cpu_s": cpu_s, "record_cpu_s_all_logs": record_all, "fresh_cpu_s": fresh,
            "fresh_cpu_s_per_budget_cpu": fresh / BUDGET_CPUS}


def _load() -> float | None:
    """The 1-minute load average (the simulation speed depends on what else the machine runs)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def _record_groups(todo: Sequence[Run], jobs: int) -> list[list[Run]]:
    """The runs to record as jobs. The runs of a planned motion (:class:`~sims.scenarios.PlannedSource`: the
    stepping sweep, the crawl on every terrain) share its plan in a process, a shorter run taking the first part of
    a longer one: they are dealt round robin, longest first, into ``jobs`` groups, each planning once. Every other
    run is a job of its own. The longest jobs first, so that the pool's workers finish together."""
    planned: dict[Any, list[Run]] = {}
    groups: list[list[Run]] = []
    for run in todo:
        motion = SCENARIOS[run.scenario].motion
        if isinstance(motion, PlannedSource):
            planned.setdefault(motion, []).append(run)
        else:
            groups.append([run])
    for runs in planned.values():
        runs = sorted(runs, key=lambda r: -r.duration_s)
        groups += [g for g in (runs[k::jobs] for k in range(jobs)) if g]
    return sorted(groups, key=lambda g: -sum(r.duration_s for r in g))


def _record(workers: ProcessPoolExecutor, runs: Sequence[Run], logs: Path, say: Say,
            jobs: int) -> tuple[dict[str, dict[str, Any]], int]:
    """Record the runs whose logs are not current; per log how it was recorded, and how many were."""
    manifest = Manifest(logs)
    log_info: dict[str, dict[str, Any]] = {}
    todo: list[Run] = []
    for run in runs:
        entry = manifest.current(run, logs / f"{run.stem}.mcap")
        if entry is not None:
            log_info[run.stem] = {**entry, "reused": True}
        else:
            todo.append(run)
    say(f"recording {len(todo)} of {len(runs)} logs ({len(runs) - len(todo)} current, reused) with {jobs} jobs")
    futures = [(group, workers.submit(record_job, group, [str(logs / f"{r.stem}.mcap") for r in group]))
               for group in _record_groups(todo, jobs)]
    for group, fut in futures:
        for run, r in zip(group, fut.result(), strict=True):
            log_info[run.stem] = {**manifest.store(run, r), "reused": False}
            say(f"  {run.stem}: {r['simulated_s']:.1f} s simulated at {r['realtime_factor']:.1f}x real time"
                + (f", fell at {r['fall_time_s']:.2f} s" if r["fell"] else ""))
    return log_info, len(todo)


def _calibration_run(runs: Sequence[Run]) -> tuple[Run, Run] | None:
    """The closed-loop calibration's excitation run and its *before* run (realistic, seed 0, PD+FF), if both are
    in the plan."""
    def find(scenario: str) -> Run | None:
        return next((r for r in runs if r.scenario == scenario and r.controller == CALIBRATION_CONTROLLER
                     and r.profile == "realistic" and r.seed == 0 and r.mass_scale == 1.0 and r.push_N is None), None)

    excitation, before = find(CALIBRATION_SCENARIO), find(CLOSED_LOOP_SCENARIO)
    return None if excitation is None or before is None else (excitation, before)


def _replay(workers: ProcessPoolExecutor, runs: Sequence[Run], logs: Path, rep_dir: Path,
            duration_scale: float) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray]]:
    """Replay every log with the feasibility checks (the study runs in full: jumps and table kept; the model-error
    study's extra replays); rebuild the planned base x-y of the balance scenario's study and no-push runs."""
    def log(stem: str) -> str:
        return str(logs / f"{stem}.mcap")

    extra: dict[str, Future] = {}
    calib = _calibration_run(runs)
    if calib is not None:  # the longest job (identify, then a recording): first, so that the replays overlap it
        excitation, before = calib
        out = rep_dir.parent / "calibration"
        extra["calibration"] = workers.submit(calibration_job, log(excitation.stem), log(before.stem),
                                              str(out / f"{before.stem}_calibrated.mcap"), str(out),
                                              before.duration_s)
    jobs: dict[str, Future] = {
        run.stem: workers.submit(replay_job, log(run.stem), str(rep_dir / f"{run.stem}.json"),
                                 str(rep_dir / f"{run.stem}.parquet") if run.study else None, None, run.study)
        for run in sorted(runs, key=lambda r: -r.duration_s)}
    if any(r.scenario == MODEL_ERROR_SCENARIO and r.mass_scale != 1.0 for r in runs):
        nominal = nominal_model_run(duration_scale)
        for s in MASS_SCALES:
            wrong = replace(nominal, mass_scale=s)
            # the wrong-model log replayed with the true model: how far its feedforward was off
            extra[f"true_model:{s:g}"] = workers.submit(
                replay_job, log(wrong.stem), str(rep_dir / f"{wrong.stem}_truemodel.json"),
                str(rep_dir / f"{wrong.stem}_truemodel.parquet"), 1.0, False, False)
            # the nominal log replayed with a wrong model: how the eq-17 force estimate degrades
            extra[f"wrong_model:{s:g}"] = workers.submit(
                replay_job, log(nominal.stem), str(rep_dir / f"{nominal.stem}_replaymass{s:g}.json"), None, s,
                False, False)
    plans = {run.stem: workers.submit(planned_job, log(run.stem), str(rep_dir / f"{run.stem}.planned_base_xy.npy"))
             for run in runs if SCENARIOS[run.scenario].balance is not None and (run.study or run.push_N == 0)}
    replays = {stem: f.result() for stem, f in jobs.items()}
    planned = {stem: np.load(p) for stem, f in plans.items() if (p := f.result()) is not None}
    return replays, {k: f.result() for k, f in extra.items()}, planned


def evaluate(
    out_dir: str | Path = "out/evaluation",
    logs_dir: str | Path = "logs",
    duration_scale: float = 1.0,
    *,
    scenarios: Sequence[str] | None = None,
    matrix: Matrix | None = None,
    jobs: int | None = None,
    figures: bool = True,
    progress: Say | None = None,
) -> dict[str, Any]:
    """Record (or reuse), replay and compare; writes ``results.json``, ``results.md`` and figures to
    ``out_dir`` and returns the results dict (see the module docstring)."""
    t_start, cpu0 = time.perf_counter(), _cpu_s()
    load0 = _load()
    out, logs = Path(out_dir), Path(logs_dir)
    rep_dir = out / "replay"
    rep_dir.mkdir(parents=True, exist_ok=True)
    logs.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    jobs = max(1, jobs if jobs is not None else min(2, os.cpu_count() or 1))
    matrix = matrix if matrix is not None else (FULL if duration_scale == 1.0 else QUICK)
    runs = plan_runs(duration_scale, scenarios, matrix)
    with pool(jobs) as workers:
        t_rec = time.perf_counter()
        log_info, recorded = _record(workers, runs, logs, say, jobs)
        record_wall = time.perf_counter() - t_rec
        t_rep = time.perf_counter()
        replays, extra, planned = _replay(workers, runs, logs, rep_dir, duration_scale)
        replay_wall = time.perf_counter() - t_rep
    say(f"replayed {len(replays) + len(extra)} logs in {replay_wall:.0f} s")

    results = build_results(Measured(runs, replays, extra, log_info, rep_dir, duration_scale, planned))
    results["meta"] = {
        "schema": SCHEMA,
        "duration_scale": duration_scale,
        "logs_dir": str(logs),
        "jobs": jobs,
        "record_wall_s": record_wall,
        "replay_wall_s": replay_wall,
        "logs_recorded": recorded,
        "logs_reused": len(runs) - recorded,
        "mass_scales": list(MASS_SCALES),
        "push_survival_s": PUSH_SURVIVAL_S,
        "matrix": {"seeds": {k: dict(v) for k, v in matrix.seeds.items()},
                   "push_magnitudes_N": list(matrix.push_magnitudes_N),
                   "push_directions": list(matrix.push_directions), "quadruped_s": matrix.quadruped_s},
        "runs": len(runs),
        "simulated_s": sum(r.duration_s for r in runs),
        "control_rate_hz": 1e9 / CONTROL_DT_NS,
        # each robot's plant rate (the quadruped steps at 2 kHz, the bipeds at 1 kHz)
        "sim_rates_hz": {robot: 1e9 / dt for robot, dt in sorted({(SCENARIOS[r.scenario].robot,
                                                                    SCENARIOS[r.scenario].sim_dt_ns) for r in runs})},
        "aim_factor": AIM_FACTOR,
        "budget_wall_s": BUDGET_WALL_S,
        "budget_cpus": BUDGET_CPUS,
        "seeds_aim": SEEDS_AIM,
        **_speed_summary(log_info),
        "load_average_1min": {"start": load0, "end": _load()},
        "cpus": os.cpu_count(),
    }
    if figures:
        t_fig = time.perf_counter()
        results["figures"] = write_figures(results, FigureInputs(logs, out, planned))
        results["meta"]["figures_wall_s"] = time.perf_counter() - t_fig
    results["meta"]["wall_s"] = time.perf_counter() - t_start
    results["meta"].update(_cost(log_info, _cpu_s() - cpu0))
    results = write_results(out, results)
    say(f"wrote {out / 'results.json'}, {out / 'results.md'} in {results['meta']['wall_s']:.0f} s")
    return results
