"""Quadruped scenarios (Mistry et al. 2010, Section IV E): a crawl over terrain the plan cannot see.

The 12-DOF quadruped walks forward (+x) with the statically stable crawl of :mod:`sims.control.gaits`, over

- ``quadruped_flat``: flat ground;
- ``quadruped_obstacles``: a field of unperceived boxes 2-4 cm high;
- ``quadruped_rockboard``: a "rock board", a grid of cells with irregular 2-4 cm relief;

each with two controllers on the same plan: ``pd`` (stiff PD only) and ``pdff`` (compliant low-gain
PD + the feedforward inverse dynamics of eq 18). The terrain is drawn from the scenario's seed
(``numpy.random.default_rng(seed)``) and described in full (every box) in the log's parameters;
the controller's plan believes the ground flat.

Gains (``Gains.design``): every gain sits at the zero-order-hold cap of the *unloaded* leg,
``kp = kp_cap I_free / dt^2`` and ``kd = kd_cap I_free / dt``: the legs are so light (knee
``I_free`` 1.3e-4 kg m^2) that a gain designed from the loaded inertia at any useful bandwidth is
more than the swing leg tolerates at 500 Hz, so ``gain_omega_rad_s`` is set high enough (100 rad/s)
that the cap binds on every joint, and the two levels differ only in ``kp_cap``:

- stiff (``pd``): ``kp_cap = 1`` (knee 32, hip flexion 223, abduction 296 N m/rad): holds the
  planned posture under the robot's weight within ~0.01 rad;
- compliant (``pdff``): ``kp_cap = 0.25``, 4x softer (knee 8, hip flexion 56, abduction 74 N m/rad).
  Measured (20 s on the obstacle field): at 0.02 (50x softer) the feedforward carries 91% of the
  flat-ground torque and the crawl works on flat ground, but over obstacles the body tips (nothing
  but the weak PD restores its attitude, and the tipped legs drive the eq-15 solve towards
  singularity) and it falls within 6-9 s; 0.05 and 0.1 fall too; 0.25 and 0.5 walk the 20 s.

``kd_cap = 0.5`` for both (the damping limit of the swing leg). Both use the same crawl. eq 19-20
balance is off: measured with ``BalanceGains(10, 6)`` the compliant robot falls on flat ground
after 4 s (on obstacles after 2.4 s), against none without it.

Sensed contact (issue 14): each foot has a load cell (:class:`~sims.plant.foot_sensors.FootSensing`, 0.1 N
noise) and :class:`~sims.control.reflexes.TerrainReflexes` turns the plan into what the controller
tracks: the stance set of eq 15 is the feet that sensed their touch-down, a swing stops where it meets
the ground early and extends down when the ground is late (LittleDog-style; both controllers, the
same plan).

The feedforward's chatter on the rock board (before issue 14: the front-left knee's second difference
70% of its RMS, 5% on flat ground) had two causes, both measured on the 20 s rock-board log:

- the plant: the penalty ground's dampers are integrated explicitly, and a 26 g foot (the least
  effective mass of a foot, :func:`~sims.plant.plant.lightest_point_mass_kg`) at the foot of a box's
  wall meets two of them in the same direction (the wall's normal damper and the ground's stiction
  damper, 45 N s/m each: ``2 b dt / m = 3.4`` at 1 ms, above the explicit step's limit 2) and the
  wall's regularised friction (slope ``mu f_n / V_REG``, 100x more): the foot oscillated at the
  step rate (its x velocity +-0.9 m/s every 1 ms, the wall force +-60 N). Halving the step
  (:data:`SIM_DT_NS`) and capping the wall friction's slope at ``m / dt`` end it (joint-velocity
  second-difference ratio 1.08 -> 0.10);
- the controller amplified it: eq 15's contact drift ``Jdot_C qd`` at the *measured* velocity gave
  the knee's feedforward a velocity gain up to 0.10 N m s/rad, 3.5x its PD damping (0.030, at the
  zero-order-hold cap), so the feedforward carried the oscillation (recomputed with ``qd = 0`` in
  the drift: 0.85 -> 0.06). ``drift_velocity="planned"`` evaluates it at the plan's velocity.

Under the realistic plant the PD+FF feedforward chattered again, in episodes, on flat ground and over the
obstacles (second-difference ratio of the median joint 1.4 on a 3 s flat crawl, seed 0; 0.07 on the ideal plant).
Switching the realism effects off one at a time: the sensor noise, the base estimator, the friction or the torque
clamp off left it; the one-step actuator delay or the 100 Hz bandwidth off removed it (0.08). The lagging actuator
made the leg PD ring (its feedback swung about 5 N m within 4 frames) with the stance gains at the zero-order-hold
cap, which only the swing gains had been capped below for the lag; and where the feedforward's bounds (the effort
limits minus that feedback) cut eq 15, the bound-aware solution jumped between them. With every gain capped for the
loop's delay including the lag (``lag_capped_stance``: ``T = dt + lag``, the swing gains' cap) the feedforward's
ratio is 0.069 and the feedback's 0.041 on that crawl, and PD+FF walks 0.11 m in 5 s on flat ground and over the
obstacles (seed 0) without a fall. The biped's stance legs do not ring (their gains stay at its own caps, up to 13x
the lag-capped ones, which its squats need).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pipeline import RobotModel, RobotSpec

from ..control.gaits import CrawlGait, crawl_plan
from ..control.motions import PlannedMotion
from ..control.reflexes import Reflexes
from ..plant.foot_sensors import FootSensing
from .scenario import FallCriteria, PlannedSource, Scenario, TerrainSpec

__all__ = ["COMPLIANT_KP_CAP", "DURATION_S", "GAIT", "QUADRUPED_SCENARIOS", "SIM_DT_NS", "STIFF_KP_CAP", "Crawl"]


@dataclass(frozen=True)
class Crawl(PlannedSource):
    """The crawl of :func:`~sims.control.gaits.crawl_plan` with ``gait``."""

    gait: CrawlGait

    def plan(self, spec: RobotSpec, model: RobotModel, dt_s: float, duration_s: float) -> PlannedMotion:
        return crawl_plan(spec, model, self.gait, dt_s=dt_s, duration_s=duration_s)

    def parameters(self) -> dict[str, Any]:
        g = self.gait
        return {"gait": "crawl", "stride_m": g.stride_m, "lift_m": g.lift_m, "shift_s": g.shift_s, "swing_s": g.swing_s}


GAIT = CrawlGait(stride_m=0.08, lift_m=0.05, shift_s=0.5, swing_s=0.4)
REFLEXES = Reflexes()
SIM_DT_NS = 500_000  # 2 kHz plant: the contact dampers on a 26 g foot are stable (module docstring)
STIFF_KP_CAP = 1.0
COMPLIANT_KP_CAP = 0.25
DURATION_S = 20.0


def _crawl(name: str, description: str, terrain: str) -> Scenario:
    """The crawl on ``terrain`` with both controllers: compliant PD+FF, stiff PD (module docstring)."""
    return Scenario(
        name=name,
        robot="quadruped",
        description=description,
        duration_s=DURATION_S,
        controllers=("pd", "pdff"),
        motion=Crawl(GAIT),
        gain_omega_rad_s=100.0,  # high enough that the ZOH caps bind on every joint (see the module docstring)
        gain_zeta=1.0,
        gain_kp_cap=COMPLIANT_KP_CAP,  # pdff; pd is stiff (controller_overrides)
        controller_overrides={"pd": {"gain_kp_cap": STIFF_KP_CAP}},
        gain_kd_cap=0.5,
        lag_capped_stance=True,  # (module docstring: the realistic actuators' lag rang the stance legs)
        contact_mode="point",
        fall=FallCriteria(min_height_fraction=0.6, max_tilt_rad=math.radians(45.0)),
        ground_sink_m=0.002,
        ground_zeta=0.5,
        friction=1.0,
        seed=0,
        sim_dt_ns=SIM_DT_NS,
        drift_velocity="planned",
        foot_sensing=FootSensing(),
        reflexes=REFLEXES,
        terrain=TerrainSpec(terrain),
    )


QUADRUPED_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        _crawl("quadruped_flat",
               "crawl (hl, fl, hr, fr) in +x on flat ground; stiff PD vs compliant PD + feedforward ID", "flat"),
        _crawl("quadruped_obstacles", "the crawl over a field of 20 unperceived boxes 2-4 cm high (seeded)",
               "obstacle_field"),
        _crawl("quadruped_rockboard",
               "the crawl onto and over an unperceived rock board: 4 cm cells, 2-4 cm relief (seeded)", "rock_board"),
    ]
}
