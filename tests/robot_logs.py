"""Helpers of the robot-log tests (importable as ``robot_logs``): the replay of a reduced copy against the ground
truth of the fbid log it came from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline import open_log
from sims.ros_export import StandardTopics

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


def moment_rms_fraction(fbid_log: Path, table: pd.DataFrame, feet: Sequence[str], offset_ns: int,
                        source: str = "eq17_smooth") -> float:
    """RMS over frames and 6-D feet of the error of ``source``'s moment at each foot frame (world axes) against the
    truth's, ``sum_i (p_i - o_foot) x f_i`` over the foot's truth points, as a fraction of ``m g`` times the sole's
    half length (the largest moment a foot carrying the robot's weight can take about its frame, a scale)."""
    with open_log(fbid_log) as r:
        truth = r.read_truth()
        control = r.read_control()
        points = list(r.header.truth_point_names)
        spec = r.header.robot_spec
    model = spec.model()
    t = table["t_ns"].to_numpy() - offset_ns
    idx = np.searchsorted(truth.t_ns, t)
    cidx = np.searchsorted(control.t_ns, t)
    errors, scale = [], []
    for foot in feet:
        frame = spec.foot_frames[foot].name
        sel = [points.index(p) for p in spec.feet[foot]]
        origin = np.stack([model.contact_positions(q, [frame])[0] for q in control.q[cidx]])
        arm = truth.position[idx][:, sel] - origin[:, None, :]
        m_truth = np.cross(arm, truth.force[idx][:, sel]).sum(axis=1)
        m_est = table[[f"f_{source}_{foot}_m{a}_Nm" for a in "xyz"]].to_numpy()
        errors.append(np.linalg.norm(m_est - m_truth, axis=1))
        scale.append(float(np.max(np.linalg.norm(arm[0, :, :2], axis=1))))
    weight = model.total_mass_kg * 9.81
    return float(np.sqrt(np.mean(np.stack(errors) ** 2)) / (weight * max(scale)))


def with_foot_sensors(fbid_log: Path, data: StandardTopics, wrench_feet: Sequence[str] = (),
                      flag_feet: Sequence[str] = ()) -> StandardTopics:
    """``data`` (the standard topics of ``fbid_log``) with a force/torque sensor on each foot of ``wrench_feet``
    (the truth's force on the foot and its moment about the foot link's origin, in the link's axes) and a contact
    flag on each foot of ``flag_feet`` (the truth's contact, :data:`TRUTH_CONTACT_N`)."""
    with open_log(fbid_log) as r:
        truth = r.read_truth()
        points = list(r.header.truth_point_names)
        spec = r.header.robot_spec
    assert np.array_equal(truth.t_ns, data.t_ns), "a truth message per control frame"
    model = spec.model()
    pm = model.model
    import pinocchio as pin

    pdata = pm.createData()
    wrenches, flags = {}, {}
    for foot in wrench_feet:
        link = spec.foot_frames[foot].link
        fid = pm.getFrameId(link, pin.FrameType.BODY)
        sel = [points.index(p) for p in spec.feet[foot]]
        w = np.empty((len(data.t_ns), 6))
        for k, q in enumerate(data.q):
            pin.framesForwardKinematics(pm, pdata, q)
            X = pdata.oMf[fid]
            f = truth.force[k, sel]
            w[k, :3] = X.rotation.T @ f.sum(axis=0)
            w[k, 3:] = X.rotation.T @ np.cross(truth.position[k, sel] - X.translation, f).sum(axis=0)
        wrenches[foot] = (link, w)
    for foot in flag_feet:
        sel = [points.index(p) for p in spec.feet[foot]]
        flags[foot] = (truth.in_contact[:, sel] & (truth.force[:, sel, 2] > TRUTH_CONTACT_N)).any(axis=1)
    return replace(data, foot_wrench=wrenches, contact_flags=flags)
