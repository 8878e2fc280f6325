"""Running a replay: a source's batches through the steps into the sinks, in one pass over the log.

:func:`replay` is the loop (any :class:`~pipeline.io.source.FrameSource`, any sinks); :func:`run_replay` is what
``fbid replay`` and ``fbid batch`` call on an fbid log (outputs by file name); :func:`replay_frames` yields the
replayed batches themselves (tests, benchmarks, notebooks).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from ..errors import InputError
from ..io.fbid_source import FbidLogSource
from ..io.files import writing
from ..io.reader import LogReader
from ..io.source import FrameBatch, FrameSource
from .columns import table
from .config import ReplayConfig
from .context import ReplayContext
from .continuity import Continuity
from .estimators import context_spans
from .feasibility import FeasibilityEpisodes
from .result import FrameResult, JumpEvents
from .sinks import OUTPUTS, Sink
from .sources import open_source
from .steps import replay_batch
from .summary import ReplayEnd, SummaryAccumulator
from .window import windows

if TYPE_CHECKING:
    from ..viz.live import LiveViewer

__all__ = ["ReplayedBatch", "default_outputs", "replay", "replay_frames", "run_replay"]

DEFAULT_CONFIG = ReplayConfig()


@dataclass(frozen=True)
class ReplayedBatch:
    """One replayed batch: its frames, the result, and (built on demand) its table rows."""

    ctx: ReplayContext
    batch: FrameBatch
    result: FrameResult

    @property
    def table(self) -> pd.DataFrame:
        return table(self.ctx.log.joint_names, self.ctx.feet, self.batch, self.result, self.ctx.moment_feet)

    @property
    def jump_events(self) -> JumpEvents:
        return self.result.jump_events


def _source(log: FrameSource | LogReader) -> FrameSource:
    return FbidLogSource(log) if isinstance(log, LogReader) else log


def _has_truth(source: FrameSource) -> bool:
    return bool(getattr(source, "has_truth", False))


def replay_frames(
    source: FrameSource | LogReader,
    config: ReplayConfig = DEFAULT_CONFIG,
    progress: Callable[[int], None] | None = None,
    ctx: ReplayContext | None = None,
) -> Iterator[ReplayedBatch]:
    """Replay ``source`` batch by batch (an open :class:`LogReader` is read as an fbid log)."""
    source = _source(source)
    ctx = ReplayContext.build(source.context, config, _has_truth(source)) if ctx is None else ctx
    continuity = Continuity(config.thresholds) if config.jumps else None
    done = 0
    before, after = context_spans(config)
    for window in windows(source.batches(config.batch_frames), before, after):
        batch = window.batch
        result = replay_batch(ctx, window, continuity)
        done += batch.n_frames
        if progress is not None:
            progress(done)
        yield ReplayedBatch(ctx, batch, result)


def replay(
    source: FrameSource,
    config: ReplayConfig,
    sinks: Callable[[ReplayContext], Sequence[Sink]] = lambda ctx: (),
    progress: Callable[[int, int | None], None] | None = None,
) -> dict[str, Any]:
    """Replay every frame of ``source`` into the sinks ``sinks(ctx)`` builds; returns the summary dict.

    The sinks are closed (their outputs published) only when every frame is replayed; on any error they are
    aborted, so no half-written output remains. A source without frames is an :class:`InputError`.
    """
    ctx = ReplayContext.build(source.context, config, _has_truth(source))
    acc = SummaryAccumulator(ctx)
    episodes = FeasibilityEpisodes(ctx)
    total = source.frame_count if progress is not None else None
    opened: list[Sink] = []
    try:
        opened += sinks(ctx)
        jump_events: list[JumpEvents] = []
        for out in replay_frames(source, config, (lambda k: progress(k, total)) if progress else None, ctx):
            acc.add(out.batch, out.result)
            jump_events.append(out.result.jump_events)
            if out.result.feasibility is not None:
                episodes.add(out.result.t_ns, out.result.feasibility)
            for sink in opened:
                sink.add(out.batch, out.result)
        if acc.frames == 0:
            raise InputError(f"{source.context.source}: the log has no control frames to replay")
        end = ReplayEnd(source.events(), JumpEvents.concat(jump_events), list(source.damage), episodes.finish())
        summary = acc.summary(end)
        info = getattr(source, "info", None)
        if callable(info):  # a robot's log: what its replay used (topics, robot, base state, contacts)
            summary["robot_log"] = info()
        for sink in opened:
            sink.close(end, summary)
        return summary
    except BaseException:
        for sink in opened:
            sink.abort()
        raise


def default_outputs(log: Path, out_dir: Path) -> dict[str, Path]:
    stem = log.stem
    return {"table": out_dir / f"{stem}.parquet", "summary": out_dir / f"{stem}.json", "rrd": out_dir / f"{stem}.rrd"}


def _check_output(path: str | os.PathLike[str] | None, log: Path, kind: str) -> Path | None:
    if not path:
        return None
    path = Path(path)
    suffix, what = OUTPUTS[kind].suffix, OUTPUTS[kind].what
    if path.resolve() == log.resolve() or (path.exists() and log.exists() and os.path.samefile(path, log)):
        raise InputError(f"{path}: the {what} output would overwrite the input log")
    if path.suffix == ".mcap" and suffix != ".mcap":
        raise InputError(f"{path}: refusing to write the {what} to a .mcap file name")
    if path.suffix != suffix:
        raise InputError(f"{path}: the {what} file name must end in {suffix}")
    if path.is_dir():
        raise InputError(f"{path}: is a directory")
    return path


def run_replay(
    log: str | Path,
    config: ReplayConfig = DEFAULT_CONFIG,
    *,
    table: str | Path | None = None,
    summary: str | Path | None = None,
    rrd: str | Path | None = None,
    spawn: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    mcap: str | Path | None = None,
    live: LiveViewer | None = None,
) -> dict[str, Any]:
    """Replay the log ``log`` (fbid's or a robot's: :func:`~.sources.open_source`) and write the requested
    outputs; returns the summary dict.

    Outputs are written to ``<name>.part`` files and renamed only when complete, so a failure never
    leaves a half-written output (nor touches an earlier complete one). ``mcap``: the results as standard
    messages (:mod:`.mcap_sink`); ``live``: a :class:`pipeline.viz.live.LiveViewer` to stream each batch to.
    """
    log = Path(log)
    given = {"table": table, "summary": summary, "rrd": rrd, "mcap": mcap}
    paths = {kind: _check_output(given[kind], log, kind) for kind in OUTPUTS}

    def sinks(ctx: ReplayContext) -> list[Sink]:
        out: list[Sink] = []
        for kind, output in OUTPUTS.items():
            path = paths[kind]
            if path is not None:
                with writing(path):
                    if kind == "rrd":
                        path.parent.mkdir(parents=True, exist_ok=True)
                    out.append(output.factory(ctx, path))
        if live is not None:
            from ..viz.live import LiveWriter
            from ..viz.rerun import RerunSink

            out.append(RerunSink(ctx, writer=LiveWriter(live, ctx.log)))
        return out

    with open_source(log, config.robot) as source:
        result = replay(source, config, sinks, progress)
    if spawn and paths["rrd"] is not None:
        from ..viz.rerun import spawn_viewer

        spawn_viewer(paths["rrd"])
    return result
