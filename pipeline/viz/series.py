"""Which replayed arrays (or table columns) become which Rerun time series: the pure part of the sink.

Entities in plot order (torques, forces, force_error, numerics, jumps); :func:`series_from_result` takes the
arrays of a replayed batch, :func:`series_from_table` the columns of a table (:mod:`pipeline.replay.columns`).
Both follow one plan, so the table of a batch gives the same series as its arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.fbid_source import context_from_header
from ..io.schema import LogHeader
from ..io.source import FrameBatch, LogContext
from ..replay.columns import (
    AXES,
    JUMP_COLUMNS,
    NUMERIC_COLUMNS,
    TRUTH,
    force_column,
    force_error_column,
    moment_column,
    source_token,
    torque_column,
    torques,
)
from ..replay.context import moment_feet
from ..replay.result import JUMP_NAMES, FrameResult

__all__ = [
    "FORCE_AXES",
    "FORCE_SOURCES",
    "JUMP_COLUMNS",
    "NUMERIC_COLUMNS",
    "TORQUE_SOURCES",
    "Series",
    "as_context",
    "series_from_result",
    "series_from_table",
]

# Series sources in plot order: (series name, colour).
TORQUE_SOURCES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("tau_id", (31, 119, 180)),
    ("tau_ff", (255, 127, 14)),
    ("tau", (44, 160, 44)),
    ("tau_residual", (214, 39, 40)),
)
FORCE_SOURCES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    (TRUTH, (90, 90, 90)),
    ("pred", (31, 119, 180)),
    ("momentum", (214, 39, 40)),
    ("eq17-diff", (255, 127, 14)),
    ("eq17-smooth", (44, 160, 44)),
    ("eq6", (148, 103, 189)),
    ("feasible", (140, 86, 75)),
)
FORCE_AXES = AXES


class Series(NamedTuple):
    """One time-series entity: ``values[:, k]`` is the series named ``names[k]`` (float64, one row per frame)."""

    entity: str
    names: tuple[str, ...]
    columns: tuple[str, ...]  # the table columns the series came from
    values: np.ndarray  # (F, k)
    colors: tuple[tuple[int, int, int], ...] | None
    points: bool = False  # markers (SeriesPoints) instead of lines: the highlighted violations


#: Where the feasibility checks go: margins per check and source, limit ratios, and the violations as markers.
FEASIBILITY_ENTITY = "/feasibility"
VIOLATIONS_ENTITY = f"{FEASIBILITY_ENTITY}/violations"
_MARGIN_UNITS = {"unilateral": "N", "cone": "N", "cop": "m"}
_LIMITS = {"torque": ("tau_limit_ratio", "torque_ratio"), "velocity": ("v_limit_ratio", "velocity_ratio")}
_VIOLATION_COLOR = (220, 20, 60)


# ---------------------------------------------------------------------------------------------
# Pure part: which arrays (or table columns) become which series
# ---------------------------------------------------------------------------------------------
#: (series name, table column, colour, the array of a replayed batch: ``get(batch, result)``, None if absent)
_Pick = tuple[str, str, tuple[int, int, int] | None, Callable[[FrameBatch, FrameResult], np.ndarray | None]]
_COLORS = dict(FORCE_SOURCES)


def _torque(name: str, j: int) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    def get(b: FrameBatch, r: FrameResult) -> np.ndarray | None:
        values = torques(b, r)[name]
        return None if values is None else values[:, j]

    return get


def _force(source: str, i: int, a: int) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: r.forces_N[source][:, i, a] if source in r.forces_N else None


def _moment(source: str, i: int, a: int) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: r.moments_Nm[source][:, i, a] if source in r.moments_Nm else None


def _force_error(source: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: r.force_error_N.get(source)


def _numeric(name: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: getattr(r, name)


def _jump(name: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: None if r.jumps is None else getattr(r.jumps, name)


def _margin(check: str, src: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: None if r.feasibility is None else r.feasibility.margins.get((check, src))


def _limit(attr: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    return lambda b, r: None if r.feasibility is None else getattr(r.feasibility, attr)


def _violated(key: str) -> Callable[[FrameBatch, FrameResult], np.ndarray | None]:
    """1 at the frames violating ``key``, NaN elsewhere (a marker only where it fails)."""
    def get(b: FrameBatch, r: FrameResult) -> np.ndarray | None:
        bad = None if r.feasibility is None else r.feasibility.violated.get(key)
        return None if bad is None else np.where(bad, 1.0, np.nan)

    return get


def _feasibility_plan(sources: Sequence[str]) -> list[tuple[str, list[_Pick]]]:
    plan: list[tuple[str, list[_Pick]]] = []
    marks: list[_Pick] = []
    for check, unit in _MARGIN_UNITS.items():
        picks: list[_Pick] = []
        for src in sources:
            tok = source_token(src)
            picks.append((src, f"margin_{check}_{tok}_{unit}", _COLORS.get(src), _margin(check, src)))
            marks.append((f"{check}:{src}", f"feas_{check}_{tok}", _VIOLATION_COLOR, _violated(f"{check}:{src}")))
        plan.append((f"{FEASIBILITY_ENTITY}/margin_{check}_{unit}", picks))
    for check, (column, attr) in _LIMITS.items():
        plan.append((f"{FEASIBILITY_ENTITY}/{column}", [(column, column, None, _limit(attr))]))
        marks.append((check, f"feas_{check}", _VIOLATION_COLOR, _violated(check)))
    plan.append((VIOLATIONS_ENTITY, marks))
    return plan


def _plan(ctx: LogContext, sources: Sequence[str]) -> list[tuple[str, list[_Pick]]]:
    """Every possible series entity, in plot order, with its picks (``sources``: the force sources)."""
    plan: list[tuple[str, list[_Pick]]] = []
    for j, joint in enumerate(ctx.joint_names):
        plan.append((f"/torques/{joint}", [(name, torque_column(name, joint), color, _torque(name, j))
                                           for name, color in TORQUE_SOURCES]))
    for i, foot in enumerate(ctx.feet):
        for a, axis in enumerate(FORCE_AXES):
            plan.append((f"/forces/{foot}/{axis}", [(src, force_column(src, foot, axis), _COLORS.get(src),
                                                     _force(src, i, a)) for src in sources]))
    for foot in moment_feet(ctx):
        i = ctx.feet.index(foot)
        for a, axis in enumerate(FORCE_AXES):
            plan.append((f"/moments/{foot}/{axis}", [(src, moment_column(src, foot, axis), _COLORS.get(src),
                                                      _moment(src, i, a)) for src in sources]))
    for src in sources:
        plan.append((f"/force_error/{src}", [(src, force_error_column(src), _COLORS.get(src), _force_error(src))]))
    for name in NUMERIC_COLUMNS:
        plan.append((f"/numerics/{name}", [(name, name, None, _numeric(name))]))
    for name, column in zip(JUMP_NAMES, JUMP_COLUMNS, strict=True):
        plan.append((f"/jumps/{column}", [(column, column, None, _jump(name))]))
    return plan + _feasibility_plan([s for s in sources if s != TRUTH])


def _series(plan: list[tuple[str, list[_Pick]]], value: Callable[[_Pick], np.ndarray | None]) -> list[Series]:
    """The planned series whose values exist (``value(pick)``); ``cond_A`` = +inf (singular A) becomes NaN."""
    out: list[Series] = []
    for entity, picks in plan:
        found = [(pick, v) for pick in picks if (v := value(pick)) is not None]
        if not found:
            continue
        values = np.column_stack([np.asarray(v, dtype=np.float64) for _, v in found])
        if entity == "/numerics/cond_A":
            values[np.isposinf(values)] = np.nan  # singular A: a gap in the plot
        colors = tuple(p[2] for p, _ in found if p[2] is not None)
        out.append(Series(entity=entity, names=tuple(p[0] for p, _ in found), columns=tuple(p[1] for p, _ in found),
                          values=values, colors=colors if len(colors) == len(found) else None,
                          points=entity == VIOLATIONS_ENTITY))
    return out


def _column(table: pd.DataFrame, name: str) -> np.ndarray:
    """A table column as float64 (bools become 0/1); an unconvertible column is an InputError."""
    try:
        values = np.asarray(table[name].to_numpy(), dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"table column {name!r} is not numeric (dtype {table[name].dtype}): {err}") from err
    return values


def series_from_result(log: LogContext, batch: FrameBatch, result: FrameResult) -> list[Series]:
    """The time series of one replayed batch, from its arrays, in plot order (:func:`series_from_table`'s
    entities and names: the table of the same batch gives the same series)."""
    sources = list(result.forces_N) + [s for s in result.force_error_N if s not in result.forces_N]
    return _series(_plan(log, sources), lambda pick: pick[3](batch, result))


def series_from_table(header: LogHeader | LogContext, table: pd.DataFrame) -> list[Series]:
    """The time series :func:`write_rrd` sends for ``table``, in plot order; unknown columns are ignored.

    Columns are found by exact name (:mod:`pipeline.replay.columns`) built from the joint names and feet, so
    names containing ``_`` are unambiguous::

        tau_id_<joint>_Nm, tau_ff_<joint>_Nm, tau_<joint>_Nm,
        tau_residual_<joint>_Nm                                 -> /torques/<joint>
        f_<source>_<foot>_<axis>_N  (a FORCE_SOURCES name)      -> /forces/<foot>/<axis>
        f_<source>_<foot>_m<axis>_Nm (6-D foot frames)          -> /moments/<foot>/<axis>
        f_err_<source>_N                                        -> /force_error/<source>
        NUMERIC_COLUMNS                                         -> /numerics/<name>
        JUMP_COLUMNS                                            -> /jumps/<name>
        margin_<check>_<source>_<unit>                          -> /feasibility/margin_<check>_<unit>
        tau_limit_ratio, v_limit_ratio                          -> /feasibility/<ratio>
        feas_<check>_<source>, feas_torque, feas_velocity      -> /feasibility/violations (1 where violated: markers)

    ``cond_A`` = +inf (singular A) becomes NaN.
    """
    if not isinstance(table, pd.DataFrame):
        raise InputError(f"table must be a pandas DataFrame, got {type(table).__name__}")
    duplicated = sorted({str(c) for c in table.columns[table.columns.duplicated()]})
    if duplicated:
        raise InputError(f"table has duplicated columns {duplicated}")
    present = {str(c) for c in table.columns}
    plan = _plan(as_context(header), [src for src, _ in FORCE_SOURCES])

    def value(pick: _Pick) -> np.ndarray | None:
        if pick[1] not in present:
            return None
        v = _column(table, pick[1])
        return np.where(v > 0.5, np.nan, 1.0) if pick[1].startswith("feas_") else v  # feas_*: True = passes

    return _series(plan, value)


def as_context(header: LogHeader | LogContext) -> LogContext:
    if isinstance(header, LogContext):
        return header
    if not isinstance(header, LogHeader):
        raise InputError(f"header must be a LogHeader or a LogContext, got {type(header).__name__}")
    return context_from_header(header, "")


