"""Which feet touch the ground, per frame, for a log that does not say: thresholds with hysteresis on the foot
kinematics or on measured foot forces, and the switches as events.

Kinematic detection (:func:`kinematic_contacts`), for each foot ``f`` and frame, in world-aligned axes relative to
the base (no base position or linear velocity needed):

- ``height_f``: the height of the foot's lowest point (its sole vertices, or its contact point) above the lowest
  foot's: the ground is estimated from the stance feet as the height of the lowest of them;
- ``speed_f = |u_f - u_low|``: its speed relative to the lowest foot, ``u = J_f [0, omega, qd]`` (the base's linear
  velocity cancels in the difference);
- a foot touches down when ``height_f < height_on_m`` and ``speed_f < speed_on_mps`` and lifts off when
  ``height_f > height_off_m`` or ``speed_f > speed_off_mps``; in between it keeps its state (hysteresis).

Assumptions and failure modes: one foot at least touches the ground (the lowest one always counts as touching:
flight phases of running or jumping are not detected; give the log's force topics or a contacts file), and the
ground under the stance feet is level within ``height_off_m`` (stairs and boxes higher than that need force
topics). Force detection (:func:`force_contacts`): the foot's normal force in the world (its sensor's force
rotated by the sensor frame's orientation) above ``force_on_fraction`` of ``m g`` touches down, below
``force_off_fraction`` lifts off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..errors import InputError

__all__ = ["ContactThresholds", "force_contacts", "hysteresis", "kinematic_contacts", "switch_events"]


@dataclass(frozen=True)
class ContactThresholds:
    """Thresholds of the contact detection (see the module docstring); all > 0, ``on < off``."""

    height_on_m: float = 0.006
    height_off_m: float = 0.012
    speed_on_mps: float = 0.06
    speed_off_mps: float = 0.15
    force_on_fraction: float = 0.02
    force_off_fraction: float = 0.008

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise InputError(f"contact threshold {f.name} must be a positive number, got {v!r}")
        if not (self.height_on_m < self.height_off_m and self.speed_on_mps < self.speed_off_mps
                and self.force_off_fraction < self.force_on_fraction):
            raise InputError("contact thresholds: touch-down must be stricter than lift-off (height_on_m < "
                             "height_off_m, speed_on_mps < speed_off_mps, force_off_fraction < force_on_fraction)")

    @classmethod
    def from_mapping(cls, values: dict[str, float]) -> ContactThresholds:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise InputError(f"unknown contact threshold(s) {unknown}; valid: {sorted(names)}")
        return cls(**values)


def hysteresis(on: np.ndarray, off: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """``(F, k)`` states: True from a frame where ``on`` holds until one where ``off`` does (``initial (k,)``: the
    state before the first frame). Vectorised: the last decisive frame at or before each frame decides."""
    event = np.where(on, 1, np.where(off, -1, 0))  # (F, k)
    F = event.shape[0]
    idx = np.where(event != 0, np.arange(F)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)
    decided = np.take_along_axis(event, np.maximum(last, 0), axis=0) > 0
    return np.where(last >= 0, decided, initial[None, :])


def kinematic_contacts(height_m: np.ndarray, velocity_mps: np.ndarray, initial: np.ndarray,
                       th: ContactThresholds) -> np.ndarray:
    """``(F, n_feet)`` contact states from foot heights ``(F, n_feet)`` and velocities ``(F, n_feet, 3)``
    (world-aligned, relative to the base); see the module docstring."""
    low = np.argmin(height_m, axis=1)
    rows = np.arange(len(low))
    rel_h = height_m - height_m[rows, low][:, None]
    rel_v = np.linalg.norm(velocity_mps - velocity_mps[rows, low][:, None, :], axis=2)
    on = (rel_h < th.height_on_m) & (rel_v < th.speed_on_mps)
    off = (rel_h > th.height_off_m) | (rel_v > th.speed_off_mps)
    on[rows, low] = True
    off[rows, low] = False
    return hysteresis(on, off, initial)


def force_contacts(normal_force_N: np.ndarray, weight_N: float, initial: np.ndarray,
                   th: ContactThresholds) -> np.ndarray:
    """``(F, n_feet)`` contact states from normal forces ``(F, n_feet)`` (NaN: no sensor, never in contact)."""
    f = np.nan_to_num(normal_force_N, nan=-np.inf)
    return hysteresis(f > th.force_on_fraction * weight_N, f < th.force_off_fraction * weight_N, initial)


def switch_events(t_ns: np.ndarray, states: np.ndarray, previous: np.ndarray | None,
                  feet: tuple[str, ...]) -> list[tuple[int, str, dict[str, list[str]]]]:
    """``contact_switch`` events (as an fbid log's: the stance ``from`` and ``to``) where the set changes."""
    prev = previous
    out: list[tuple[int, str, dict[str, list[str]]]] = []
    changed = np.any(states[1:] != states[:-1], axis=1)
    first = prev is not None and bool(np.any(states[0] != prev))
    for i in ([0] if first else []) + [int(k) + 1 for k in np.flatnonzero(changed)]:
        before = prev if i == 0 else states[i - 1]
        assert before is not None
        out.append((int(t_ns[i]), "contact_switch", {"from": [f for f, s in zip(feet, before, strict=True) if s],
                                                     "to": [f for f, s in zip(feet, states[i], strict=True) if s]}))
    return out
