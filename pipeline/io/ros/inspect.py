"""What a robot's ROS log holds, for ``fbid inspect``: its topics, which role each one fills and which roles are
missing, and per chosen topic the rate, the stamp jitter and the gaps (from the header stamps, the log time where
a message has none)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .bag import RosBag
from .roles import ROLE_TYPES, Role, find_roles

__all__ = ["GAP_FACTOR", "inspect_ros_log", "stamp_statistics"]

GAP_FACTOR = 3.0  # a step longer than this many median steps is a gap


def stamp_statistics(t_ns: np.ndarray) -> dict[str, Any]:
    """Rate (Hz, from the median step), jitter (standard deviation of the steps, ms), gaps (steps longer than
    :data:`GAP_FACTOR` median steps: count, the longest in ms, the first one's time) of stamps ``(N,)``."""
    if len(t_ns) < 2:
        return {"messages": len(t_ns), "rate_hz": None, "jitter_ms": None, "gaps": 0, "longest_gap_ms": None}
    dt = np.diff(np.sort(t_ns)).astype(float)
    med = float(np.median(dt))
    gaps = np.flatnonzero(dt > GAP_FACTOR * med) if med > 0 else np.zeros(0, int)
    return {
        "messages": len(t_ns),
        "rate_hz": 1e9 / med if med > 0 else None,
        "jitter_ms": float(np.std(dt)) * 1e-6,
        "gaps": int(gaps.size),
        "longest_gap_ms": float(dt[gaps].max()) * 1e-6 if gaps.size else None,
        "first_gap_at_ns": int(np.sort(t_ns)[gaps[0]]) if gaps.size else None,
        "backwards": int(np.sum(np.diff(t_ns) < 0)),
    }


def _stamps(bag: RosBag, topic: str) -> np.ndarray:
    decoder = bag.decoder(topic)
    out: list[np.ndarray] = []
    times: list[int] = []
    raws: list[bytes] = []

    def flush() -> None:
        log_t = np.asarray(times, dtype=np.int64)
        t = np.empty(len(raws), dtype=np.int64)
        for g in decoder.decode(raws):
            key = next((k for k in ("header.stamp.sec", "transforms.0.header.stamp.sec") if k in g.arrays), None)
            if key is None:
                t[g.index] = log_t[g.index]
            else:
                s = g.arrays[key].astype(np.int64) * 1_000_000_000 + g.arrays[key[:-3] + "nanosec"].astype(np.int64)
                t[g.index] = np.where(s > 0, s, log_t[g.index])
        out.append(t)
        times.clear()
        raws.clear()

    for _, lt, raw in bag.messages([topic]):
        times.append(lt)
        raws.append(raw)
        if len(raws) >= 4096:
            flush()
    if raws:
        flush()
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def inspect_ros_log(path: Path, feet: tuple[str, ...] = ()) -> dict[str, Any]:
    """The dict ``fbid inspect`` prints for a robot's log."""
    with RosBag(path) as bag:
        roles = find_roles(bag.topics, bag.source, feet)
        found = {}
        for role, t in roles.chosen.items():
            if t.name == "/robot_description" or role == Role.ROBOT_DESCRIPTION:
                found[role] = {"topic": t.name, "type": t.msgtype, "messages": t.count}
                continue
            found[role] = {"topic": t.name, "type": t.msgtype, **stamp_statistics(_stamps(bag, t.name))}
        missing = [r.value for r in Role if r not in (Role.WRENCH, Role.CONTACT) and r not in roles.chosen]
        return {
            "log": str(path), "format": bag.kind, "duration_s": bag.duration_ns * 1e-9,
            "topics": {t.name: {"type": t.msgtype, "messages": t.count} for t in bag.topics.values()},
            "roles": found, "missing": missing,
            "role_types": {r.value: list(ROLE_TYPES[r]) for r in Role},
        }
