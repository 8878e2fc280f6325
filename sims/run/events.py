"""Contact events of a run from the controller's stance belief and the plant's ground truth: slips, stumbles.

:class:`ContactMonitor` works for any robot (feet and their contact points by name); the runner calls
it once per control frame with the ground-truth force and position of every contact point. :class:`Episodes` turns a
per-frame condition (a joint's torque clamped, the controller leaving eq 15) into start and end events.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ContactEventCriteria", "ContactMonitor", "Episodes"]


@dataclass(frozen=True)
class ContactEventCriteria:
    """When a foot slips or stumbles (any robot; thresholds in SI units).

    - slip: a foot the controller believes in contact (stance) that touches the ground (ground-truth
      force above ``contact_fraction`` of the robot's weight) moves horizontally more than
      ``slip_distance_m`` from where it first touched in this stance phase, or faster than
      ``slip_speed_mps`` on average over the last ``slip_window_s`` of continuous touch while its
      ground force is at the edge of the friction cone (``|f_t| >= friction_fraction mu f_n``): the
      elastic give of the penalty ground's stiction spring, ``df_t / k_t``, moves a stance foot by
      up to 1.5 mm in 0.1 s inside the cone, so speed alone does not tell sliding from it;
    - stumble: a foot the controller believes in swing touches the ground (or an obstacle) more than
      ``liftoff_grace_s`` after lift-off (reason ``early_contact`` if it had left the ground, else
      ``dragging``), but not within ``touchdown_window_s`` of its planned touch-down (a normal,
      slightly early landing: the compliant ground and legs let the body sit a few mm below the
      plan; measured 30 ms early for the quadruped's crawl).

    Each is reported at most once per foot and stance/swing phase.
    """

    slip_distance_m: float = 0.01
    slip_speed_mps: float = 0.015
    slip_window_s: float = 0.1
    contact_fraction: float = 0.01
    friction_fraction: float = 0.95
    liftoff_grace_s: float = 0.05
    touchdown_window_s: float = 0.05


class ContactMonitor:
    """Detects slips and stumbles from the stance belief and the ground truth, one foot at a time."""

    def __init__(self, feet: Mapping[str, Sequence[str]], point_names: Sequence[str], weight_N: float,
                 friction: float, criteria: ContactEventCriteria) -> None:
        index = {n: i for i, n in enumerate(point_names)}
        self.criteria = criteria
        self.friction = friction
        self.feet = {f: [index[p] for p in pts] for f, pts in feet.items()}
        self.threshold_N = criteria.contact_fraction * weight_N
        self._state: dict[str, dict[str, Any]] = {}

    def update(self, t: float, stance: Sequence[str], stance_soon: Sequence[str], force: np.ndarray,
               position: np.ndarray) -> list[tuple[str, dict[str, Any]]]:
        """Events of this control instant ``t`` (s): ``(kind, detail)`` with ``kind`` "slip" or "stumble".

        ``stance`` is the controller's contact belief now, ``stance_soon`` the motion's a
        ``touchdown_window_s`` later; ``force`` and ``position`` (P, 3) are the ground truth per point.
        """
        c = self.criteria
        out: list[tuple[str, dict[str, Any]]] = []
        F, X = force.tolist(), position.tolist()  # scalar math: a few feet, called every frame
        for foot, idx in self.feet.items():
            in_stance = foot in stance
            st = self._state.get(foot)
            if st is None or st.stance != in_stance:
                st = self._state[foot] = _FootPhase(in_stance, t)
            if st.flagged:
                continue
            f_N = sum(math.sqrt(F[i][0] ** 2 + F[i][1] ** 2 + F[i][2] ** 2) for i in idx)
            touching = f_N > self.threshold_N
            x = sum(X[i][0] for i in idx) / len(idx)
            y = sum(X[i][1] for i in idx) / len(idx)
            if in_stance:
                if not touching:
                    st.track.clear()
                    continue
                if st.anchor is None:
                    st.anchor = (x, y)
                disp = math.hypot(x - st.anchor[0], y - st.anchor[1])
                track = st.track
                track.append((t, x, y))
                while t - track[0][0] > c.slip_window_s + 1e-9:
                    track.popleft()
                t_old, x_old, y_old = track[0]
                speed = 0.0
                if t - t_old >= c.slip_window_s - 1e-9:
                    speed = math.hypot(x - x_old, y - y_old) / (t - t_old)
                fx = sum(F[i][0] for i in idx)
                fy = sum(F[i][1] for i in idx)
                fz = sum(F[i][2] for i in idx)
                sliding = math.hypot(fx, fy) >= c.friction_fraction * self.friction * fz  # at the cone's edge
                sustained = speed > c.slip_speed_mps and sliding
                if disp > c.slip_distance_m or sustained:
                    st.flagged = True
                    out.append(("slip", {"foot": foot, "reason": "displacement" if disp > c.slip_distance_m else
                                         "speed", "displacement_m": disp, "speed_mps": speed,
                                         "stance_time_s": t - st.t0}))
            else:
                if not touching:
                    st.airborne = True
                    continue
                if foot in stance_soon or t - st.t0 <= c.liftoff_grace_s:
                    continue
                st.flagged = True
                out.append(("stumble", {"foot": foot, "reason": "early_contact" if st.airborne else "dragging",
                                        "swing_time_s": t - st.t0, "force_N": f_N,
                                        "height_m": sum(X[i][2] for i in idx) / len(idx)}))
        return out


class _FootPhase:
    """One foot's stance or swing phase, as the monitor tracks it."""

    __slots__ = ("airborne", "anchor", "flagged", "stance", "t0", "track")

    def __init__(self, stance: bool, t0: float) -> None:
        self.stance = stance
        self.t0 = t0
        self.flagged = False  # an event was reported in this phase
        self.anchor: tuple[float, float] | None = None  # where the stance foot first touched (x, y)
        self.track: deque[tuple[float, float, float]] = deque()  # touching samples (t, x, y) of the last window
        self.airborne = False  # the swing foot has been off the ground


class Episodes:
    """Episodes of a per-key condition as ``<kind>_start`` / ``<kind>_end`` events (the torque clamp of each joint,
    the controller's departures from eq 15): :meth:`update` once per control frame with which keys hold and a value
    per key (its peak magnitude over the episode is reported at the end)."""

    def __init__(self, kind: str, keys: Sequence[str], dt_s: float) -> None:
        self.kind, self.keys, self.dt_s = kind, tuple(keys), dt_s
        self._open: dict[int, dict[str, Any]] = {}

    def update(self, active: Sequence[bool] | np.ndarray, values: Sequence[float] | np.ndarray,
               start_detail: Mapping[int, Mapping[str, Any]] | None = None) -> list[tuple[str, dict[str, Any]]]:
        """The events of this frame: a start for each key that begins to hold, an end for each that stops."""
        out: list[tuple[str, dict[str, Any]]] = []
        for i, key in enumerate(self.keys):
            on = bool(active[i])
            ep = self._open.get(i)
            if on and ep is None:
                self._open[i] = {"frames": 1, "peak": abs(float(values[i]))}
                out.append((f"{self.kind}_start", {"name": key, "value": float(values[i]),
                                                   **dict((start_detail or {}).get(i, {}))}))
            elif on:
                ep["frames"] += 1
                ep["peak"] = max(ep["peak"], abs(float(values[i])))
            elif ep is not None:
                del self._open[i]
                out.append((f"{self.kind}_end", {"name": key, "duration_s": ep["frames"] * self.dt_s,
                                                 "peak": ep["peak"]}))
        return out

    def close(self) -> list[tuple[str, dict[str, Any]]]:
        """End events of the episodes still open (the run's end)."""
        return self.update([False] * len(self.keys), [0.0] * len(self.keys))
