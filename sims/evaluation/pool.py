"""The evaluation's process pool and the jobs it runs (each in a fresh spawned process: DART state is
never shared; every job takes and returns plain, picklable values)."""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from .plan import Run

__all__ = ["calibration_job", "planned_job", "pool", "record_job", "replay_job"]


def pool(jobs: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))


def record_job(runs: Sequence[Run], paths: Sequence[str]) -> list[dict[str, Any]]:
    """Record each run to its path, one after the other (runs of one planned scenario share its plan,
    :class:`~sims.scenarios.PlannedSource`); how each went (speed, fall)."""
    import time

    from ..run import prepare, record

    out = []
    for run, path in zip(runs, paths, strict=True):
        setup = prepare(run.scenario_value(), run.controller, duration_s=run.duration_s, mass_scale=run.mass_scale)
        cpu0 = time.process_time()
        r = record(setup, path, overwrite=True)
        out.append({"wall_s": r.wall_s, "cpu_s": time.process_time() - cpu0, "simulated_s": r.simulated_s,
                    "realtime_factor": r.realtime_factor, "fell": r.fell, "fall_time_s": r.fall_time_s})
    return out


def replay_job(log: str, summary: str, table: str | None, model_mass_scale: float | None,
               jumps: bool, checks: bool = True) -> dict[str, Any]:
    """Replay one log (summary JSON; its table kept at ``table`` or, for the checks alone, written beside the summary
    and removed), read its metrics and, with ``checks``, what a robot could not have done
    (:func:`~sims.evaluation.feasibility.log_checks`)."""
    import math
    from pathlib import Path

    import pandas as pd

    from pipeline import RobotProfile, open_log
    from pipeline.replay import ReplayConfig, log_metrics, run_replay

    from .feasibility import log_checks

    tmp = None if table is not None or not checks else str(Path(summary).with_suffix(".checks.parquet"))
    s = run_replay(log, ReplayConfig(model_mass_scale=model_mass_scale, jumps=jumps), summary=summary,
                   table=table or tmp)
    out: dict[str, Any] = {"summary": s, "metrics": log_metrics(log)}
    if checks:
        with open_log(log) as reader:
            h = reader.header
        profile = RobotProfile.from_spec(h.robot_spec)
        plant = h.parameters.get("plant") or {}
        noise = float((plant.get("sensors") or {}).get("torque_noise_fraction", 0.0))
        effort = {j: float(e) for j, e in zip(profile.joint_names, profile.effort_limit_Nm, strict=True)}
        mu = (h.parameters.get("ground") or {}).get("friction")
        frame = pd.read_parquet(table or tmp)
        out["checks"] = log_checks(frame, list(h.joint_names), list(h.robot_spec.feet), effort,
                                   {j: noise * e for j, e in effort.items() if math.isfinite(e)},
                                   float(mu) if isinstance(mu, int | float) else None)
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return out


def planned_job(log: str, dest: str) -> str | None:
    """The motion's planned base x-y at every frame of ``log``, saved as ``dest`` (.npy); None if it plans none."""
    from .experiments.stepping import planned_base_xy

    planned, _ = planned_base_xy(log)
    if planned is None:
        return None
    np.save(dest, planned)
    return dest


def calibration_job(excitation_log: str, before_log: str, after_log: str, out_dir: str,
                    duration_s: float) -> dict[str, Any]:
    """The closed-loop calibration (:func:`~sims.evaluation.experiments.calibration.closed_loop`)."""
    from .experiments.calibration import closed_loop

    return closed_loop(excitation_log, before_log, after_log, out_dir, duration_s)
