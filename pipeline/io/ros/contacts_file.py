"""A user's contact file: which feet touch the ground, by time (CSV).

::

    t_s,l_foot,r_foot          # or t_ns; one column per foot (its name), 1/0 (or true/false)
    1700000000.000,1,1
    1700000000.750,1,0

A row holds until the next one (zero-order hold); before the first row no foot touches. The times are those of
the log's header stamps (seconds or integer nanoseconds). Errors name the file, the line and the column.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...errors import InputError

__all__ = ["read_contacts_file"]

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def read_contacts_file(path: str | Path, feet: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns (K,), flags (K, n_feet))`` of a contacts file, rows in time order, columns in ``feet`` order."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read the contacts file: {getattr(err, 'strerror', None) or err}") from err
    if not rows:
        raise InputError(f"{path}: the contacts file is empty")
    head = [c.strip() for c in rows[0]]
    if not head or head[0] not in ("t_s", "t_ns"):
        raise InputError(f"{path}: the first column must be t_s or t_ns, got {head[:1]}")
    missing = [ft for ft in feet if ft not in head]
    if missing:
        raise InputError(f"{path}: no column for the feet {missing}; its columns: {head}")
    cols = [head.index(ft) for ft in feet]
    t: list[int] = []
    flags: list[list[bool]] = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            stamp = int(row[0]) if head[0] == "t_ns" else round(float(row[0]) * 1e9)
        except ValueError:
            raise InputError(f"{path}:{line}: {head[0]} {row[0]!r} is not a number") from None
        vals = []
        for c in cols:
            cell = row[c].strip().lower() if c < len(row) else ""
            if cell not in _TRUE | _FALSE:
                raise InputError(f"{path}:{line}: column {head[c]!r} must be 1/0 or true/false, got {cell!r}")
            vals.append(cell in _TRUE)
        if t and stamp <= t[-1]:
            raise InputError(f"{path}:{line}: times must increase ({stamp} ns after {t[-1]} ns)")
        t.append(stamp)
        flags.append(vals)
    if not t:
        raise InputError(f"{path}: the contacts file has no rows")
    return np.array(t, dtype=np.int64), np.array(flags, dtype=bool)
