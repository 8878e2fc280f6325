"""Least-squares data of any length in constant memory: the triangular factor of the stacked rows.

For rows ``[A | b]`` stacked over frames, the factor ``R`` of their QR decomposition, ``[A | b] = Q R``, keeps
everything a least-squares fit needs: ``|A x - b|^2 = |R[:, :-1] x - R[:, -1]|^2`` for every ``x``. Rows are buffered
and folded in (``R <- qr([R; rows])``: Householder QR, backward stable, never the normal equations, whose condition is
the square) once :data:`BUFFER_ROWS` are waiting; factors of disjoint row sets merge the same way
(:meth:`RowFactor.merged`), so a time block can be left out of a fit (the jackknife of :mod:`.solve`).

These QRs are small (a few thousand rows, a few hundred columns): a multi-threaded BLAS is slower on them than one
thread, and far slower on a loaded machine (measured: 2763 x 203, 0.08 s on one thread, 2.0 s on two threads with
the two cores busy), so they run with one BLAS thread (``threadpoolctl``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

__all__ = ["BUFFER_ROWS", "RowFactor", "qr_r"]

BUFFER_ROWS = 4096  # rows waiting before they are folded into R


def qr_r(stack: np.ndarray) -> np.ndarray:
    """``R`` of the QR decomposition of ``stack`` (one BLAS thread: see the module docstring)."""
    with threadpool_limits(limits=1, user_api="blas"):
        return np.asarray(np.linalg.qr(stack, mode="r"))


@dataclass
class RowFactor:
    """The factor of the rows added so far (module docstring) and how many there were."""

    width: int
    rows: int = 0
    _R: np.ndarray = field(init=False, repr=False)
    _pending: list[np.ndarray] = field(default_factory=list, repr=False)
    _n_pending: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self._R = np.zeros((0, self.width))

    def add(self, rows: np.ndarray) -> None:
        """Append ``rows (k, width)``."""
        if len(rows) == 0:
            return
        self._pending.append(np.asarray(rows, dtype=float))
        self._n_pending += len(rows)
        self.rows += len(rows)
        if self._n_pending >= BUFFER_ROWS:
            self._fold()

    def _fold(self) -> None:
        if self._pending:
            self._R = qr_r(np.concatenate([self._R, *self._pending]))
            self._pending, self._n_pending = [], 0

    @property
    def R(self) -> np.ndarray:
        """``((<= width), width)``: ``|A x - b|^2 = |R[:, :-1] x - R[:, -1]|^2``."""
        self._fold()
        return self._R

    @classmethod
    def merged(cls, parts: Iterable[RowFactor], width: int) -> RowFactor:
        """The factor of the union of ``parts``' rows."""
        out = cls(width)
        used = [p for p in parts if p.rows]
        if used:
            out._R = qr_r(np.concatenate([p.R for p in used]))
            out.rows = sum(p.rows for p in used)
        return out

    def sum_squares(self, x: np.ndarray) -> float:
        """``|A x - b|^2`` of the rows added, for ``x (width - 1,)``."""
        R = self.R
        r = R[:, :-1] @ x - R[:, -1]
        return float(r @ r)

    def rms(self, x: np.ndarray) -> float:
        """Root mean square of ``A x - b`` over the rows (NaN without rows)."""
        return float(np.sqrt(self.sum_squares(x) / self.rows)) if self.rows else float("nan")
