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

import numpy as np

from ..io.files import part_path, publish, remove, writing
from ..io.source import FrameBatch
from .columns import table_columns
from .context import ReplayContext
from .result import FrameResult
from .summary import ReplayEnd, json_default

__all__ = ["OUTPUTS", "Output", "ParquetTableSink", "Sink", "SummaryJsonSink"]


class Sink(Protocol):
    """A consumer of replayed batches."""

    def add(self, batch: FrameBatch, result: FrameResult) -> None: ...

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None: ...

    def abort(self) -> None: ...


#: Rows per Parquet row group. The writer keeps ~0.87 kB of metadata per column and row group until it closes
#: (measured with pyarrow 26: 113 kB per row group of the biped's 131 columns, with or without statistics and
#: dictionaries), so a row group per 2048-frame batch grew a replay by ~17 MB per 10 minutes of log (100 MB an
#: hour); at 16384 rows it is ~2 MB per 10 minutes. The rows waiting for their row group are held in one buffer
#: of this many rows (~1 kB a frame, ~17 MB), allocated at the first batch and reused.
ROW_GROUP_ROWS = 16384


def dictionary_columns(schema: Any) -> list[str]:
    """The columns worth dictionary encoding: all but the floating-point ones. A float column's 16384 values are
    mostly distinct, so its dictionary (which Parquet keeps up to 1 MB a column chunk) only adds the indices: on
    the stepping log's table, dictionaries on every column gave a 70 % larger file (63.2 against 37.1 MB for 98k
    frames) written 2.2x slower (106 against 48 ms a row group) than dictionaries on the others only."""
    import pyarrow as pa

    return [f.name for f in schema if not pa.types.is_floating(f.type)]


class _RowGroupBuffer:
    """The next row group's rows: one block per column dtype, allocated once and refilled after every write.

    Gathering each batch's Arrow table until a row group was full (a fresh ~2 MB of columns a batch, freed at the
    row group's write) left the replay's peak RSS climbing for the first ~15 batches and drifting after, as the
    freed blocks and the next batches' arrays fragmented the heap: it was 6-8 % higher for a 10-minute log than for
    a 1-minute one (``make bench``). A buffer allocated once holds the same rows in the same pages for any length.
    The file is the one ``pa.Table.from_pandas`` gave (the first batch's schema, pandas metadata included; NaN
    written as null).
    """

    def __init__(self, schema: Any, cols: dict[str, np.ndarray], rows: int) -> None:
        self.schema, self.rows, self.n = schema, rows, 0
        self.names = tuple(cols)
        self.dtypes = tuple(np.asarray(v).dtype for v in cols.values())
        kinds = list(dict.fromkeys(self.dtypes))
        blocks = {dt: np.empty((self.dtypes.count(dt), rows), dtype=dt) for dt in kinds}
        seen = dict.fromkeys(kinds, 0)
        self.columns: list[np.ndarray] = []  # column j's rows: a contiguous row of its dtype's block
        for dt in self.dtypes:
            self.columns.append(blocks[dt][seen[dt]])
            seen[dt] += 1

    def put(self, path: Path, cols: dict[str, np.ndarray], start: int) -> int:
        """Copies rows ``start:`` of ``cols`` in, as many as fit; returns how many."""
        if tuple(cols) != self.names:
            raise ValueError(f"{path}: a batch's table columns differ from the first batch's")
        values = list(cols.values())
        count = min(self.rows - self.n, len(values[0]) - start)
        for j, (column, value) in enumerate(zip(self.columns, values, strict=True)):
            if value.dtype != self.dtypes[j]:
                raise ValueError(f"{path}: table column {self.names[j]} changed dtype from {self.dtypes[j]} to "
                                 f"{value.dtype}")
            column[self.n:self.n + count] = value[start:start + count]
        self.n += count
        return count

    @property
    def full(self) -> bool:
        return self.n == self.rows

    def take(self) -> Any:
        """The held rows as an Arrow table (views of the buffer: write it before the next :meth:`put`); empties
        the buffer."""
        import pyarrow as pa

        n, self.n = self.n, 0
        arrays = [pa.array(column[:n], type=field.type, from_pandas=True)
                  for column, field in zip(self.columns, self.schema, strict=True)]
        return pa.Table.from_arrays(arrays, schema=self.schema)


class ParquetTableSink:
    """The per-frame table (:mod:`.columns`) streamed to a zstd Parquet file, in row groups of
    :data:`ROW_GROUP_ROWS` rows (the last holds the rest)."""

    def __init__(self, ctx: ReplayContext, path: Path) -> None:
        self.ctx, self.path, self.part = ctx, path, part_path(path)
        self._writer: Any = None
        self._buffer: _RowGroupBuffer | None = None

    def add(self, batch: FrameBatch, result: FrameResult) -> None:
        cols = table_columns(self.ctx.log.joint_names, self.ctx.feet, batch, result, self.ctx.moment_feet)
        frames = len(batch.t_ns)
        if self._buffer is None:  # at the first batch: an unwritable path fails before the replay goes on
            import pandas as pd
            import pyarrow as pa
            import pyarrow.parquet as pq

            schema = pa.Schema.from_pandas(pd.DataFrame(cols), preserve_index=False)
            with writing(self.path):
                self.part.parent.mkdir(parents=True, exist_ok=True)
                self._writer = pq.ParquetWriter(self.part, schema, compression="zstd",
                                                use_dictionary=dictionary_columns(schema))
            self._buffer = _RowGroupBuffer(schema, cols, ROW_GROUP_ROWS)
        start = 0
        while start < frames:
            start += self._buffer.put(self.path, cols, start)
            if self._buffer.full:
                self._flush()

    def _flush(self) -> None:
        if self._buffer is None or self._buffer.n == 0:
            return
        rows = self._buffer.n
        with writing(self.path):
            self._writer.write_table(self._buffer.take(), row_group_size=rows)

    def close(self, end: ReplayEnd, summary: dict[str, Any]) -> None:
        self._flush()
        if self._writer is not None:
            with writing(self.path):
                self._writer.close()
            self._writer = None
            publish(self.part, self.path)

    def abort(self) -> None:
        self._buffer = None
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
