"""Where replayed frames go: sinks receive arrays (:class:`~pipeline.io.source.FrameBatch`,
:class:`~.result.FrameResult`), never table columns to parse back.

A sink is built for one replay (``factory(ctx, path)``), gets every batch (``add``) and, once the last frame is
replayed, the end of the replay and the summary (``close``); ``abort`` on any error before that. Outputs are
written as ``<name>.part`` and renamed when complete (:mod:`pipeline.io.files`). The outputs of ``fbid
replay`` are the registered :data:`OUTPUTS` (a live Rerun stream is a sink too, :mod:`pipeline.viz.live`); adding
one is a new sink and one entry.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..io.files import part_path, publish, remove, writing
from ..io.source import FrameBatch
from .columns import table
from .context import ReplayContext
from .result import FrameResult
from .summary import ReplayEnd, json_default

__all__ = ["OUTPUTS", "Output", "ParquetTableSink", "Sink", "SummaryJsonSink"]


class Sink(Protocol):
    """A consumer of replayed batches."""

    def add(self, batch: FrameBatch, result: FrameResult) -> None: ...

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None: ...

    def abort(self) -> None: ...


#: Rows per Parquet row group: batches are gathered to this many rows before a row group is written. The writer
#: keeps ~0.87 kB of metadata per column and row group until it closes (measured with pyarrow 26: 113 kB per row
#: group of the biped's 131 columns, with or without statistics and dictionaries), so a row group per 2048-frame
#: batch grew a replay by ~17 MB per 10 minutes of log (100 MB an hour); the rows held cost ~1 kB per frame
#: (~17 MB), the same for any log length.
ROW_GROUP_ROWS = 16384


class ParquetTableSink:
    """The per-frame table (:mod:`.columns`) streamed to a zstd Parquet file, in row groups of
    :data:`ROW_GROUP_ROWS` rows."""

    def __init__(self, ctx: ReplayContext, path: Path) -> None:
        self.ctx, self.path, self.part = ctx, path, part_path(path)
        self._writer: Any = None
        self._held: list[Any] = []  # Arrow tables not yet written
        self._held_rows = 0

    def add(self, batch: FrameBatch, result: FrameResult) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = pa.Table.from_pandas(table(self.ctx.log.joint_names, self.ctx.feet, batch, result, self.ctx.moment_feet),
                                    preserve_index=False)
        if self._writer is None:  # at the first batch: an unwritable path fails before the replay goes on
            with writing(self.path):
                self.part.parent.mkdir(parents=True, exist_ok=True)
                self._writer = pq.ParquetWriter(self.part, rows.schema, compression="zstd")
        self._held.append(rows)
        self._held_rows += rows.num_rows
        if self._held_rows >= ROW_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        import pyarrow as pa

        if not self._held:
            return
        rows = pa.concat_tables(self._held)
        self._held, self._held_rows = [], 0
        with writing(self.path):
            self._writer.write_table(rows, row_group_size=rows.num_rows)

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None:
        self._flush()
        if self._writer is not None:
            with writing(self.path):
                self._writer.close()
            self._writer = None
            publish(self.part, self.path)

    def abort(self) -> None:
        self._held, self._held_rows = [], 0
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
        remove(self.part)


class SummaryJsonSink:
    """The summary dict as JSON (written at the end)."""

    def __init__(self, ctx: ReplayContext, path: Path) -> None:
        self.path, self.part = path, part_path(path)

    def add(self, batch: FrameBatch, result: FrameResult) -> None:
        return None

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None:
        with writing(self.path):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.part.write_text(json.dumps(summary, indent=2, default=json_default, allow_nan=False))
        publish(self.part, self.path)

    def abort(self) -> None:
        remove(self.part)


def _rerun_sink(ctx: ReplayContext, path: Path) -> Sink:
    from ..viz.rerun import RerunSink  # only a replay asked for a recording imports rerun

    return RerunSink(ctx, path)


def _mcap_sink(ctx: ReplayContext, path: Path) -> Sink:
    from .mcap_sink import McapResultsSink

    return McapResultsSink(ctx, path)


@dataclass(frozen=True)
class Output:
    """An output kind of ``fbid replay``: file suffix, what it is (for messages), the sink that writes it."""

    suffix: str
    what: str
    factory: Callable[[ReplayContext, Path], Sink]


#: In the order the outputs are checked (and their sinks built and closed: the recording first, the summary last).
OUTPUTS: dict[str, Output] = {
    "rrd": Output(".rrd", "Rerun recording", _rerun_sink),
    "mcap": Output(".mcap", "results MCAP", _mcap_sink),
    "table": Output(".parquet", "table", ParquetTableSink),
    "summary": Output(".json", "summary", SummaryJsonSink),
}
