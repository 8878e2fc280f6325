"""Continuity: Q jumps vs the projector and the torque (not in the paper).

The paper's ``Q`` is not unique (Householder signs flip under tiny changes of ``J_C``); the projector
``P``, ``tau`` and ``lambda`` are. Per log: the largest change between consecutive frames with unchanged
contacts of raw and canonical ``Q``, ``P`` and ``tau``, and the replay's jump events by class.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline import open_log

from ..figures import new_figure
from .common import Experiment, FigureInputs, Measured, claims_md, fmt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "replay_continuity"]

KEY = "continuity"


def _input_jump_fraction(table: Path, log: str | Path) -> float | None:
    """Of the frames the replay classes ``unexplained``, the fraction where the logged input ``qdd_des``
    itself jumps (frame-to-frame change above 10x its median over the log): the torque follows its input."""
    import pandas as pd

    cls = pd.read_parquet(table, columns=["jump_class"])["jump_class"].to_numpy()
    with open_log(log) as reader:
        qdd = reader.read_control().qdd_des
    if len(qdd) != len(cls):
        return None
    d = np.r_[0.0, np.abs(np.diff(qdd, axis=0)).max(axis=1)]
    u = cls == "unexplained"
    return float(np.mean(d[u] > 10 * np.median(d))) if u.any() else None


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any]:
    rep = res["replay"]
    cont = {}
    for s in (r.stem for r in m.runs if r.study and r.mass_scale == 1.0):  # seed 0 of each profile
        jumps = rep[s]["jump_events"]
        v = cont[s] = {**rep[s]["max_jump_same_contacts"], "unexplained": jumps.get("unexplained", 0),
                       "contact_switch": jumps.get("contact_switch", 0), "q_only": jumps.get("q_only", 0),
                       "fell": m.replays[s]["metrics"]["fell"]}
        v["unexplained_at_input_jump"] = _input_jump_fraction(m.replay_dir / f"{s}.parquet",
                                                              m.replays[s]["metrics"]["log"]) \
            if v["unexplained"] else None
    return {
        "per_log": cont,
        "claims": {
            "no_unexplained_jumps": {"statement": "no jump of tau or lambda without a contact or rank change "
                                                  "(class unexplained) in any log",
                                     "paper": None, "ours": all(v["unexplained"] == 0 for v in cont.values()),
                                     "logs_with_unexplained": sorted(s for s, v in cont.items() if v["unexplained"])},
            "no_unexplained_jumps_without_fall": {
                "statement": "no unexplained jump in any log whose robot stays up", "paper": None,
                "ours": all(v["unexplained"] == 0 for v in cont.values() if not v["fell"])},
            "projector_continuous_where_q_jumps": {
                "statement": "with unchanged contacts the projector P changes < 0.02 per frame in every log "
                             "(raw Q jumps by O(1))", "paper": None,
                "ours": all((v["P"] or 0) < 0.02 for v in cont.values()),
                "max_P": max((v["P"] or 0) for v in cont.values()) if cont else None,
                "max_Q_raw": max((v["Q_raw"] or 0) for v in cont.values()) if cont else None},
        },
    }


def markdown(co: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    L = ["## Continuity: Q jumps vs the projector and the torque (not in the paper)", "",
         "Largest change between consecutive frames with unchanged contacts (max abs entry), and the classified jump "
         "events of the replay. Raw Q is n/a where the contact rows are dependent (two flat feet as 8 points: "
         "24 rows of rank 12), where a raw Householder QR is no decomposition of the constraint space.", "",
         "| log | raw Q | canonical Q | P | tau (N m) | contact-switch jumps | q_only | unexplained | "
         "... of them at a jump of qdd_des | robot falls |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s, v in co["per_log"].items():
        L.append(f"| {s} | {fmt(v['Q_raw'], '.2g')} | {fmt(v['Q_canonical'], '.2g')} | {fmt(v['P'], '.2g')} | "
                 f"{fmt(v['tau_Nm'], '.2g')} | {v['contact_switch']} | {v['q_only']} | {v['unexplained']} | "
                 f"{fmt(v.get('unexplained_at_input_jump'), '.0%')} | {fmt(v.get('fell'))} |")
    return [*L, *claims_md(co["claims"]), "",
            "An `unexplained` jump is the replay's class for a torque or force jump with unchanged contacts and rank. "
            "Where they occur, P stays continuous and the jumps sit where the logged input `qdd_des` jumps (more "
            "than 10x its median change between frames: the eq 19-20 balance task's feedback, impacts on the "
            "rock board, the last moments of a fall): the torque follows its input, the decomposition does not "
            "jump.", ""]


def replay_continuity(table: Any, title: str) -> Figure:
    """Jumps between frames from a replay table: raw and canonical Q, the projector P, tau; contact
    switches marked (the paper's Q is not unique: only P and tau must be continuous)."""
    t = table["t_ns"].to_numpy() * 1e-9
    fig = new_figure(11, 5)
    ax = fig.subplots()
    for col, lab in (("jump_Q_raw", "raw Householder Q"), ("jump_Q_canonical", "canonical Q"),
                     ("jump_P", "projector P"), ("jump_tau_Nm", "tau (N m)")):
        if col in table:
            y = np.asarray(table[col], dtype=float)
            ax.semilogy(t, np.where(y > 0, y, np.nan), ".", ms=2, label=lab)
    if "jump_class" in table:
        for ts in t[(table["jump_class"] == "contact_switch").to_numpy()]:
            ax.axvline(ts, color="grey", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("max |change| between frames")
    ax.legend(fontsize=8, markerscale=4)
    ax.set_title(title)
    return fig


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    """A log where raw Q is defined (independent contact rows: point feet) and the robot stays up, with
    the most contact switches (else any); ``replay_continuity_log`` names it."""
    import pandas as pd

    cont = entry["per_log"]
    if not cont:
        return {}
    stem = max(cont, key=lambda s: (cont[s]["Q_raw"] is not None, not cont[s]["fell"], cont[s]["contact_switch"]))
    tbl = pd.read_parquet(inputs.out / "replay" / f"{stem}.parquet",
                          columns=["t_ns", "jump_Q_raw", "jump_Q_canonical", "jump_P", "jump_tau_Nm", "jump_class"])
    return {"replay_continuity": replay_continuity(tbl, f"{stem}: jumps between frames (replay)"),
            "replay_continuity_log": stem}


EXPERIMENT = Experiment(KEY, "Continuity: Q jumps vs the projector and the torque", None, results, markdown,
                        figures)
