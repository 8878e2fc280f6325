"""The replay table's column names, defined once, and the table of a :class:`~.result.FrameResult`.

One row per control frame, unit-carrying names, in this order::

    FRAME_COLUMNS                          t_ns, n_contacts, rows_J, rank_J, rank_A, cond_J, cond_A, underactuated,
                                           residual_eq15, tau_ff_error_Nm, Jv_norm_mps, constraint_acc_mps2
    tau_id_<joint>_Nm, tau_ff_<joint>_Nm, tau_<joint>_Nm      per joint (recomputed, logged feedforward, applied)
    tau_residual_<joint>_Nm                measured - recomputed (a robot's log with efforts)
    tau_model_residual_<joint>_Nm          its part no torque consistent with the dynamics has (model error,
                                           friction; the rest only moves the internal force between the feet)
    f_<source>_<foot>_<axis>_N             per force source (truth first, then the estimators), foot and axis,
    f_<source>_<foot>_m<axis>_Nm           the moment at a 6-D foot frame (feet whose contact is their frame)
    f_err_<source>_N                       each estimator's error against truth right after its forces
    feasible_shift_N                       how far ``feasible`` moved its estimate (over the feet), when computed
    jump_<name>, jump_class                continuity (JUMP_NAMES), when the replay checks it
    margin_<check>_<source>_<unit>, feas_<check>_<source>      feasibility of pred and est: unilateral (N), cone (N),
                                           cop (m); feas_* True where the check passes
    tau_limit_ratio, feas_torque, v_limit_ratio, feas_velocity  worst |tau| / effort limit, |v| / velocity limit

``<source>`` is the source's column token (:func:`source_token`: ``eq17-diff`` -> ``eq17_diff``).

Sinks take arrays (:class:`~.result.FrameResult`, :class:`~pipeline.io.source.FrameBatch`); only the table and
readers of a table (:func:`pipeline.viz.rerun.series_from_table`) use these names.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..io.source import FrameBatch
from .result import JUMP_NAMES, Feasibility, FrameResult

__all__ = [
    "AXES",
    "FRAME_COLUMNS",
    "JUMP_CLASS_COLUMN",
    "JUMP_COLUMNS",
    "MODEL_RESIDUAL",
    "NUMERIC_COLUMNS",
    "RESIDUAL",
    "TORQUE_SERIES",
    "TRUTH",
    "feasibility_columns",
    "force_column",
    "force_error_column",
    "jump_column",
    "moment_column",
    "source_token",
    "table",
    "table_columns",
    "torque_column",
    "torques",
]

AXES = ("x", "y", "z")
TRUTH = "truth"  # the force source of the simulator's ground truth
FRAME_COLUMNS = ("t_ns", "n_contacts", "rows_J", "rank_J", "rank_A", "cond_J", "cond_A", "underactuated",
                 "residual_eq15", "tau_ff_error_Nm", "Jv_norm_mps", "constraint_acc_mps2")
#: The per-frame numerics a viewer plots, in plot order (a subset of FRAME_COLUMNS).
NUMERIC_COLUMNS = ("rank_J", "rank_A", "cond_A", "residual_eq15", "underactuated", "Jv_norm_mps",
                   "constraint_acc_mps2", "tau_ff_error_Nm")
TORQUE_SERIES = ("tau_id", "tau_ff", "tau")  # recomputed (eq 15), logged feedforward, applied
RESIDUAL = "tau_residual"  # measured - recomputed, where the ID used estimated accelerations
MODEL_RESIDUAL = "tau_model_residual"  # measured - the closest dynamics-consistent torque (steps.torque_residuals)
JUMP_CLASS_COLUMN = "jump_class"


def torque_column(series: str, joint: str) -> str:
    return f"{series}_{joint}_Nm"


def source_token(source: str) -> str:
    """A force source's name as it appears in column names (``eq17-diff`` -> ``eq17_diff``)."""
    return source.replace("-", "_")


def force_column(source: str, foot: str, axis: str) -> str:
    return f"f_{source_token(source)}_{foot}_{axis}_N"


def moment_column(source: str, foot: str, axis: str) -> str:
    return f"f_{source_token(source)}_{foot}_m{axis}_Nm"


def force_error_column(source: str) -> str:
    return f"f_err_{source_token(source)}_N"


_MARGIN_UNITS = {"unilateral": "N", "cone": "N", "cop": "m"}
_LIMIT_COLUMNS = {"torque": ("tau_limit_ratio", "torque_ratio"), "velocity": ("v_limit_ratio", "velocity_ratio")}


def feasibility_columns(f: Feasibility) -> dict[str, np.ndarray]:
    """The feasibility columns of a batch (see the module docstring), in a fixed order."""
    cols: dict[str, np.ndarray] = {}
    for (check, src), margin in f.margins.items():
        tok = source_token(src)
        cols[f"margin_{check}_{tok}_{_MARGIN_UNITS[check]}"] = margin
        cols[f"feas_{check}_{tok}"] = ~f.violated[f"{check}:{src}"]
    for check, (column, attr) in _LIMIT_COLUMNS.items():
        cols[column] = getattr(f, attr)
        cols[f"feas_{check}"] = ~f.violated[check]
    return cols


def jump_column(name: str) -> str:
    return f"jump_{name}"


JUMP_COLUMNS = tuple(jump_column(n) for n in JUMP_NAMES)


def torques(batch: FrameBatch, result: FrameResult) -> dict[str, np.ndarray | None]:
    """The torque series per joint, ``(F, n)`` each (None: not in the log), in :data:`TORQUE_SERIES` order, then
    the residuals (None unless computed)."""
    return {"tau_id": result.tau_id_Nm, "tau_ff": batch.tau_ff, "tau": batch.tau, RESIDUAL: result.tau_residual_Nm,
            MODEL_RESIDUAL: result.tau_model_residual_Nm}


def _per_foot_columns(cols: dict[str, np.ndarray], source: str, feet: Sequence[str], forces: np.ndarray,
                      moments: np.ndarray | None, moments_of: Sequence[str] | None) -> None:
    """A source's force columns per foot and axis, then the moments of the feet in ``moments_of`` (None: all)."""
    for i, foot in enumerate(feet):
        for a, axis in enumerate(AXES):
            cols[force_column(source, foot, axis)] = forces[:, i, a]
    if moments is not None:
        for i, foot in enumerate(feet):
            if moments_of is None or foot in moments_of:
                for a, axis in enumerate(AXES):
                    cols[moment_column(source, foot, axis)] = moments[:, i, a]


def table(joints: Sequence[str], feet: Sequence[str], batch: FrameBatch, result: FrameResult,
          moments_of: Sequence[str] | None = None) -> pd.DataFrame:
    """The table rows of one replayed batch (see the module docstring for the columns); ``moments_of``: the feet
    whose moments are columns (default: every foot of ``result.moments_Nm``)."""
    return pd.DataFrame(table_columns(joints, feet, batch, result, moments_of))


def table_columns(joints: Sequence[str], feet: Sequence[str], batch: FrameBatch, result: FrameResult,
                  moments_of: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """:func:`table`'s columns, in its order, as the result's arrays (views; nothing copied)."""
    cols: dict[str, np.ndarray] = {name: getattr(result, name) for name in FRAME_COLUMNS}
    series = torques(batch, result)
    for j, joint in enumerate(joints):
        for name in TORQUE_SERIES:
            values = series[name]
            if values is not None:
                cols[torque_column(name, joint)] = values[:, j]
        for name, values in ((RESIDUAL, result.tau_residual_Nm), (MODEL_RESIDUAL, result.tau_model_residual_Nm)):
            if values is not None:
                cols[torque_column(name, joint)] = values[:, j]
    for source, per_foot in result.forces_N.items():
        _per_foot_columns(cols, source, feet, per_foot, result.moments_Nm.get(source), moments_of)
        if source in result.force_error_N:
            cols[force_error_column(source)] = result.force_error_N[source]
    for name, values in result.extras.items():
        cols[name] = values
    if result.jumps is not None:
        for name in JUMP_NAMES:
            cols[jump_column(name)] = getattr(result.jumps, name)
        cols[JUMP_CLASS_COLUMN] = result.jumps.classes
    if result.feasibility is not None:
        cols.update(feasibility_columns(result.feasibility))
    return cols
