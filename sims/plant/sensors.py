"""What the controller and the log see of the robot (:class:`~sims.plant.realism.Sensors`,
:class:`~sims.plant.realism.BaseState`): the true state in, the measured state out, once per control frame.

- joints: ``q_m = res round((q + n_q) / res)`` (white noise before the encoder's quantization), ``v_m = v + n_v``;
- base (``noisy_truth``): position ``+ e_p`` (world), orientation ``R exp(e_r)`` (``e_r`` in the base frame),
  linear and angular velocity ``+ e_v``, ``+ e_w`` (base frame), each error a first-order Gauss-Markov process
  ``e_{k+1} = a e_k + sqrt(1 - a^2) sigma w_k`` with ``a = exp(-dt / correlation)`` (0 s: white), started from its
  stationary distribution;
- torque: the applied torque ``+ n_tau`` (what a joint torque sensor reports; the log's ``tau``).

Every draw comes from one generator (:data:`~sims.plant.realism.SENSOR_STREAM` of the run's seed), in a fixed
order per frame, so a seed gives the same noise on every machine.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .realism import BaseState, Sensors

__all__ = ["SensorModel"]


class _GaussMarkov:
    """Three first-order Gauss-Markov errors of standard deviation ``std`` and correlation time ``tau_s``."""

    def __init__(self, std: float, tau_s: float, dt_s: float, rng: np.random.Generator) -> None:
        self.std = std
        self.a = math.exp(-dt_s / tau_s) if tau_s > 0 else 0.0
        self.b = math.sqrt(1.0 - self.a**2) * std
        self.rng = rng
        self.x = rng.normal(0.0, std, 3) if std > 0 else np.zeros(3)

    def next(self) -> np.ndarray:
        if self.std > 0:
            self.x = self.a * self.x + self.b * self.rng.normal(size=3)
        return self.x


class SensorModel:
    """Measured ``(q, v)`` and torque from the truth, per control frame of ``control_dt_s``."""

    def __init__(self, sensors: Sensors, base: BaseState, effort_Nm: np.ndarray, control_dt_s: float,
                 rng: np.random.Generator) -> None:
        self.sensors, self.base = sensors, base
        self.rng = rng
        self.res = sensors.resolution_rad
        effort = np.where(np.isfinite(effort_Nm), effort_Nm, 0.0)
        self.torque_std_Nm = sensors.torque_noise_fraction * effort
        noisy = base.source == "noisy_truth"
        dt = control_dt_s
        self._base = [
            _GaussMarkov(base.position_std_m if noisy else 0.0, base.position_correlation_s, dt, rng),
            _GaussMarkov(base.orientation_std_rad if noisy else 0.0, base.orientation_correlation_s, dt, rng),
            _GaussMarkov(base.linear_velocity_std_mps if noisy else 0.0, base.linear_velocity_correlation_s, dt, rng),
            _GaussMarkov(base.angular_velocity_std_radps if noisy else 0.0, base.angular_velocity_correlation_s, dt,
                         rng),
        ]
        self.passthrough = not (sensors.active or base.active)

    def measure(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state the controller gets (Pinocchio order), from the true ``q (nq,)``, ``v (nv,)``."""
        if self.passthrough:
            return q, v
        s = self.sensors
        q_m, v_m = q.copy(), v.copy()
        n = q.shape[0] - 7
        if s.q_noise_rad > 0:
            q_m[7:] += self.rng.normal(0.0, s.q_noise_rad, n)
        if self.res > 0:
            q_m[7:] = self.res * np.round(q_m[7:] / self.res)
        if s.v_noise_radps > 0:
            v_m[6:] += self.rng.normal(0.0, s.v_noise_radps, n)
        e_p, e_r, e_v, e_w = (g.next() for g in self._base)
        if self.base.source == "noisy_truth":
            q_m[0:3] += e_p
            x, y, z, w = q[3:7].tolist()
            R = pin.Quaternion(w, x, y, z).toRotationMatrix() @ pin.exp3(e_r)
            q_m[3:7] = pin.Quaternion(R).coeffs()  # x, y, z, w
            v_m[0:3] += e_v
            v_m[3:6] += e_w
        return q_m, v_m

    def measure_torque(self, tau_Nm: np.ndarray) -> np.ndarray:
        """The torque a joint torque sensor reports for the applied ``tau_Nm (n,)``."""
        if self.sensors.torque_noise_fraction <= 0:
            return tau_Nm
        return tau_Nm + self.rng.normal(size=tau_Nm.shape) * self.torque_std_Nm
