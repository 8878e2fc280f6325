"""Knee-sparing weights, eq 16 (Mistry et al. 2010, Section IV-C, Figs. 6-7).

A 2 Hz squat for 6 s (``biped_knee_sparing``) with W = I (``pdff``) and with weight 1e-5 on the left
knee (``pdff_weighted``). Paper: the left knee's RMS torque 3.0x lower with the weight; the left
ankle's, right hip's and right knee's 1.9x, 2.4x and 1.7x higher.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..figures import COLOR, new_figure, read_run
from .common import (
    JOINTS,
    Experiment,
    FigureInputs,
    Measured,
    claim,
    claims_md,
    factor,
    feasibility_line,
    fmt,
    profile_entries,
    ratio,
    seed_entry,
    spread,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "PAPER", "SPARING_JOINTS", "knee_sparing_rms", "knee_sparing_torques"]

KEY = "biped_knee_sparing"
SPARING_JOINTS = {"l_knee": "l_knee_flex", "l_ankle": "l_ankle_flex", "r_hip": "r_hip_flex", "r_knee": "r_knee_flex"}
PAPER: dict[str, Any] = {
    # weighted / W = I RMS torque: the left knee 3.0x lower, the others 1.9x, 2.4x, 1.7x higher
    "torque_ratio_weighted_over_identity": {"l_knee": 1 / 3.0, "l_ankle": 1.9, "r_hip": 2.4, "r_knee": 1.7},
}
CONTROLLERS = ("pdff", "pdff_weighted")
_SERIES = {"torque_ratio_weighted_over_identity": "rms_torque_Nm", "ff_ratio_weighted_over_identity": "rms_tau_ff_Nm"}
_TO_PAPER = {"torque_ratio_weighted_over_identity": "ratio_to_paper", "ff_ratio_weighted_over_identity":
             "ff_ratio_to_paper"}


def _per_seed(m: Measured, profile: str, seed: int) -> dict[str, Any] | None:
    e = seed_entry(m, KEY, profile, seed)
    if e is None:
        return None
    mm = {c: m.replay(r)["metrics"] for c in CONTROLLERS if (r := m.run_of(KEY, c, profile, seed)) is not None}
    e["rms_rad"] = {c: mm[c]["rms_tracking_rad"] for c in CONTROLLERS}
    for series in ("rms_torque_Nm", "rms_tau_ff_Nm", "rms_tau_fb_Nm"):
        e[series] = {c: mm[c][series] for c in CONTROLLERS}
    pr = PAPER["torque_ratio_weighted_over_identity"]
    for key, series in _SERIES.items():
        rt = e[series]
        e[key] = {k: ratio(rt["pdff_weighted"][j], rt["pdff"][j]) for k, j in SPARING_JOINTS.items()}
        e[_TO_PAPER[key]] = {k: ratio(e[key][k], pr[k]) for k in SPARING_JOINTS}
    e["knee_ff_lower"] = (e["ff_ratio_weighted_over_identity"]["l_knee"] or 2.0) < 1
    e["knee_torque_lower"] = (e["torque_ratio_weighted_over_identity"]["l_knee"] or 2.0) < 1
    for k in ("l_ankle", "r_hip", "r_knee"):
        e[f"{k}_ff_higher"] = (e["ff_ratio_weighted_over_identity"][k] or 0.0) > 1
        e[f"{k}_torque_higher"] = (e["torque_ratio_weighted_over_identity"][k] or 0.0) > 1
    e["neither_falls"] = not any(e["fell"].values())
    return e


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any] | None:
    per = profile_entries(m, KEY, lambda profile, seed: _per_seed(m, profile, seed))
    if "realistic" not in per:
        return None
    e = {"scenario": KEY, "controllers": list(CONTROLLERS), **per["realistic"]}
    if "ideal" in per:
        e["ideal"] = per["ideal"]
    e["paper"] = PAPER
    for entry in (e, e.get("ideal")):
        if entry is None:
            continue
        d = entry["distribution"]
        entry["claims"] = {
            "weighted_knee_ff_lower": claim("the spared left knee's RMS feedforward is lower with the weight", True,
                                            d.get("knee_ff_lower")),
            "weighted_knee_torque_lower": claim("the spared left knee's RMS applied torque (feedforward + PD) is "
                                                "lower with the weight", True, d.get("knee_torque_lower")),
            **{f"{k}_ff_higher": claim(f"{SPARING_JOINTS[k]} takes more feedforward with the weight", True,
                                       d.get(f"{k}_ff_higher")) for k in ("l_ankle", "r_hip", "r_knee")},
            **{f"{k}_torque_higher": claim(f"{SPARING_JOINTS[k]} takes more applied torque with the weight", True,
                                           d.get(f"{k}_torque_higher")) for k in ("l_ankle", "r_hip", "r_knee")},
            "neither_falls": claim("both weightings complete the squat", True, d.get("neither_falls")),
        }
    return e


def _why(e: Mapping[str, Any]) -> str:
    ff, tq = e["ff_ratio_weighted_over_identity"], e["torque_ratio_weighted_over_identity"]
    fb = e["rms_tau_fb_Nm"]["pdff_weighted"]["l_knee_flex"]
    text = (f"The weight acts on the feedforward (eq 16): the spared left knee's feedforward is {factor(ff['l_knee'])}"
            f" (median of {len(e['seeds'])} seeds), its applied torque {factor(tq['l_knee'])}, because the PD "
            f"feedback ({fmt(fb, '.1f')} N m RMS at the spared knee) still holds the knee on its trajectory: the "
            "applied-torque ratio measures the gains as much as the weights. The paper compares the torques "
            f"({factor(e['paper']['torque_ratio_weighted_over_identity']['l_knee'])} at the knee).")
    text += (" The other joints take the knee's share; the redistribution depends on the leg geometry, the feet and "
             "the mass distribution, which are ours, not Sarcos'.")
    return text


def markdown(e: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    p = e["paper"]["torque_ratio_weighted_over_identity"]
    d = e["distribution"]
    i = e.get("ideal")
    L = ["## Knee-sparing weights, eq 16 (Fig. 6-7)", "",
         f"Weighted / W = I, median (range) over {len(e['seeds'])} seeds realistic, "
         f"{len(i['seeds']) if i else 0} ideal.", "",
         "| joint | feedforward, realistic | feedforward, ideal | applied torque, realistic | applied torque, ideal "
         "| paper (torque) |", "|---|---|---|---|---|---|"]
    for k, j in SPARING_JOINTS.items():
        ideal = [spread(i["distribution"][key][k], ".2f") for key in _SERIES] if i else ["n/a", "n/a"]
        L.append(f"| {j} | {spread(d['ff_ratio_weighted_over_identity'][k], '.2f')} | {ideal[1]} | "
                 f"{spread(d['torque_ratio_weighted_over_identity'][k], '.2f')} | {ideal[0]} | "
                 f"{fmt(p[k], '.2f')} ({factor(p[k])}) |")
    tr = e["rms_rad"]
    L.append(f"| tracking RMS hip/knee/ankle (rad), W = I vs weighted | "
             f"{' / '.join(fmt(tr['pdff'][JOINTS[j]]) for j in JOINTS)} | | "
             f"{' / '.join(fmt(tr['pdff_weighted'][JOINTS[j]]) for j in JOINTS)} | | |")
    feas = {c: v["feasible"] for c, v in e["distribution"].get("feasibility", {}).items()}
    return [*L, *claims_md(e["claims"]), *feasibility_line(feas), "", "Why it differs: " + _why(e), ""]


def knee_sparing_torques(runs: Mapping[str, str | Path], joints: Sequence[str] = tuple(SPARING_JOINTS.values()),
                         window_s: float = 2.0) -> Figure:
    """Fig. 6: applied torque of the joints the paper compares, W = I vs the spared left knee (last ``window_s``)."""
    data = {c: read_run(p) for c, p in runs.items()}
    fig = new_figure(11, 6)
    axes = fig.subplots(2, (len(joints) + 1) // 2, sharex=True, squeeze=False).ravel()
    for ax, j in zip(axes, joints, strict=False):
        for ctrl, r in data.items():
            i = r["joints"].index(j)
            keep = r["t_s"] >= r["t_s"][-1] - window_s
            ax.plot(r["t_s"][keep], r["tau"][keep, i], color=COLOR.get(ctrl), lw=1.2,
                    label="W = I" if ctrl == "pdff" else "knee spared (w = 1e-5)")
        ax.set_title(j, fontsize=9)
        ax.set_ylabel("torque (N m)")
        ax.set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Knee-sparing weights (eq 16): applied torques (cf. paper Fig. 6)")
    return fig


def knee_sparing_rms(rms_torque_Nm: Mapping[str, Mapping[str, float]], rms_rad: Mapping[str, Mapping[str, float]],
                     joints: Sequence[str]) -> Figure:
    """Fig. 7: RMS torque and RMS tracking per joint, W = I vs weighted (from the metrics)."""
    fig = new_figure(12, 6)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(joints))
    for k, ctrl in enumerate(rms_torque_Nm):
        lab = "W = I" if ctrl == "pdff" else "knee spared"
        ax1.bar(x + 0.4 * k - 0.2, [rms_torque_Nm[ctrl][j] for j in joints], 0.4, color=COLOR.get(ctrl), label=lab)
        ax2.bar(x + 0.4 * k - 0.2, [rms_rad[ctrl][j] for j in joints], 0.4, color=COLOR.get(ctrl), label=lab)
    ax1.set_ylabel("RMS torque (N m)")
    ax2.set_ylabel("RMS tracking error (rad)")
    ax2.set_xticks(x, joints, rotation=60, fontsize=8)
    ax1.legend()
    fig.suptitle("Knee-sparing weights: RMS torque and tracking per joint (cf. paper Fig. 7)")
    return fig


def figures(e: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    joints = [j for j in e["rms_torque_Nm"]["pdff"] if j.endswith("_flex")]
    return {"fig6_knee_sparing_torques": knee_sparing_torques({c: inputs.log(KEY, c) for c in CONTROLLERS}),
            "fig7_knee_sparing_rms": knee_sparing_rms(e["rms_torque_Nm"], e["rms_rad"], joints)}


EXPERIMENT = Experiment(KEY, "Knee-sparing weights, eq 16 (Fig. 6-7)", PAPER, results, markdown, figures)
