"""Batches with context: each batch of a streamed log together with the frames just before and after it.

A filter over time (the smoothing differentiator, the momentum estimator, a forward difference) needs, for the
frames of one batch, samples of the neighbouring batches. :func:`windows` streams the log's batches with that
context so that a streamed replay computes exactly what the whole log in one batch would (memory: one batch plus
the context). The context of each side is at least ``frames`` frames and at least every frame within
``seconds`` of the batch's first (last) stamp, limited by the log's ends.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..io.source import FrameBatch

__all__ = ["BatchWindow", "ContextSpan", "concat_batches", "slice_batch", "windows"]

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class ContextSpan:
    """How much context one side of a batch needs: ``frames`` frames and every frame within ``seconds``."""

    frames: int = 0
    seconds: float = 0.0

    def __post_init__(self) -> None:
        if self.frames < 0 or not (math.isfinite(self.seconds) and self.seconds >= 0):
            raise ValueError(f"context needs frames >= 0 and seconds >= 0, got {self.frames}, {self.seconds}")

    @property
    def ns(self) -> int:
        return math.ceil(self.seconds * NS_PER_S)

    def union(self, other: ContextSpan) -> ContextSpan:
        return ContextSpan(max(self.frames, other.frames), max(self.seconds, other.seconds))


@dataclass(frozen=True)
class BatchWindow:
    """A batch and its context: ``frames`` are consecutive frames of the log, the batch is
    ``frames[start : start + batch.n_frames]``."""

    batch: FrameBatch
    frames: FrameBatch
    start: int

    @property
    def at(self) -> np.ndarray:
        """``(F,)`` indices of the batch's frames in :attr:`frames`."""
        return np.arange(self.start, self.start + self.batch.n_frames)

    @classmethod
    def alone(cls, batch: FrameBatch) -> BatchWindow:
        """A batch without context (the whole log, or a test's frames)."""
        return cls(batch, batch, 0)


def slice_batch(b: FrameBatch, sl: slice) -> FrameBatch:
    """Frames ``sl`` of ``b`` (every array field sliced on its frame axis)."""
    values: dict[str, Any] = {f.name: (None if (x := getattr(b, f.name)) is None else x[sl])
                              for f in fields(FrameBatch)}
    return FrameBatch(**values)


def concat_batches(parts: Iterable[FrameBatch]) -> FrameBatch:
    """Consecutive batches as one (a field is None if it is None in any part)."""
    parts = [p for p in parts if p.n_frames]
    if len(parts) == 1:
        return parts[0]
    out: dict[str, Any] = {}
    for f in fields(FrameBatch):
        values = [getattr(p, f.name) for p in parts]
        out[f.name] = None if any(v is None for v in values) else np.concatenate(values)
    return FrameBatch(**out)


def _head(queue: list[FrameBatch], t_end: int, frames: int) -> FrameBatch | None:
    """The first frames of the queued batches: at least ``frames`` and all with ``t_ns <= t_end``."""
    taken: list[FrameBatch] = []
    count = 0
    for b in queue:
        keep = max(frames - count, int(np.searchsorted(b.t_ns, t_end, side="right")))
        keep = min(keep, b.n_frames)
        if keep:
            taken.append(slice_batch(b, slice(0, keep)))
            count += keep
        if keep < b.n_frames:
            break
    return concat_batches(taken) if taken else None


def _needs_more(queue: list[FrameBatch], t_end: int, frames: int) -> bool:
    """Whether the queue may not yet hold all of the context up to ``t_end`` and ``frames`` frames."""
    total = sum(b.n_frames for b in queue)
    return total < frames or not queue or int(queue[-1].t_ns[-1]) <= t_end


def windows(batches: Iterable[FrameBatch], before: ContextSpan = ContextSpan(),
            after: ContextSpan = ContextSpan()) -> Iterator[BatchWindow]:
    """Each batch of ``batches`` with its context (see the module docstring)."""
    source = iter(batches)
    queue: list[FrameBatch] = []  # batches read ahead, the current one first
    tail: FrameBatch | None = None  # the frames before the current batch that its context may need
    exhausted = False
    while True:
        if not queue:
            nxt = next(source, None)
            if nxt is None:
                return
            queue.append(nxt)
        cur = queue[0]
        t_end = int(cur.t_ns[-1]) + after.ns
        while not exhausted and (after.frames or after.seconds) and _needs_more(queue[1:], t_end, after.frames):
            nxt = next(source, None)
            if nxt is None:
                exhausted = True
            elif nxt.n_frames:
                queue.append(nxt)
        head = _head(queue[1:], t_end, after.frames) if (after.frames or after.seconds) else None
        before_part = None
        if tail is not None and tail.n_frames:
            t_start = int(cur.t_ns[0]) - before.ns
            first = min(int(np.searchsorted(tail.t_ns, t_start, side="left")), max(tail.n_frames - before.frames, 0))
            before_part = slice_batch(tail, slice(first, None))
        parts = [p for p in (before_part, cur, head) if p is not None]
        start = before_part.n_frames if before_part is not None else 0
        yield BatchWindow(cur, concat_batches(parts), start)
        keep = concat_batches([p for p in (before_part, cur) if p is not None])
        t_keep = int(cur.t_ns[-1]) - before.ns
        first = min(int(np.searchsorted(keep.t_ns, t_keep, side="left")), max(keep.n_frames - before.frames, 0))
        tail = slice_batch(keep, slice(first, None)) if (before.frames or before.seconds) else None
        queue.pop(0)
