"""Fast squat/bow, 5x the slow one (Mistry et al. 2010, Section IV-B, Fig. 5).

The same squat at 2 Hz for 3 s (``biped_squat_fast``). Paper: PD only falls after about 1 s; PD+FF
stays up with RMS hip / knee / ankle 0.005 / 0.109 / 0.052 rad. Falls are chaotic outcomes: ours are the
fraction of seeds that fell and the median (range) of their fall times, per profile.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from .common import (
    JOINTS,
    Experiment,
    FigureInputs,
    Measured,
    claim,
    claims_md,
    feasibility_line,
    fmt,
    pd_pdff_entry,
    ratio,
    spread,
)
from .squat_slow import squat_tracking

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "PAPER"]

KEY = "biped_squat_fast"
PAPER: dict[str, Any] = {
    "fell": {"pd": True, "pdff": False},
    "fall_time_s": {"pd": 1.0, "pdff": None},  # "after about 1 s"
    "rms_rad": {"pd": None, "pdff": {"hip": 0.005, "knee": 0.109, "ankle": 0.052}},
}


def _per_seed(e: dict[str, Any]) -> None:
    fell, ft = e["fell"], e["fall_time_s"]
    e["pd_falls_first"] = bool(fell["pd"] and (not fell["pdff"] or ft["pd"] < ft["pdff"]))
    e["pdff_survives"] = not fell["pdff"]
    e["ratio_to_paper"] = {"pdff": {j: ratio(e["rms_rad"]["pdff"][j], PAPER["rms_rad"]["pdff"][j]) for j in JOINTS}}


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    e = pd_pdff_entry(m, KEY, PAPER, _per_seed)
    if e is None:
        return None
    for entry in (e, e.get("ideal")):
        if entry is None:
            continue
        ft = entry["fall_time_s"]["pd"]
        entry["fall_time_difference_s"] = {"pd": None if ft is None else ft - PAPER["fall_time_s"]["pd"]}
        d = entry["distribution"]
        entry["claims"] = {
            "pd_falls_first": claim("PD only falls, before PD+FF does (PD+FF stays up)", True, d.get("pd_falls_first")),
            "pdff_survives": claim("PD+FF completes the fast squat without falling", True, d.get("pdff_survives")),
        }
    return e


def _falls(entry: Mapping[str, Any], c: str) -> str:
    d = entry["distribution"]
    fell = d["fell"][c]
    if fell["count"] == 0:
        return f"no fall (0/{fell['n']})"
    return f"{fell['count']}/{fell['n']} fall, at {spread(d['fall_time_s'].get(c), '.2f')} s"


def _why(e: Mapping[str, Any]) -> str:
    text = (f"PD only falls in {e['distribution']['fell']['pd']['count']} of {len(e['seeds'])} realistic seeds "
            f"(median {fmt(e['fall_time_s']['pd'], '.2f')} s, the paper about "
            f"{fmt(e['paper']['fall_time_s']['pd'])} s).")
    i = e.get("ideal")
    if i:
        text += (f" On the ideal plant PD falls at {fmt(i['fall_time_s']['pd'], '.2f')} s (median of "
                 f"{len(i['seeds'])}).")
    dt = e["fall_time_difference_s"]["pd"]
    if dt is not None and dt > 0:
        text += (f" Ours falls {fmt(dt, '.2f')} s later than the paper's: a lighter robot, stiffer position gains "
                 "for its inertia, and our fall criterion fires at the end of the topple (base height or tilt beyond "
                 "the scenario's fall criteria), not at its start.")
    fell = e["distribution"]["fell"]["pdff"]
    if fell["count"]:
        text += f" PD+FF falls on {fell['count']} of {fell['n']} realistic seeds"
        if i and i["distribution"]["fell"]["pdff"]["count"] == 0:
            text += (" and on none of the ideal plant's: the realistic effects (actuator delay and lag, friction, "
                     "sensor noise, the seed's model error), not the method, decide it")
        text += "; the feasibility line above says which runs stayed within the robot's limits."
    else:
        text += " PD+FF falls on none of them."
    rp = e["ratio_to_paper"]["pdff"]
    better = [j for j in JOINTS if rp[j] is not None and rp[j] < 1]
    if better:
        text += f" PD+FF's {' and '.join(better)} track better than the paper's (ours / paper " + ", ".join(
            f"{fmt(rp[j], '.2f')}" for j in better) + ")."
    return text


def markdown(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    p = e["paper"]
    i = e.get("ideal")
    L = ["## Fast squat/bow, 5x (Fig. 5)", "", "| | realistic | ideal | paper |", "|---|---|---|---|",
         f"| PD only | {_falls(e, 'pd')} | {_falls(i, 'pd') if i else 'n/a'} | falls after about "
         f"{fmt(p['fall_time_s']['pd'])} s |",
         f"| PD+FF | {_falls(e, 'pdff')} | {_falls(i, 'pdff') if i else 'n/a'} | no fall |"]
    for j in JOINTS:
        ideal = spread(i["distribution"]["rms_rad"]["pdff"][j]) if i else "n/a"
        L.append(f"| PD+FF RMS {j} (rad) | {spread(e['distribution']['rms_rad']['pdff'][j])} | {ideal} | "
                 f"{fmt(p['rms_rad']['pdff'][j])} |")
    feas = {c: v["feasible"] for c, v in e["distribution"].get("feasibility", {}).items()}
    return [*L, *claims_md(e["claims"]), *feasibility_line(feas), "", "Why it differs: " + _why(e), ""]


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"fig5_squat_fast": squat_tracking({c: inputs.log(KEY, c) for c in ("pd", "pdff")},
                                              "Fast squat/bow (2 Hz, 5x), realistic plant, seed 0 (cf. Fig. 5)")}


EXPERIMENT = Experiment(KEY, "Fast squat/bow, 5x (Fig. 5)", PAPER, results, markdown, figures)
