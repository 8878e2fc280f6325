"""Slow squat/bow, PD vs PD+FF with the same gains (Mistry et al. 2010, Section IV-A, Fig. 4).

The biped squats at 0.4 Hz for 15 s (``biped_squat_slow``). Paper: RMS hip / knee / ankle tracking
error 0.008 / 0.076 / 0.021 rad with PD, 0.001 / 0.011 / 0.005 rad with PD+FF; neither falls.

Ours under both plant profiles over seeds (:mod:`.common`): the PD / PD+FF ratio per joint is taken per seed (the
same seed gives both controllers the same model error, noise and initial posture) and its median reported. What
sets the realistic PD+FF error is measured, not assumed: the joints' Coulomb friction (which the feedforward does
not model) against the PD stiffness, ``friction_offset_rad = coulomb / kp``, is in the entry.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline import open_log

from ..figures import COLOR, LABEL, fall_time, mark_fall, new_figure, read_run
from ..plan import AIM_FACTOR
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

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "PAPER", "squat_tracking", "within_2x"]

KEY = "biped_squat_slow"
PAPER: dict[str, Any] = {
    "rms_rad": {"pd": {"hip": 0.008, "knee": 0.076, "ankle": 0.021},
                "pdff": {"hip": 0.001, "knee": 0.011, "ankle": 0.005}},
    "fell": {"pd": False, "pdff": False},
}
PAPER_RATIO = {j: PAPER["rms_rad"]["pd"][j] / PAPER["rms_rad"]["pdff"][j] for j in JOINTS}


def within_2x(ours: float | None, paper: float | None) -> bool | None:
    """The issue's aim: ours within a factor :data:`~sims.evaluation.plan.AIM_FACTOR` of the paper's (either way)."""
    if ours is None or paper is None or ours <= 0 or paper <= 0:
        return None
    return bool(1.0 / AIM_FACTOR <= ours / paper <= AIM_FACTOR)


def _per_seed(e: dict[str, Any]) -> None:
    rms = e["rms_rad"]
    e["ratio_pd_over_pdff"] = {j: ratio(rms["pd"][j], rms["pdff"][j]) for j in JOINTS}
    e["ratio_to_paper"] = {c: {j: ratio(rms[c][j], PAPER["rms_rad"][c][j]) for j in JOINTS} for c in ("pd", "pdff")}
    e["pdff_better_all_joints"] = all(rms["pdff"][j] < rms["pd"][j] for j in JOINTS)
    e["neither_falls"] = not any(e["fell"].values())


def _friction_offsets(m: Measured) -> dict[str, Any]:
    """The headline PD+FF log's Coulomb friction, stiffness and their quotient (rad) per joint of :data:`JOINTS`."""
    mm = m.metrics(KEY, "pdff")
    if mm is None:
        return {}
    with open_log(mm["log"]) as log:
        p = log.header.parameters
    coulomb = ((p.get("plant") or {}).get("resolved") or {}).get("coulomb_friction_Nm") or {}
    kp = p["controller"]["gains"]["kp_Nm_per_rad"]
    out: dict[str, Any] = {"coulomb_Nm": {}, "kp_Nm_per_rad": {}, "friction_offset_rad": {}}
    for short, j in JOINTS.items():
        c = coulomb.get(j)
        out["coulomb_Nm"][short], out["kp_Nm_per_rad"][short] = c, kp[j]
        out["friction_offset_rad"][short] = None if c is None else c / kp[j]
    return out


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    e = pd_pdff_entry(m, KEY, PAPER, _per_seed)
    if e is None:
        return None
    e["paper_ratio_pd_over_pdff"] = dict(PAPER_RATIO)
    for entry in (e, e.get("ideal")):
        if entry is None:
            continue
        entry["ratio_within_2x_of_paper"] = {j: within_2x(entry["ratio_pd_over_pdff"][j], PAPER_RATIO[j])
                                             for j in JOINTS}
        d = entry["distribution"]
        entry["claims"] = {
            "pdff_tracks_better_than_pd": claim(
                "PD+FF tracks hip, knee and ankle flexion better (lower RMS) than PD with the same gains", True,
                d.get("pdff_better_all_joints")),
            "neither_falls": claim("neither controller falls", True, d.get("neither_falls")),
        }
    e.update(_friction_offsets(m))
    return e


def _why(e: Mapping[str, Any], meta: Mapping[str, Any]) -> str:
    d = e["distribution"]["ratio_pd_over_pdff"]
    n = len(e["seeds"])
    ours = " / ".join(fmt(e["ratio_pd_over_pdff"][j], ".1f") for j in JOINTS)
    paper = " / ".join(fmt(e["paper_ratio_pd_over_pdff"][j], ".1f") for j in JOINTS)
    text = (f"Under the realistic plant PD+FF tracks {ours}x better than PD (hip / knee / ankle, median of {n} "
            f"seeds; ranges in the table), the paper {paper}x.")
    if "ideal" in e:
        i = e["ideal"]
        text += (f" On the ideal plant (the controller's model exactly) the ratios are "
                 f"{' / '.join(fmt(i['ratio_pd_over_pdff'][j], '.0f') for j in JOINTS)}x: the feedforward is "
                 "exact up to the control period's zero-order hold and the spring ground, so the realistic effects, "
                 "not the method, set the realistic numbers.")
    off = e.get("friction_offset_rad") or {}
    if off.get("hip") is not None:
        text += (f" The realistic PD+FF hip error ({fmt(e['rms_rad']['pdff']['hip'])} rad) is of the size of the "
                 f"hip's Coulomb friction over its stiffness ({fmt(e['coulomb_Nm']['hip'], '.2f')} N m / "
                 f"{fmt(e['kp_Nm_per_rad']['hip'], '.0f')} N m/rad = {fmt(off['hip'], '.3g')} rad): the feedforward "
                 "has no friction model and our hip gain, designed from its loaded inertia, is low; the knee's "
                 f"offset is {fmt(off['knee'], '.3g')} rad.")
    outside = [j for j in JOINTS if e["ratio_within_2x_of_paper"][j] is False]
    if outside:
        text += (f" Outside a factor {fmt(meta.get('aim_factor'), 'g')} of the paper's ratio: " + ", ".join(
            f"{j} ({spread(d[j], '.1f')} vs {fmt(e['paper_ratio_pd_over_pdff'][j], '.1f')})" for j in outside)
            + "; the realism values are set from their sources, not tuned to the paper.")
    return text


def markdown(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    p = e["paper"]["rms_rad"]
    i = e.get("ideal")
    dist = e["distribution"]["rms_rad"]
    L = ["## Slow squat/bow (Fig. 4)", "",
         f"Median (range) over {len(e['seeds'])} seeds realistic, {len(i['seeds']) if i else 0} ideal.", "",
         "| RMS (rad) | realistic PD | realistic PD+FF | ideal PD | ideal PD+FF | paper PD | paper PD+FF |",
         "|---|---|---|---|---|---|---|"]
    for j in JOINTS:
        ideal = [spread(i["distribution"]["rms_rad"][c][j]) for c in ("pd", "pdff")] if i else ["n/a", "n/a"]
        L.append(f"| {j} | {spread(dist['pd'][j])} | {spread(dist['pdff'][j])} | {ideal[0]} | {ideal[1]} "
                 f"| {fmt(p['pd'][j])} | {fmt(p['pdff'][j])} |")
    rd = e["distribution"]["ratio_pd_over_pdff"]
    aim = fmt(r.get("meta", {}).get("aim_factor"), "g")
    L += ["", f"| PD / PD+FF | realistic | ideal | paper | realistic within {aim}x of the paper |",
          "|---|---|---|---|---|"]
    for j in JOINTS:
        ideal = spread(i["distribution"]["ratio_pd_over_pdff"][j], ".1f") if i else "n/a"
        L.append(f"| {j} | {spread(rd[j], '.1f')} | {ideal} | {fmt(e['paper_ratio_pd_over_pdff'][j], '.1f')} | "
                 f"{fmt(e['ratio_within_2x_of_paper'][j])} |")
    feas = {c: v["feasible"] for c, v in e["distribution"].get("feasibility", {}).items()}
    why = _why(e, r.get("meta", {}))
    return [*L, *claims_md(e["claims"]), *feasibility_line(feas), "", "Why it differs: " + why, ""]


def squat_tracking(runs: Mapping[str, str | Path], title: str, joints: Mapping[str, str] = JOINTS) -> Figure:
    """Fig. 4/5: desired and measured hip, knee, ankle flexion (left leg) per controller, falls marked."""
    data = {c: read_run(p) for c, p in runs.items()}
    fig = new_figure(11, 7)
    axes = fig.subplots(len(joints), len(data), sharex=True, squeeze=False)
    for col, (ctrl, r) in enumerate(data.items()):
        for row, (short, j) in enumerate(joints.items()):
            ax = axes[row, col]
            i = r["joints"].index(j)
            ax.plot(r["t_s"], r["q_des"][:, i], "k--", lw=1, label="desired")
            ax.plot(r["t_s"], r["q"][:, 7 + i], color=COLOR.get(ctrl, "tab:blue"), lw=1.2, label="measured")
            rms = float(np.sqrt(np.mean((r["q"][:, 7 + i] - r["q_des"][:, i]) ** 2)))
            ax.set_title(f"{LABEL.get(ctrl, ctrl)}: {short} (RMS {rms:.4f} rad)", fontsize=9)
            mark_fall(ax, fall_time(r), label=True)
            if col == 0:
                ax.set_ylabel(f"{short} (rad)")
            if row == len(joints) - 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    return {"fig4_squat_slow": squat_tracking({c: inputs.log(KEY, c) for c in ("pd", "pdff")},
                                              "Slow squat/bow (0.4 Hz), realistic plant, seed 0: PD vs PD+FF, same "
                                              "gains (cf. paper Fig. 4)")}


EXPERIMENT = Experiment(KEY, "Slow squat/bow (Fig. 4)", PAPER, results, markdown, figures)
