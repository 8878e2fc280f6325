"""Outcomes of chaotic runs as distributions over seeds: falls, distance walked, feedforward smoothness.

A contact-rich run's outcome is not a fact but a draw: the same scenario on another CPU (rounding) or
another terrain instance falls or walks. :func:`terrain_outcomes` runs a scenario and controller for
several seeds (each seed draws the terrain and the sensors' noise; ``numpy.random.default_rng``), in a
process pool, and :func:`summarize` reports per scenario and controller how many fell and the median and
range of what was measured. One run is :func:`crawl_run`, a pure function (names in, numbers out) that
the evaluation's pool can call.

Per run (``crawl_run``):

- ``fell``, ``fall_time_s``, ``distance_m`` (base x, world, from the first to the last frame);
- ``ff_d2_ratio``: per joint, ``RMS(second difference of tau_ff) / RMS(tau_ff)`` over the run (the
  feedforward's frame-to-frame chatter: 0.05 for a smooth crawl, 0.70 for the front-left knee's on the
  rock board before issue 14), NaN for PD only;
- ``torque_over_limit_frames``: frames where an applied torque exceeds its URDF effort limit, and
  ``tau_max_Nm``; ``force_pulling_frames`` / ``force_outside_cone_frames``: frames where the
  controller's eq-17 predicted force of a contact in its set pulls (``f_z < 0``) or leaves the friction
  cone ``|f_t| <= mu f_z`` (``mu`` the scenario's), with the worst ``|f_t| / f_z``;
- ``events``: counts per kind (touch-downs by timing, stumbles, slips, contact switches).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

__all__ = ["crawl_run", "distribution", "main", "second_difference_ratio", "summarize", "terrain_outcomes"]

FORCE_TOL_N = 1e-9  # a predicted normal force below -this pulls; rounding of a zero force is not a pull


def second_difference_ratio(x: np.ndarray) -> np.ndarray:
    """``RMS(x[k+1] - 2 x[k] + x[k-1]) / RMS(x)`` per column of ``x`` (T, n); NaN where ``x`` is all zero."""
    x = np.asarray(x, dtype=float)
    rms = np.sqrt(np.mean(x**2, axis=0))
    d2 = np.sqrt(np.mean(np.diff(x, 2, axis=0) ** 2, axis=0)) if len(x) > 2 else np.zeros(x.shape[1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(rms > 0, d2 / np.where(rms > 0, rms, 1.0), np.nan)


def _force_checks(forces: Sequence[np.ndarray], mu: float) -> dict[str, Any]:
    """Pulling and out-of-cone frames of the eq-17 predicted point forces (each frame ``(3 m,)``, world)."""
    pulling = outside = 0
    worst = 0.0
    for f in forces:
        if f.size == 0 or not np.all(np.isfinite(f)):
            continue
        f3 = f.reshape(-1, 3)
        fz, ft = f3[:, 2], np.hypot(f3[:, 0], f3[:, 1])
        pulling += bool(np.any(fz < -FORCE_TOL_N))
        push = fz > FORCE_TOL_N
        ratio = ft[push] / fz[push]
        if ratio.size:
            worst = max(worst, float(ratio.max()))
            outside += bool(np.any(ratio > mu))
    return {"force_pulling_frames": pulling, "force_outside_cone_frames": outside,
            "force_worst_tangential_ratio": worst}


def crawl_run(scenario: str, controller: str, seed: int, duration_s: float,
              overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One run of ``scenario`` with ``controller`` and ``seed`` for ``duration_s`` (``overrides``: scenario
    fields), in memory; its outcome (see the module docstring). Picklable in and out."""
    from ..run import MemorySink, prepare, simulate
    from ..scenarios import get_scenario

    sc = get_scenario(scenario).with_overrides(seed=seed, **dict(overrides or {}))
    setup = prepare(sc, controller, duration_s=duration_s)
    sink = MemorySink()
    res = simulate(setup, sink)
    q, tau, tau_ff = sink.array("q"), sink.array("tau"), sink.array("tau_ff")
    joints = setup.controller.model.joint_names
    limit = np.asarray(setup.controller.model.model.effortLimit[6:], dtype=float)
    ratio = second_difference_ratio(tau_ff) if setup.controller.config.mode == "pdff" else np.full(len(joints), np.nan)
    events = Counter(kind for _, kind, _ in res.events)
    events.update(f"touchdown_{d['timing']}" for _, kind, d in res.events if kind == "touchdown")
    return {
        "scenario": scenario, "controller": controller, "seed": seed, "duration_s": res.simulated_s,
        "fell": res.fell, "fall_time_s": res.fall_time_s, "distance_m": float(q[-1, 0] - q[0, 0]),
        "ff_d2_ratio": dict(zip(joints, ratio.tolist(), strict=True)),
        "tau_max_Nm": float(np.abs(tau).max()),
        "torque_over_limit_frames": int(np.any(np.abs(tau) > limit, axis=1).sum()),
        **_force_checks(sink.predicted_forces, sc.friction),
        "events": dict(events), "realtime_factor": res.realtime_factor,
    }


def _run(args: tuple[str, str, int, float, Mapping[str, Any] | None]) -> dict[str, Any]:
    return crawl_run(*args)


def terrain_outcomes(scenarios: Iterable[str], controllers: Iterable[str], seeds: Iterable[int], duration_s: float,
                     *, workers: int = 2, overrides: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """:func:`crawl_run` for every scenario, controller and seed, ``workers`` at a time (spawned processes)."""
    jobs = [(s, c, int(k), float(duration_s), overrides) for s in scenarios for c in controllers for k in seeds]
    if workers <= 1:
        return [_run(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        return list(ex.map(_run, jobs))


def distribution(values: Iterable[float | None]) -> dict[str, Any]:
    """``{"n", "median", "min", "max"}`` of the finite values (None where there are none)."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not xs:
        return {"n": 0, "median": None, "min": None, "max": None}
    return {"n": len(xs), "median": float(np.median(xs)), "min": min(xs), "max": max(xs)}


def summarize(runs: Iterable[Mapping[str, Any]], joint: str = "fl_knee_flex") -> dict[str, dict[str, Any]]:
    """Per ``"<scenario>/<controller>"``: runs, falls, and the distributions of distance, fall time, the
    feedforward's second-difference ratio of ``joint``, limit and force-check counts."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in runs:
        groups.setdefault(f"{r['scenario']}/{r['controller']}", []).append(r)
    out = {}
    for key, rs in groups.items():
        out[key] = {
            "runs": len(rs), "falls": sum(bool(r["fell"]) for r in rs), "seeds": [r["seed"] for r in rs],
            "distance_m": distribution(r["distance_m"] for r in rs),
            "fall_time_s": distribution(r["fall_time_s"] for r in rs if r["fell"]),
            "ff_d2_ratio": distribution(r["ff_d2_ratio"].get(joint) for r in rs),
            "tau_max_Nm": distribution(r["tau_max_Nm"] for r in rs),
            "torque_over_limit_frames": sum(r["torque_over_limit_frames"] for r in rs),
            "force_pulling_frames": sum(r["force_pulling_frames"] for r in rs),
            "force_outside_cone_frames": sum(r["force_outside_cone_frames"] for r in rs),
        }
    return out


def _fmt(d: Mapping[str, Any], spec: str = ".3f") -> str:
    if not d["n"]:
        return "-"
    return f"{d['median']:{spec}} [{d['min']:{spec}}, {d['max']:{spec}}]"


def markdown(summary: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """A table of :func:`summarize`'s result: median [min, max] over seeds."""
    lines = ["| scenario / controller | falls | distance (m) | falls at (s) | ff d2 ratio | tau max (N m) | "
             "frames over limit | pulling | outside cone |", "|---|---|---|---|---|---|---|---|---|"]
    for key, s in summary.items():
        lines.append(f"| {key} | {s['falls']} / {s['runs']} | {_fmt(s['distance_m'])} "
                     f"| {_fmt(s['fall_time_s'], '.1f')} | {_fmt(s['ff_d2_ratio'])} | {_fmt(s['tau_max_Nm'], '.2f')} "
                     f"| {s['torque_over_limit_frames']} | {s['force_pulling_frames']} "
                     f"| {s['force_outside_cone_frames']} |")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sims.evaluation.outcomes``: the distributions of some scenarios over seeds, as a table
    (and the runs as JSON with ``--json``)."""
    import json

    p = argparse.ArgumentParser(prog="python -m sims.evaluation.outcomes", description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="+", default=["quadruped_flat", "quadruped_obstacles", "quadruped_rockboard"])
    p.add_argument("--controllers", nargs="+", default=["pd", "pdff"])
    p.add_argument("--seeds", type=int, default=10, help="seeds 0 .. N-1 (default 10)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds per run (default 20)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=PYTHON",
                   help="scenario field overrides, e.g. reflexes=None (evaluated as Python literals)")
    p.add_argument("--json", help="write the runs and the summary here")
    a = p.parse_args(argv)
    import ast

    overrides = {k: ast.literal_eval(v) for k, v in (s.split("=", 1) for s in a.set)}
    runs = terrain_outcomes(a.scenarios, a.controllers, range(a.seeds), a.duration, workers=a.workers,
                            overrides=overrides or None)
    summary = summarize(runs)
    print("\n".join(markdown(summary)))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"runs": runs, "summary": summary, "overrides": a.set}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
