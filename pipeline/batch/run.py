"""``fbid batch``: every log replayed by an engine, one row per log in the combined summary."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import closing
from typing import Any

import numpy as np
import pandas as pd

from ..dynamics.checks import JUMP_CLASSES
from ..io.files import write_atomic, write_text_atomic
from ..replay.columns import source_token
from .engines import _Engine, _import_ray, make_engine
from .jobs import (
    SUMMARY_COLUMNS,
    SUMMARY_MD,
    SUMMARY_PARQUET,
    BatchConfig,
    BatchResult,
    LogJob,
    _jobs,
    _remove_parts,
    find_logs,
    replay_options,
    summary_row,
    up_to_date_summary,
)

__all__ = ["format_batch", "run_batch", "summary_markdown"]


def _frame(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    df = pd.DataFrame(list(rows), columns=list(SUMMARY_COLUMNS))
    for col, dtype in SUMMARY_COLUMNS.items():
        if dtype == "float64":
            df[col] = pd.to_numeric(df[col], errors="coerce").astype("float64")
        else:
            df[col] = df[col].astype(dtype)
    return df


def run_batch(
    inputs: Sequence[str | os.PathLike[str]],
    config: BatchConfig,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> BatchResult:
    """Replay every log ``inputs`` name (see :func:`find_logs`) as ``config`` says; see the module docstring.

    ``progress(done, total)`` is called as logs finish (up-to-date ones count at once). Returns the
    :class:`BatchResult`, whose ``rows`` are also written to ``out_dir/summary.parquet`` and
    ``out_dir/summary.md``. Failed logs do not raise: they are rows with ``status == "error"``.
    Raises :class:`InputError` for inputs that name nothing, clashing log names, or Ray missing;
    ``KeyboardInterrupt`` after stopping cleanly (nothing half-written, no combined summary).
    """
    t0 = time.perf_counter()
    if config.engine == "ray":
        _import_ray()
    jobs = _jobs(find_logs(inputs), config)
    config.out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    todo: list[tuple[int, LogJob]] = []
    for i, job in enumerate(jobs):
        earlier = None if config.force else up_to_date_summary(job)
        if earlier is None:
            todo.append((i, job))
        else:
            rows[i] = summary_row(job.log, earlier, skipped=True)
    done = len(jobs) - len(todo)
    if progress is not None:
        progress(done, len(jobs))

    engine: _Engine = _Engine()
    if todo:
        n = min(config.workers or os.cpu_count() or 1, len(todo))
        engine = make_engine(config.engine, n, config.ray_address)
        try:
            with closing(engine.run(todo)) as results:
                for i, row in results:
                    rows[i] = row
                    done += 1
                    if progress is not None:
                        progress(done, len(jobs))
        finally:
            for i, job in todo:
                if rows[i] is None:  # stopped before it finished: remove what it was writing
                    _remove_parts(job.out_dir)

    table = _frame([r for r in rows if r is not None])
    wall = time.perf_counter() - t0
    result = BatchResult(
        rows=table, out_dir=config.out_dir, engine=config.engine, workers=engine.workers, wall_s=wall,
        startup_s=engine.startup_s, summary_parquet=config.out_dir / SUMMARY_PARQUET,
        summary_md=config.out_dir / SUMMARY_MD,
    )
    write_atomic(result.summary_parquet, lambda part: table.to_parquet(part, index=False))
    write_text_atomic(result.summary_md, summary_markdown(table, config, result))
    return result


# ---------------------------------------------------------------------------- reports
def _cell(x: Any, fmt: str = ".3g") -> str:
    if x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, float | np.floating):
        return format(float(x), fmt)
    return str(x).replace("|", "\\|").replace("\n", " ")


def summary_markdown(rows: pd.DataFrame, config: BatchConfig, result: BatchResult | None = None) -> str:
    """The combined summary as a markdown document: a heading line, the replay options, one table row per log."""
    n = len(rows)
    failed = int((rows["status"] == "error").sum())
    skipped = int(rows["skipped"].sum())
    head = [f"# fbid batch: {n} logs, {n - failed - skipped} replayed, {skipped} up to date, {failed} failed", ""]
    opts = replay_options(config.replay)
    head.append(
        f"Replay options: contacts {opts['contacts']}, weights "
        f"{'from the log' if opts['weights'] is None else (opts['weights'] or 'W = I')}, model mass scale "
        f"{'from the log' if opts['model_mass_scale'] is None else opts['model_mass_scale']}."
        + (f" Engine {result.engine}, {result.workers} workers, {result.wall_s:.1f} s." if result else "")
    )
    head.append("")
    cols = [
        ("log", "log", "s"), ("status", "status", "s"), ("robot", "robot", "s"), ("scenario", "scenario", "s"),
        ("controller", "controller", "s"), ("duration_s", "duration (s)", ".2f"), ("frames", "frames", "d"),
        ("tau_ff_max_error_Nm", "max abs(tau_id - tau_ff) (N m)", ".1e"),
        ("force_estimator", "est", "s"),
        *((f"f_err_{source_token(s)}_rms_N", f"force err {s} RMS (N)", ".3g") for s in ("pred", "est")),
        *((f"infeasible_{c}_frames", f"infeasible {c} (frames)", "d") for c in ("unilateral", "cone", "cop",
                                                                                  "torque", "velocity")),
        *((f"jumps_{c}", f"jumps {c}", "d") for c in JUMP_CLASSES),
        ("log_events", "log events", "d"), ("replay_frames_per_s", "replay (frames/s)", ".0f"),
        ("error", "error", "s"),
    ]
    lines = ["| " + " | ".join(title for _, title, _ in cols) + " |",
             "|" + "|".join("---" if f == "s" else "---:" for _, _, f in cols) + "|"]
    for rec in rows.to_dict("records"):
        cells = []
        for key, _, fmt in cols:
            val = rec[key]
            if key == "status" and rec["skipped"]:
                val = "ok (up to date)"
            cells.append(_cell(val, fmt if fmt not in ("s", "d") else ".3g"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(head + lines) + "\n"


def format_batch(result: BatchResult) -> str:
    """The short report ``fbid batch`` prints (the failures are listed separately on stderr)."""
    return (f"{result.n_logs} logs: {result.n_replayed} replayed, {result.n_skipped} up to date, "
            f"{result.n_failed} failed; {result.wall_s:.1f} s ({result.engine}, {result.workers} workers); "
            f"summary: {result.summary_md}")


