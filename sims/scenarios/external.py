"""Scenarios of robots we did not make (:mod:`sims.robots.external`): standing and swaying, PD + feedforward ID.

- ``solo12_sway``: Solo 12 on its four point feet, the base on a 2 x 4 cm ellipse at 0.5 Hz and bobbing 3 cm at
  1 Hz;
- ``talos_squat``: Talos on its two flat feet (arms, head and grippers locked), the base on the same kind of
  ellipse and squatting 4 cm at 0.5 Hz.

They are not in :data:`~sims.scenarios.registry.SCENARIOS` (``make record`` and ``make evaluate`` record the
paper's experiments), but :func:`~sims.scenarios.registry.get_scenario` finds them: ``fbid-sim run solo12_sway``.
They need ``example-robot-data`` installed (a test dependency).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from pipeline import RobotModel, RobotSpec

from ..control.gains import BalanceGains
from ..control.motions import PlannedMotion
from ..control.sway import BaseSway, sway_plan
from .scenario import PlannedSource, Scenario

__all__ = ["EXTERNAL_SCENARIOS", "Sway"]


@dataclass(frozen=True)
class Sway(PlannedSource):
    """The base sway of :func:`~sims.control.sway.sway_plan`, every foot down."""

    sway: BaseSway

    def plan(self, spec: RobotSpec, model: RobotModel, dt_s: float, duration_s: float) -> PlannedMotion:
        return sway_plan(spec, model, self.sway, dt_s=dt_s, duration_s=duration_s)

    def parameters(self) -> dict[str, Any]:
        return {"motion": "sway", **asdict(self.sway)}


def _sway(name: str, robot: str, description: str, amplitude_m: tuple[float, float, float],
          freq_hz: tuple[float, float, float], **fields: Any) -> Scenario:
    """A 4 s PD + feedforward sway of ``robot`` (the other :class:`Scenario` fields as given)."""
    return Scenario(name=name, robot=robot, description=description, duration_s=4.0, controllers=("pdff",),
                    motion=Sway(BaseSway(amplitude_m=amplitude_m, freq_hz=freq_hz)), **fields)


EXTERNAL_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        # light legs: the zero-order-hold caps of the gains bind (as for our quadruped)
        _sway("solo12_sway", "solo12", "Solo 12 (example-robot-data) standing on its point feet, the base swaying "
              "and bobbing", (0.01, 0.02, 0.015), (0.5, 0.5, 1.0), gain_omega_rad_s=100.0, gain_kp_cap=0.25,
              contact_mode="point"),
        # the base task (eq 19-20) damps the robot's lateral rocking, which the ankles' gains (capped by the light
        # feet) cannot; a lightly damped ground (0.1): the penalty damping of the default 0.2 makes the 1.6 kg feet
        # chatter at the simulation's Nyquist rate (the ground's damping is explicit)
        _sway("talos_squat", "talos_reduced", "Talos (example-robot-data) on its flat feet, arms locked, the base "
              "swaying and squatting", (0.01, 0.02, 0.02), (0.5, 0.5, 0.5), contact_mode="6d",
              balance=BalanceGains(kp=50.0, kd=14.0, orientation_kp=15.0, orientation_kd=8.0), ground_zeta=0.1),
    ]
}
