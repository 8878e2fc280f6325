"""Contact forces from the replay against the simulator's ground truth (not in the paper).

Per log, the per-foot RMS force error of eq 17 *predicted* (from ``qdd_des`` and the feedforward, what
the controller believes), eq 17 *estimated* (from the measured accelerations and the applied torque: no
force sensor) and the eq-6 baseline (constrained dynamics under the applied torque); and whether the
replay reproduces the logged feedforward.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.replay.config import ReplayConfig

from ..figures import new_figure
from .common import Experiment, FigureInputs, Measured, claims_md, fmt, ratio

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EXPERIMENT", "contact_force_error"]

KEY = "contact_forces"


def _steady(m: Measured, stems: list[str]) -> set[str]:
    """Biped logs whose feet stay put (no stepping, no fall, no slip): where the methods' accuracy shows;
    elsewhere the forces leave the rigid-contact model for every method."""
    out = set()
    for s in stems:
        mm = m.replays[s]["metrics"]
        if s.startswith("biped") and not mm["fell"] and not mm["events"].get("contact_switch") \
                and not mm["events"].get("slip"):
            out.add(s)
    return out


def results(m: Measured, res: Mapping[str, Any]) -> dict[str, Any]:
    rep = res["replay"]
    nominal = [r.stem for r in m.runs if r.study and r.mass_scale == 1.0]  # seed 0 of each profile
    ff_err = [rep[s]["tau_ff_max_error_Nm"] for s in nominal if rep[s]["tau_ff_max_error_Nm"] is not None]
    cf = {s: rep[s]["contact_force_error_rms_N"] for s in nominal
          if all(v is not None for v in rep[s]["contact_force_error_rms_N"].values())}
    steady = _steady(m, nominal)
    biped_cf = {s: v for s, v in cf.items() if s in steady}
    return {
        "rms_N": cf,
        "force_cutoff_hz": ReplayConfig().force_cutoff_hz,  # the window of momentum and eq17-smooth
        "est_over_eq6": {k: ratio(v["eq17-diff"], v["eq6"]) for k, v in cf.items()},  # eq 17 estimated / eq 6
        "claims": {
            "feedforward_reproduced": {"statement": "the replayed eq-15 torque equals the logged feedforward "
                                                    "(max error < 1e-9 N m in every log)", "paper": None,
                                       "ours": bool(ff_err) and max(ff_err) < 1e-9,
                                       "max_Nm": max(ff_err, default=None)},
            "eq17_estimate_not_worse_than_eq6": {
                "statement": "eq 17 from measured accelerations is at least as close to the truth as the eq-6 "
                             "baseline (per-foot RMS, within 10%; biped logs whose feet stay put: no stepping, "
                             "fall or slip)", "paper": None, "logs": sorted(biped_cf),
                "ours": all(v["eq17-diff"] <= 1.1 * v["eq6"] for v in biped_cf.values()),
                "logs_where_eq6_better": sorted(s for s, v in biped_cf.items() if v["eq17-diff"] > 1.1 * v["eq6"])},
        },
    }


def markdown(cf: Mapping[str, Any], r: Mapping[str, Any]) -> list[str]:
    L = ["## Contact forces from the replay vs ground truth (not in the paper)", "",
         "Per-foot RMS error (N) against the simulator's ground truth: eq 17 *predicted* (from `qdd_des` and the "
         "feedforward, what the controller believes), eq 17 *estimated* (from the measured accelerations and the "
         "applied torque: no force sensor) and the eq-6 baseline (constrained dynamics under the applied torque).",
         f"`momentum` (the replay's default estimate) is the generalized-momentum balance over a "
         f"{cf['force_cutoff_hz']:g} Hz window.",
         "", "| log | eq 17 predicted | eq 17 estimated (forward difference) | momentum | eq 6 | estimated / eq 6 |",
         "|---|---|---|---|---|---|"]
    for s, v in cf["rms_N"].items():
        L.append(f"| {s} | {fmt(v['pred'])} | {fmt(v['eq17-diff'])} | {fmt(v.get('momentum'))} | {fmt(v['eq6'])} | "
                 f"{fmt(cf['est_over_eq6'][s], '.2f')} |")
    return [*L, *claims_md(cf["claims"]),
            "", "Falls and slips make the forces leave the model (sliding feet, a toppling robot), so errors there "
            "are large for every method; the standing and squatting logs show the methods' accuracy.", ""]


def contact_force_error(errors: Mapping[str, Mapping[str, float | None]]) -> Figure:
    """Per log, the per-foot RMS contact-force error against ground truth of eq 17 (predicted from
    ``qdd_des``, estimated from measured accelerations) and of the eq-6 baseline."""
    names = list(errors)
    fig = new_figure(max(8, 0.8 * len(names) + 3), 5)
    ax = fig.subplots()
    x = np.arange(len(names))
    labels = {"pred": "eq 17 predicted", "eq17-diff": "eq 17 estimated", "eq6": "eq 6 baseline"}
    for k, src in enumerate(("pred", "eq17-diff", "eq6")):
        vals = [errors[n].get(src) or np.nan for n in names]
        ax.bar(x + 0.27 * (k - 1), vals, 0.27, label=labels[src])
    ax.set_yscale("log")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("per-foot RMS force error vs truth (N)")
    ax.legend()
    ax.set_title("Contact forces from the replay against the simulator's ground truth")
    return fig


def figures(entry: Mapping[str, Any], inputs: FigureInputs) -> dict[str, Figure | str]:
    cf = entry["rms_N"]
    return {"contact_force_error": contact_force_error(cf)} if cf else {}


EXPERIMENT = Experiment(KEY, "Contact forces from the replay vs ground truth", None, results, markdown, figures)
