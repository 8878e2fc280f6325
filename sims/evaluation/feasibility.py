"""Could a robot have done it? Per log, from its replay table: the applied torque against the joints' limits, the
eq-17 forces the controller assumed (``pred``) against a unilateral ground and its friction cone, and how much the
feedforward chatters.

One function, :func:`log_checks`, the evaluation's single place for these checks: the replay's own feasibility
checks (unilateral, friction cone, centre of pressure in the sole, torque and velocity limits in every replay:
``pipeline``'s, issue 13) replace it when they land; until then it reads only the table's columns (per-foot
resultant forces, so the centre of pressure is not checked here).

- torque: ``|tau_j| > effort_j + 3 sigma_j`` in a frame, with ``sigma_j`` the torque sensor's noise the log's plant
  profile states (the logged torque is measured: noise alone must not count as an excess);
- pulling: a foot's predicted normal force ``f_z < -PULL_TOL_N`` (the ground cannot pull);
- cone: ``|f_xy| > mu f_z + CONE_TOL_N`` for a foot pressing down (``mu``: the log's ground friction);
- chatter: ``RMS(second difference of tau_ff) / RMS(tau_ff)`` per joint (a smooth torque at 500 Hz is near 0; one
  that changes direction every frame near 2).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["CONE_TOL_N", "PULL_TOL_N", "chatter_ratio", "log_checks"]

PULL_TOL_N = 1e-6  # eq 17's forces are exact to rounding: any negative normal force beyond it is a pull
CONE_TOL_N = 1e-6


def chatter_ratio(x: np.ndarray) -> float | None:
    """``RMS(x[k+1] - 2 x[k] + x[k-1]) / RMS(x)`` of one series (None when too short or all zero)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 3:
        return None
    rms = float(np.sqrt(np.mean(x**2)))
    return float(np.sqrt(np.mean(np.diff(x, 2) ** 2)) / rms) if rms > 0 else None


def log_checks(table: Any, joints: list[str], feet: list[str], effort_Nm: Mapping[str, float],
               torque_noise_Nm: Mapping[str, float], mu: float | None) -> dict[str, Any]:
    """The checks of the module docstring on a replay ``table`` (pandas, one row per frame)."""
    frames = len(table)
    over = np.zeros(frames, dtype=bool)
    worst_excess = 0.0
    for j in joints:
        limit = effort_Nm.get(j)
        if limit is None or not np.isfinite(limit):
            continue
        tau = np.abs(table[f"tau_{j}_Nm"].to_numpy())
        excess = tau - (limit + 3.0 * torque_noise_Nm.get(j, 0.0))
        over |= excess > 0
        worst_excess = max(worst_excess, float(np.max(tau - limit, initial=0.0)))
    pull = np.zeros(frames, dtype=bool)
    cone = np.zeros(frames, dtype=bool)
    min_fz = np.inf
    for foot in feet:
        cols = [f"f_pred_{foot}_{a}_N" for a in "xyz"]
        if not all(c in table for c in cols):
            continue
        fx, fy, fz = (np.nan_to_num(table[c].to_numpy()) for c in cols)
        pull |= fz < -PULL_TOL_N
        min_fz = min(min_fz, float(np.min(fz, initial=np.inf)))
        if mu is not None:
            cone |= (fz > 0) & (np.hypot(fx, fy) > mu * fz + CONE_TOL_N)
    chatter = {j: chatter_ratio(table[f"tau_ff_{j}_Nm"].to_numpy()) for j in joints if f"tau_ff_{j}_Nm" in table}
    return {
        "frames": frames,
        "torque_over_limit_frames": int(over.sum()),
        "torque_max_excess_Nm": worst_excess,
        "pulling_frames": int(pull.sum()),
        "min_predicted_normal_N": None if not np.isfinite(min_fz) else min_fz,
        "outside_cone_frames": int(cone.sum()),
        "ff_chatter_ratio": chatter,
    }
