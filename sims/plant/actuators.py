"""The joint actuators of a realism profile (:class:`~sims.plant.realism.Actuators`): the controller's command in,
the torque each joint receives out, one simulation step at a time.

Per control frame the command is clamped once (:meth:`ActuatorModel.clamp`: which joints saturate is what the
runner logs as ``torque_clamp_start`` / ``torque_clamp_end`` events); every simulation step then pushes the clamped
command through the transport delay and the first-order lag (:meth:`ActuatorModel.step`). The model starts in
steady state at the first command (a robot standing before the run, not switched on at t = 0).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .realism import Actuators

__all__ = ["CLAMP_RTOL", "ActuatorModel"]

CLAMP_RTOL = 1e-9  # relative: rounding of a command summed to sit exactly at its limit, not a clamp


class ActuatorModel:
    """Saturation, delay and bandwidth of ``n`` joints (effort limits ``effort_Nm (n,)``, ``inf``: none)."""

    def __init__(self, actuators: Actuators, effort_Nm: np.ndarray, sim_dt_s: float) -> None:
        self.config = actuators
        effort = np.asarray(effort_Nm, dtype=float)
        self.limit_Nm = actuators.effort_scale * effort if actuators.saturate else np.full(effort.shape, np.inf)
        self.delay_steps = round(actuators.delay_s / sim_dt_s)
        f = actuators.bandwidth_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * f * sim_dt_s) if f > 0 else 1.0
        self._queue: deque[np.ndarray] = deque()
        self._y: np.ndarray | None = None

    @property
    def passthrough(self) -> bool:
        """True when the actuator changes nothing (the ideal profile): the runner then skips it."""
        return not self.config.active

    def clamp(self, command_Nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(command clamped to +-limit, which joints were clamped (n,) bool)``; a command beyond its limit by
        no more than :data:`CLAMP_RTOL` (a controller that keeps ``tau_ff + tau_fb`` at the limit, summed in
        floating point) is clamped without counting as a clamp."""
        clamped = np.clip(command_Nm, -self.limit_Nm, self.limit_Nm)
        return clamped, np.abs(command_Nm) > self.limit_Nm * (1.0 + CLAMP_RTOL)

    def step(self, clamped_Nm: np.ndarray) -> np.ndarray:
        """The torque applied during the next simulation step, given the (clamped) command held now."""
        u = np.asarray(clamped_Nm, dtype=float)
        if self._y is None:  # steady state at the first command
            self._y = u.copy()
            self._queue.extend(u.copy() for _ in range(self.delay_steps))
        if self.delay_steps:
            self._queue.append(u)
            u = self._queue.popleft()
        if self.alpha < 1.0:
            self._y = self._y + self.alpha * (u - self._y)
        else:
            self._y = u
        return self._y.copy()
