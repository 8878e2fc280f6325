"""The quadruped crawl over unperceived terrain (Mistry et al. 2010, Section IV-E, Fig. 11).

Stiff PD vs compliant PD + eq-15 feedforward on flat ground, an obstacle field and a rock board
(``quadruped_flat``, ``quadruped_obstacles``, ``quadruped_rockboard``). The paper reports no numbers,
only that with low gains the feedforward is the main contributor to the torque and the robot walks
rough terrain it does not perceive. Ours per terrain, controller and plant profile over seeds (each seed its own
terrain instance): distance walked, falls, the feedforward's share and how much it chatters (RMS of its second
difference over its RMS, :func:`~sims.evaluation.feasibility.chatter_ratio`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...scenarios import SCENARIOS
from ..figures import LABEL, fall_time, new_figure, read_run
from ..plan import PROFILES, Run
from .common import (
    Experiment,
    FigureInputs,
    Measured,
    aggregate,
    claim,
    claims_md,
    feasibility_line,
    rms_over_joints,
    spread,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "PAPER", "WHY", "gait_cycle_window", "quadruped_ff_fb", "terrains"]

KEY = "quadruped"
PAPER: dict[str, Any] = {
    "ff_main_contributor": True,  # Fig. 11: the feedforward is the main contributor to the torque
    "walks_rough_terrain_low_gain": True,  # compliant low-gain control over unperceived terrain
}
WHY = (
    "The paper shows (Fig. 11) that with low-gain PD + inverse dynamics the feedforward is the main "
    "contributor to the torque on LittleDog; ours is a LittleDog-size model in simulation with the crawl "
    "of sims.control.gaits. The terrain is unperceived (the plan believes the ground flat), as in the paper.")
NOT_TERRAINS = ("paper", "claims", "ideal")  # the entry's keys that are not a terrain scenario
CHATTER_JOINT = "fl_knee_flex"  # the joint of Fig. 11 (the issue's chatter measurement)


def terrains(entry: Mapping[str, Any]) -> list[str]:
    """The terrain scenarios of the results entry (its other keys are the paper's numbers, the claims, ideal)."""
    return [s for s in entry if s not in NOT_TERRAINS]


def _per_run(m: Measured, run: Run) -> dict[str, Any]:
    rep = m.replay(run)
    mm, ch = rep["metrics"], rep.get("checks") or {}
    chatter = [v for v in (ch.get("ff_chatter_ratio") or {}).values() if v is not None]
    return {
        "duration_s": mm["duration_s"],
        "distance_m": (mm["base_displacement_m"] or [0.0])[0],
        "fell": mm["fell"],
        "fall_time_s": mm["fall_time_s"],
        "rms_rad": rms_over_joints(mm["rms_tracking_rad"]),
        "ff_share": mm["ff_share"],
        "ff_chatter_ratio": (ch.get("ff_chatter_ratio") or {}).get(CHATTER_JOINT),
        "ff_chatter_ratio_median_joint": float(np.median(chatter)) if chatter else None,
        "contact_switches": mm["events"].get("contact_switch", 0),
        "stumbles": mm["events"].get("stumble", 0),
        "slips": mm["events"].get("slip", 0),
        "torque_clamp_episodes": mm["events"].get("torque_clamp_start", 0),
        "feasible": all(ch.get(k, 0) == 0 for k in ("torque_over_limit_frames", "pulling_frames",
                                                     "outside_cone_frames")) if ch else None,
        "realtime_factor": m.log_info.get(run.stem, {}).get("realtime_factor"),
    }


def _terrain(m: Measured, scen: str, profile: str) -> dict[str, Any] | None:
    """One terrain under one profile: per controller, the aggregate over seeds (terrain instances)."""
    seeds = m.seeds(scen, profile)
    per_seed = []
    for seed in seeds:
        runs = {c: m.run_of(scen, c, profile, seed) for c in SCENARIOS[scen].controllers}
        per_seed.append({c: _per_run(m, r) for c, r in runs.items() if r is not None})
    if not per_seed:
        return None
    med, dist = aggregate(per_seed)
    return {**med, "seeds": seeds, "distribution": dist}


def _claims(quad: Mapping[str, Any]) -> dict[str, Any]:
    terr = terrains(quad)

    def ff_share(s: str) -> float:
        return quad.get(s, {}).get("pdff", {}).get("ff_share") or 0

    falls = {"count": sum(quad[s]["distribution"]["pdff"]["fell"]["count"] for s in terr if "pdff" in quad[s]),
             "n": sum(quad[s]["distribution"]["pdff"]["fell"]["n"] for s in terr if "pdff" in quad[s])}
    return {
        "ff_main_contributor": {"statement": "with PD+FF the feedforward carries most of the torque "
                                             "(median ff share > 0.5) on every terrain", "paper": True,
                                "ours": all(ff_share(s) > 0.5 for s in terr)},
        "ff_main_contributor_flat": {"statement": "with PD+FF the feedforward carries most of the torque "
                                                  "(median ff share > 0.5) on flat ground", "paper": True,
                                     "ours": ff_share("quadruped_flat") > 0.5},
        "pdff_walks_every_terrain": claim("compliant PD+FF walks every terrain instance without falling", True,
                                          {"count": falls["n"] - falls["count"], "n": falls["n"]}),
    }


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    per: dict[str, dict[str, Any]] = {p: {} for p in PROFILES}
    for scen, sc in SCENARIOS.items():
        if sc.robot != "quadruped":
            continue
        for p in PROFILES:
            if (t := _terrain(m, scen, p)) is not None:
                per[p][scen] = t
    if not per["realistic"]:
        return None
    quad: dict[str, Any] = dict(per["realistic"])
    quad["paper"] = PAPER
    quad["claims"] = _claims(quad)
    if per["ideal"]:
        quad["ideal"] = {**per["ideal"], "claims": _claims(per["ideal"])}
    return quad


def _rows(q: Mapping[str, Any], profile: str) -> list[str]:
    L = []
    for s in terrains(q):
        d = q[s]["distribution"]
        for c in d:
            v = d[c]
            fell = v["fell"]
            falls = f"{fell['count']}/{fell['n']}" + (f" at {spread(v.get('fall_time_s'), '.1f')} s"
                                                      if fell["count"] else "")
            L.append(f"| {s.removeprefix('quadruped_')} | {profile} | {c} | {spread(v['distance_m'])} | {falls} | "
                     f"{spread(v['ff_share'], '.2f')} | {spread(v.get('ff_chatter_ratio'), '.2f')} | "
                     f"{spread(v['stumbles'], '.0f')} | {spread(v['slips'], '.0f')} | "
                     f"{spread(v['torque_clamp_episodes'], '.0f')} |")
    return L


def markdown(q: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    n = len(q[terrains(q)[0]]["seeds"]) if terrains(q) else 0
    L = ["## Quadruped crawl over unperceived terrain (Fig. 11)", "",
         f"Median (range) over {n} seeds (terrain instances) per cell; falls: seeds fallen / seeds (median fall "
         f"time); chatter: RMS of the second difference of the {CHATTER_JOINT} feedforward over its RMS.", "",
         "| terrain | plant | controller | distance (m) | falls | ff share | ff chatter | stumbles | slips | "
         "torque clamps |", "|---|---|---|---|---|---|---|---|---|---|", *_rows(q, "realistic")]
    if "ideal" in q:
        L += _rows(q["ideal"], "ideal")
    L += ["", "pd is stiff PD only (its ff share is 0 by construction); pdff is softer PD + eq-15 feedforward. "
          "The paper reports no numbers here, only the claims below."]
    why = WHY
    falls = [f"{s.removeprefix('quadruped_')} / {c}" for s in terrains(q) for c, v in q[s]["distribution"].items()
             if v["fell"]["count"]]
    if falls:
        why += (" Where ours falls (" + ", ".join(falls) + "), the unperceived relief trips a leg: the crawl's "
                "foothold handling decides (see the quadruped's scenario module).")
    feas: dict[str, list[Any]] = {}
    for s in terrains(q):
        for c, v in q[s]["distribution"].items():
            feas.setdefault(c, []).append(v.get("feasible"))
    return [*L, *claims_md(q["claims"]), *feasibility_line({c: dict(enumerate(v)) for c, v in feas.items()}), "",
            "Why it differs: " + why, ""]


def gait_cycle_window(run: Mapping[str, Any]) -> tuple[float, float]:
    """One gait cycle of a crawl log: the second cycle if the log has it, else the first (s)."""
    m = run["header"].parameters.get("motion", {})
    settle, cycle = float(m.get("settle_s", 0.5)), float(m.get("cycle_s", 3.6))
    end = float(run["t_s"][-1])
    start = settle + cycle if settle + 2 * cycle <= end else settle
    return start, min(start + cycle, end)


def quadruped_ff_fb(runs: Mapping[tuple[str, str], str | Path], joint: str = "fl_knee_flex") -> Figure:
    """Fig. 11: feedforward and feedback torque of ``joint`` over one gait cycle, per terrain and controller
    (``runs[(terrain scenario, controller)]``)."""
    scen = sorted({s for s, _ in runs})
    ctrls = sorted({c for _, c in runs})
    fig = new_figure(4 * len(ctrls) + 2, 2.6 * len(scen))
    axes = fig.subplots(len(scen), len(ctrls), squeeze=False, sharey=True)
    for (s, c), p in runs.items():
        r = read_run(p)
        ax = axes[scen.index(s), ctrls.index(c)]
        a, b = gait_cycle_window(r)
        keep = (r["t_s"] >= a) & (r["t_s"] <= b)
        i = r["joints"].index(joint)
        t = r["t_s"][keep] - a
        ax.plot(t, r["tau_ff"][keep, i], color="tab:blue", label="feedforward (eq 15)")
        ax.plot(t, r["tau_fb"][keep, i], color="tab:red", label="feedback (PD)")
        ff = np.abs(r["tau_ff"][keep]).sum()
        fb = np.abs(r["tau_fb"][keep]).sum()
        share = ff / (ff + fb) if ff + fb > 0 else float("nan")
        fall = fall_time(r)
        ax.set_title(f"{s.removeprefix('quadruped_')} / {LABEL.get(c, c)}: ff share {share:.2f}"
                     + (f" (falls {fall:.1f} s)" if fall is not None else ""), fontsize=9)
        ax.set_xlabel(f"time in the gait cycle from {a:.1f} s (s)")
        ax.set_ylabel(f"{joint} torque (N m)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Quadruped crawl: feedforward vs feedback torque over a gait cycle (cf. paper Fig. 11)")
    return fig


def figures(q: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"fig11_quadruped_ff_fb": quadruped_ff_fb({(s, c): inputs.log(s, c) for s in terrains(q)
                                                      for c in q[s]["distribution"] if inputs.log(s, c).exists()})}


EXPERIMENT = Experiment(KEY, "Quadruped crawl over unperceived terrain (Fig. 11)", PAPER, results, markdown, figures)
