"""Helpers of the robot-log tests (importable as ``robot_logs``): the replay of a reduced copy against the ground
truth of the fbid log it came from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline import open_log

#: A foot touches the ground in the truth when one of its points pushes harder than this (the replay's
#: ``--contacts truth`` rule).
TRUTH_CONTACT_N = 1.0


@dataclass(frozen=True)
class TruthComparison:
    """Per frame of the replay: whether its contact set equals the truth's, and each source's per-foot force
    error ``(F, n_feet)`` (N); ``weight_N``: m g of the robot."""

    agree: np.ndarray
    errors: dict[str, np.ndarray]
    weight_N: float
    t_ns: np.ndarray

    @property
    def agreement(self) -> float:
        return float(self.agree.mean())

    def rms_fraction(self, source: str) -> float:
        """RMS over frames and feet of the force error, as a fraction of m g."""
        return float(np.sqrt(np.mean(self.errors[source] ** 2)) / self.weight_N)


def compare_with_truth(fbid_log: Path, table: pd.DataFrame, feet: Sequence[str], offset_ns: int,
                       contact_columns: Sequence[str] | None = None) -> TruthComparison:
    """The replay table of a reduced copy (stamps ``offset_ns`` after the fbid log's) against the fbid log's
    ``/fbid/contact_truth``: each foot's truth force is the sum over its points (``<foot>_c*`` or ``<foot>``)."""
    with open_log(fbid_log) as r:
        truth = r.read_truth()
        points = list(r.header.truth_point_names)
        spec = r.header.robot_spec
        weight = spec.model().total_mass_kg * 9.81
    t = table["t_ns"].to_numpy() - offset_ns
    idx = np.searchsorted(truth.t_ns, t)
    assert np.array_equal(truth.t_ns[idx], t), "every replayed frame has a truth message of the same stamp"
    agree = np.ones(len(t), dtype=bool)
    errors: dict[str, list[np.ndarray]] = {}
    for k, foot in enumerate(feet):
        sel = [points.index(p) for p in spec.feet[foot]]
        f_truth = truth.force[idx][:, sel].sum(axis=1)
        in_truth = (truth.in_contact[idx][:, sel] & (truth.force[idx][:, sel, 2] > TRUTH_CONTACT_N)).any(axis=1)
        for src in ("pred", "eq17_smooth", "momentum", "eq6"):  # column tokens of the force sources
            cols = [f"f_{src}_{foot}_{a}_N" for a in "xyz"]
            if cols[0] in table:
                errors.setdefault(src, []).append(np.linalg.norm(table[cols].to_numpy() - f_truth, axis=1))
        detected = table[contact_columns[k]].to_numpy() if contact_columns else \
            np.abs(table[f"f_pred_{foot}_z_N"].to_numpy()) > 0
        agree &= detected == in_truth
    return TruthComparison(agree, {s: np.stack(e, axis=1) for s, e in errors.items()}, weight, t)
