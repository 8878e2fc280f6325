"""Replay many logs in parallel (``fbid batch``): one pure function per log, a standard engine to run it.

The per-log function is :func:`replay_log_job`: a log path (and the replay options) in, the log's
outputs under ``<out>/<log name>/`` (``<name>.parquet`` table, ``<name>.json`` summary, optional
``<name>.rrd``, all by :func:`pipeline.replay.run_replay`, the function ``fbid replay`` calls) and one
summary row out, no shared state. :func:`run_batch` runs it on every log with

- ``engine="process"`` (default, one machine): :class:`concurrent.futures.ProcessPoolExecutor` with
  the ``forkserver`` start method (``spawn`` where there is none), never ``fork`` (Pinocchio, OpenBLAS
  and pyarrow threads do not survive a fork). The workers start with ``OMP/OPENBLAS/MKL_NUM_THREADS=1``:
  with N workers on N cores, a BLAS thread pool per worker would oversubscribe the cores.
- ``engine="ray"`` (the ``ray`` extra): the same function as Ray remote tasks (``num_cpus=1``), on a
  local Ray started for the batch (no dashboard, usage statistics off, worker logs not forwarded) or on
  an existing cluster (``ray_address``). On a cluster every node must have this package installed and
  see the logs and the output directory at the same paths (a shared file system): the tasks read and
  write files, only the summary rows travel back.

Robustness: a log that fails (not MCAP, truncated, a missing channel, a model mismatch, or any
unexpected exception) becomes a row with ``status == "error"`` and its message (which names the file);
the others go on. Logs whose outputs are newer than the log and were made with the same replay options
are skipped (``force=True`` redoes them) and their rows come from their summary JSON. On Ctrl-C the
pending work is cancelled, the running workers are stopped, their ``.part`` files removed, and no
combined summary is written; every output that exists is complete (all are written as ``.part`` files
and renamed). The combined ``summary.parquet`` and ``summary.md`` (one row per log, in input order) are
written the same way.
"""


from __future__ import annotations

import json
import os
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ..dynamics.checks import JUMP_CLASSES
from ..errors import FbidError, InputError, OutputError
from ..io.files import write_text_atomic
from ..replay.columns import source_token
from ..replay.config import ReplayConfig
from ..replay.estimators import ESTIMATORS
from ..replay.run import default_outputs, run_replay
from ..replay.summary import json_default

__all__ = [
    "ENGINES",
    "SUMMARY_COLUMNS",
    "BatchConfig",
    "BatchResult",
    "LogJob",
    "error_row",
    "find_logs",
    "replay_log_job",
    "replay_options",
    "summary_row",
    "up_to_date_summary",
]

ENGINES = ("process", "ray")
ERROR_FILE = "error.txt"
SUMMARY_PARQUET = "summary.parquet"
SUMMARY_MD = "summary.md"

# The combined summary: one row per log. Column -> pandas dtype (nullable, so failed logs have <NA>).
SUMMARY_COLUMNS: dict[str, str] = {
    "log": "string",  # the log's file name without .mcap: its outputs are under <out>/<log>/
    "status": "string",  # "ok" or "error"
    "skipped": "bool",  # True: outputs were up to date, the row is read from the earlier summary JSON
    "robot": "string",
    "scenario": "string",
    "controller": "string",
    "duration_s": "float64",  # simulated time spanned by the control frames
    "frames": "Int64",
    "tau_ff_max_error_Nm": "float64",  # max |tau_id - tau_ff| (NaN for a PD-only log)
    "force_estimator": "string",  # the replay's estimate est (the first --force-estimator)
    # per-foot force error vs ground truth, RMS: every registered source (NaN: not run) and est
    **{f"f_err_{source_token(src)}_rms_N": "float64" for src in (*ESTIMATORS, "est")},
    **{f"infeasible_{check}_frames": "Int64" for check in ("unilateral", "cone", "cop", "torque", "velocity")},
    **{f"jumps_{cls}": "Int64" for cls in JUMP_CLASSES},  # classified frame-to-frame jumps
    "log_events": "Int64",  # events recorded in the log (contact switches, pushes, ...)
    "replay_wall_s": "float64",
    "replay_frames_per_s": "float64",
    "error": "string",  # one line naming the file (None when ok)
    "error_type": "string",
    "path": "string",
}


@dataclass(frozen=True)
class BatchConfig:
    """How to run a batch.

    - ``out_dir``: outputs go to ``out_dir/<log name>/``, the combined summary to ``out_dir/summary.*``.
    - ``replay``: the :class:`ReplayConfig` every log is replayed with.
    - ``engine``: ``"process"`` or ``"ray"``; ``workers``: parallel replays (``None``: the CPU count;
      capped at the number of logs to replay). With ``ray_address`` (an existing cluster, or ``"auto"``)
      the cluster's CPUs decide, so ``workers`` must be ``None``.
    - ``rrd``: also write a Rerun recording per log; ``force``: replay logs whose outputs are up to date.
    """

    out_dir: Path
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    engine: str = "process"
    workers: int | None = None
    ray_address: str | None = None
    rrd: bool = False
    force: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.engine not in ENGINES:
            raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.workers is not None and not (isinstance(self.workers, int) and self.workers >= 1):
            raise InputError(f"workers must be a positive int, got {self.workers!r}")
        if self.ray_address is not None:
            if self.engine != "ray":
                raise InputError("--ray-address needs --engine ray")
            if not self.ray_address:
                raise InputError("--ray-address must not be empty (use 'auto' for a cluster started on this machine)")
            if self.workers is not None:
                raise InputError("--workers does not apply to --ray-address: the cluster's CPUs decide")
        if not isinstance(self.replay, ReplayConfig):
            raise InputError(f"replay must be a ReplayConfig, got {type(self.replay).__name__}")
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise InputError(f"{self.out_dir}: the output directory is a file")


@dataclass(frozen=True)
class LogJob:
    """One unit of work: replay ``log`` with ``config``, outputs in ``out_dir`` (picklable, no state)."""

    log: Path
    out_dir: Path
    config: ReplayConfig
    rrd: bool = False

    @property
    def name(self) -> str:
        return self.log.stem

    def outputs(self) -> dict[str, Path]:
        """``table``, ``summary``, ``rrd`` paths (the names ``fbid replay`` would choose in ``out_dir``)."""
        return default_outputs(self.log, self.out_dir)


@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_batch` did. ``rows``: the combined summary (:data:`SUMMARY_COLUMNS`, input order)."""

    rows: pd.DataFrame
    out_dir: Path
    engine: str
    workers: int  # parallel replays actually used (0: nothing needed replaying)
    wall_s: float  # the whole batch, engine start-up included
    startup_s: float  # starting the engine: pool creation, or ray.init (0 if it was running or not needed)
    summary_parquet: Path
    summary_md: Path

    @property
    def n_logs(self) -> int:
        return len(self.rows)

    @property
    def n_failed(self) -> int:
        return int((self.rows["status"] == "error").sum())

    @property
    def n_skipped(self) -> int:
        return int(self.rows["skipped"].sum())

    @property
    def n_replayed(self) -> int:
        return self.n_logs - self.n_failed - self.n_skipped

    @property
    def failed(self) -> pd.DataFrame:
        return self.rows[self.rows["status"] == "error"]


# ---------------------------------------------------------------------------- inputs
def find_logs(inputs: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The logs named by ``inputs``: files, directories (their ``*.mcap`` and ``*.bag`` files and rosbag2 folders),
    rosbag2 folders and glob patterns (``**`` recurses).

    Order: as given, each directory or pattern sorted; duplicates (same resolved file) kept once.
    :class:`InputError` for an input that names nothing, so a typo does not pass as an empty batch.
    """
    if not inputs:
        raise InputError("no logs given: name .mcap files, directories or glob patterns")
    found: list[Path] = []
    for item in inputs:
        text = os.fspath(item)
        p = Path(text)
        if p.is_dir() and (p / "metadata.yaml").is_file():  # a rosbag2 folder is one log
            matches = [p]
        elif p.is_dir():
            matches = sorted(x for x in p.iterdir() if (x.is_file() and x.suffix in (".mcap", ".bag"))
                             or (x.is_dir() and (x / "metadata.yaml").is_file()))
            if not matches:
                raise InputError(f"{p}: the directory has no .mcap files (nor .bag files or rosbag2 folders)")
        elif p.is_file():
            matches = [p]
        elif any(c in text for c in "*?["):
            import glob

            matches = sorted(Path(m) for m in glob.glob(text, recursive=True)
                             if Path(m).is_file() or (Path(m) / "metadata.yaml").is_file())
            if not matches:
                raise InputError(f"no file matches {text!r}")
        else:
            raise InputError(f"{p}: no such file or directory")
        found.extend(matches)
    seen: set[Path] = set()
    logs: list[Path] = []
    for p in found:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            logs.append(p)
    return logs


def _jobs(logs: Sequence[Path], config: BatchConfig) -> list[LogJob]:
    by_name: dict[str, list[Path]] = {}
    for p in logs:
        by_name.setdefault(p.stem, []).append(p)
    clashes = {n: ps for n, ps in by_name.items() if len(ps) > 1}
    if clashes:
        n, ps = next(iter(clashes.items()))
        raise InputError(f"logs share the name {n!r} (outputs go to {config.out_dir}/<log name>/): "
                         + ", ".join(map(str, ps)) + "; rename one or run them as separate batches")
    return [LogJob(p, config.out_dir / p.stem, config.replay, config.rrd) for p in logs]


# ---------------------------------------------------------------------------- the per-log function
def replay_options(config: ReplayConfig) -> dict[str, Any]:
    """The replay options that change a log's results (``batch_frames`` does not), as plain JSON values."""
    opts = {
        "weights": dict(config.weights) if config.weights is not None else None,
        "model_mass_scale": config.model_mass_scale,
        "contacts": config.contacts,
        "truth_contact_threshold_N": config.truth_contact_threshold_N,
        "jumps": config.jumps,
        "thresholds": asdict(config.thresholds),
        "robot": config.robot.to_json(),
        "force_estimators": list(config.force_estimators),
        "force_cutoff_hz": config.force_cutoff_hz,
        "mu": config.mu,
        "feasibility": config.feasibility,
    }
    return json.loads(json.dumps(opts))


def _error_message(log: Path, err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    if not isinstance(err, FbidError):
        text = f"unexpected {type(err).__name__}: {text}"
    if str(log) not in text:
        text = f"{log}: {text}"
    return text


def _row(log: Path, **values: Any) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS)
    row.update(log=log.stem, path=str(log), skipped=False)
    row.update(values)
    return row


def error_row(log: Path, message: str, error_type: str) -> dict[str, Any]:
    """The summary row of a log that could not be replayed."""
    return _row(log, status="error", error=message, error_type=error_type)


def summary_row(log: Path, summary: Mapping[str, Any], *, skipped: bool = False) -> dict[str, Any]:
    """The summary row of a replayed log, from :func:`run_replay`'s summary dict (or its JSON)."""
    rms = summary.get("contact_force_error_rms_N") or {}
    jumps = summary.get("jump_events") or {}
    replay = summary.get("replay") or {}
    return _row(
        log,
        status="ok",
        skipped=skipped,
        robot=summary.get("robot"),
        scenario=summary.get("scenario"),
        controller=summary.get("controller"),
        duration_s=summary.get("duration_s"),
        frames=summary.get("frames"),
        tau_ff_max_error_Nm=summary.get("tau_ff_max_error_Nm"),
        force_estimator=summary.get("force_estimator"),
        **{f"f_err_{source_token(src)}_rms_N": rms.get(src) for src in (*ESTIMATORS, "est")},
        **_infeasible_frames(summary),
        **{f"jumps_{cls}": jumps.get(cls) for cls in JUMP_CLASSES},
        log_events=sum((summary.get("log_events") or {}).values()),
        replay_wall_s=replay.get("wall_s"),
        replay_frames_per_s=replay.get("frames_per_s"),
    )


def _infeasible_frames(summary: Mapping[str, Any]) -> dict[str, int | None]:
    """Frames violating each check (force checks: of the replay's estimate ``est``), from the summary."""
    feas = summary.get("feasibility") or {}
    checks = feas.get("checks") or {}
    est = summary.get("force_estimator")
    out: dict[str, int | None] = {}
    for check in ("unilateral", "cone", "cop", "torque", "velocity"):
        entry = checks.get(check if check in ("torque", "velocity") else f"{check}:{est}")
        out[f"infeasible_{check}_frames"] = None if entry is None else entry.get("frames_violated")
    return out


def replay_log_job(job: LogJob) -> dict[str, Any]:
    """Replay one log (the function every engine runs): write its outputs, return its summary row.

    Never raises for a bad log: any :class:`Exception` becomes an ``error`` row (and ``error.txt`` in
    the log's output directory, with the traceback when the error is not one of ours). The summary JSON
    is :func:`run_replay`'s plus ``batch.replay_options``, and it is written last: its presence, newer
    than the log, marks the log's outputs complete.
    """
    outs = job.outputs()
    try:
        summary = run_replay(job.log, job.config, table=outs["table"], rrd=outs["rrd"] if job.rrd else None)
        summary["batch"] = {"replay_options": replay_options(job.config)}
        write_text_atomic(outs["summary"],
                           json.dumps(summary, indent=2, default=json_default, allow_nan=False))
        (job.out_dir / ERROR_FILE).unlink(missing_ok=True)
        return summary_row(job.log, summary)
    except Exception as err:  # a log's failure is data: reported in its row, the batch goes on
        message = _error_message(job.log, err)
        detail = "" if isinstance(err, FbidError) else "\n\n" + traceback.format_exc()
        try:
            write_text_atomic(job.out_dir / ERROR_FILE, message + detail + "\n")
        except (OSError, OutputError) as werr:
            why = getattr(werr, "strerror", None) or werr
            message += f" (and {job.out_dir / ERROR_FILE} could not be written: {why})"
        return error_row(job.log, message, type(err).__name__)


def up_to_date_summary(job: LogJob) -> dict[str, Any] | None:
    """The earlier summary of ``job`` if its outputs are complete, newer than the log and made with the
    same replay options (else ``None``: the log needs replaying)."""
    outs = job.outputs()
    needed = [outs["table"], outs["summary"]] + ([outs["rrd"]] if job.rrd else [])
    try:
        log_mtime = job.log.stat().st_mtime_ns
        if any(p.stat().st_mtime_ns <= log_mtime for p in needed):
            return None
        summary = json.loads(outs["summary"].read_text(encoding="utf-8"))
    except (OSError, ValueError):  # missing or unreadable outputs: replay
        return None
    if not isinstance(summary, dict):
        return None
    if (summary.get("batch") or {}).get("replay_options") != replay_options(job.config):
        return None
    return summary


def _remove_parts(out_dir: Path) -> None:
    """Remove the ``.part`` files a stopped replay left in its own output directory (and the directory
    if that leaves it empty)."""
    if out_dir.is_dir():
        for p in out_dir.glob("*.part"):
            p.unlink(missing_ok=True)
        if not any(out_dir.iterdir()):
            out_dir.rmdir()


