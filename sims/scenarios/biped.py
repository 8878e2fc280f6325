"""The biped scenarios (Mistry et al. 2010, Section IV A-D):

- ``biped_squat_slow``: squat/bow at 0.4 Hz for 15 s, the knee drifting to full extension;
- ``biped_squat_fast``: the same trajectories 5x faster (2 Hz, 3 s);
- ``biped_excitation``: an excitation trajectory for model calibration (``fbid identify``): sinusoids of
  0.27-0.6 Hz on every joint but the legs' yaw joints, in combinations that keep both soles flat and still (the
  bow: ``ankle_flex = knee_flex - hip_flex``; pelvis pitch: ``hip_flex`` alone; leg lean: ``ankle_flex = -hip_flex``;
  lateral sway: ``ankle_abd = -hip_abd``, the legs a parallelogram) and the torso's two joints; 12 s;
- ``biped_knee_sparing``: a 2 Hz squat for 6 s; controllers ``pdff`` (W = I) and ``pdff_weighted``
  (weight 1e-5 on the left knee);
- ``biped_stepping``: eq 19-20 balance for both controllers, a 3 s stepping pattern (double, right, double,
  left) with a 2 Hz squat superimposed and a 200 N, 150 ms lateral push on the base every 5 s from 4 s; 15 s.

``biped_stepping``: both controllers get the balance task (the fair ablation of the feedforward, issue 14): eq
19-20 gives ``qdd_d``, which PD+FF realises through the inverse dynamics, and both controllers' PD tracks the plan
corrected by the same task at the position level (``balance_reference``: the joint motion that moves the base by
the task's position and velocity errors with the feet kept), so the feedforward is the only difference. A PD
reference integrated from ``qdd_d`` (``reference_leak_s``) was measured and rejected: on the ideal plant without
pushes PD only fell at 2.4-3.4 s with it (0.2-2 s leaks) against 6.5 s without, PD+FF at 4.3 s against none in 10 s.
The evaluation sweeps one push per run (magnitudes, both lateral directions, the onset over one stepping period:
:mod:`sims.evaluation.plan`); the registry's 15 s run keeps three 200 N pushes toward -y for ``fbid-sim run``.
Measured earlier (the PD on the plan, PD+FF; pushes at 4, 9, 14 s toward -y): no fall in 15 s, base x-y RMS
tracking error 0.022 m; what made an earlier version fall at 8.2 s without pushes:

- the base orientation was free (eq 19 acts on x-y only): the tilt grew 0.03 rad at 3.3 s, 0.12 at
  5.8 s, 0.2 at 6.8 s, so the swing foot (0.2 m from the stance foot) landed early or late by
  ~2 cm, the feet slipped and it fell. Three orientation rows (15/8, :class:`BalanceGains`) keep
  the tilt below 0.015 rad without pushes;
- 10/6 x-y gains (3.2 rad/s, slower than the pendulum's 3.6 rad/s) let the base overshoot 4 cm
  outward in single support, the centre of pressure at 12 mm from the sole's edge; 50/14 hold it.

The pushes are at the edge of ankle-strategy balance, so their direction decides: CoM 0.77 m high
(omega = 3.57 rad/s), 200 N / 60 kg = 3.3 m/s^2 for 0.15 s; even with the centre of pressure at the
support's edge from the first instant the linear pendulum needs the CoM 0.108 m inside that edge.
Margins: 0.18 m in double support (centred); 0.145 m outward in single support (CoM 0.035 m off
the midline with ``shift_fraction`` 0.45, sole edge at 0.18 m), 0.015 m inward (a push toward the
swing foot cannot be held without a step); 0.128 m forward and 0.112 m backward (CoM 0.022 m ahead of
the ankle, sole from -0.09 to +0.15 m around it). A 5 s push period on a 3 s pattern puts each push
2 s later in the pattern: 4 s is double support as the right foot touches down (CoM over the left
foot), 9 s double support mid-shift toward the left (moving +y at 0.18 m/s), 14 s right single
support. Toward -y each is on the side with margin. Measured otherwise (the earlier design: ideal plant,
no limits, the PD on the plan): +y first, alternating, falls
at 5.7 s (4 s push outward over the left foot while the right foot has just landed); -y first,
alternating, at 10.2 s (the +y push mid-shift: 0.18 m less the 0.05 m the shift's speed adds to the
capture point); forward at 4 s falls at 5.4 s. The 14 s push (outward in single support) is the
closest call, and neighbouring parameters are not all safe: x-y gains 40/12.6 fall at 11.0 s and
64/16 at 14.8 s; orientation 30/11 at 16.6 s; ``shift_fraction`` 0.4 at 11.9 s (0.5 and 0.6 stand).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline import RobotModel, RobotSpec

from ..control.gains import BalanceGains
from ..control.motions import (
    ExcitationMotion,
    PlannedMotion,
    SquatMotion,
    StepPattern,
    stepping_base_xy,
    stepping_plan,
)
from .scenario import PlannedSource, PushSchedule, Scenario

__all__ = ["BIPED_SCENARIOS", "EXCITATION", "KNEE_SPARING_SQUAT", "SLOW_HZ", "SQUAT_BOW", "Excitation", "Squat",
           "Stepping"]


@dataclass(frozen=True)
class Squat:
    """The squat/bow of a scenario (:class:`~sims.control.motions.SquatMotion`) at ``freq_hz``, ramped in
    over ``ramp_cycles`` periods; the knee drifts to full extension over the scenario when
    ``knee_extension``."""

    freq_hz: float
    amplitude_rad: Mapping[str, float] = field(default_factory=dict)
    knee_extension: bool = True
    ramp_cycles: float = 1.0

    def __call__(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                 horizon_s: float) -> SquatMotion:
        return SquatMotion(spec, model.joint_names, self.freq_hz, duration_s, self.amplitude_rad, {},
                           ramp_s=self.ramp_cycles / self.freq_hz, knee_extension=self.knee_extension)

    def parameters(self) -> dict[str, Any]:
        return {"freq_hz": self.freq_hz, "amplitude_rad": self.amplitude_rad, "knee_extension": self.knee_extension}

    def base_xy(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                horizon_s: float) -> np.ndarray | None:
        return None  # the base is left to the contacts


@dataclass(frozen=True)
class Excitation:
    """An identification's excitation trajectory (:class:`~sims.control.motions.ExcitationMotion`): per joint
    ``(amplitude rad, frequency Hz, phase rad)`` sinusoids, both feet down."""

    terms: Mapping[str, tuple[tuple[float, float, float], ...]]
    ramp_s: float = 1.0

    def __call__(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                 horizon_s: float) -> ExcitationMotion:
        return ExcitationMotion(spec, model.joint_names, self.terms, self.ramp_s)

    def parameters(self) -> dict[str, Any]:
        return {"terms": {j: [list(t) for t in ts] for j, ts in self.terms.items()}, "ramp_s": self.ramp_s}

    def base_xy(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                horizon_s: float) -> np.ndarray | None:
        return None  # the base is left to the contacts


@dataclass(frozen=True)
class Stepping(PlannedSource):
    """The stepping pattern of :func:`~sims.control.motions.stepping_plan` (double, right, double, left)."""

    pattern: StepPattern

    def plan(self, spec: RobotSpec, model: RobotModel, dt_s: float, duration_s: float) -> PlannedMotion:
        return stepping_plan(spec, model, self.pattern, dt_s=dt_s, duration_s=duration_s)

    def parameters(self) -> dict[str, Any]:
        p = self.pattern
        return {"period_s": p.period_s, "squat_hz": p.squat_hz, "squat_m": p.squat_m, "lift_m": p.lift_m,
                "shift_fraction": p.shift_fraction}

    def base_xy(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                horizon_s: float) -> np.ndarray:
        """The plan's base x-y without its inverse kinematics (:func:`~sims.control.motions.stepping_base_xy`)."""
        return stepping_base_xy(spec, model, self.pattern, dt_s=control_dt_s, duration_s=horizon_s + control_dt_s)


SLOW_HZ = 0.4
#: The excitation trajectory of ``biped_excitation`` (joint: (amplitude rad, frequency Hz, phase rad) terms): every
#: joint but the two yaw joints of each leg moves, in combinations that keep both soles flat and still (module
#: docstring), at five frequencies of 0.27-0.6 Hz (none a multiple of another over the run)
EXCITATION: dict[str, tuple[tuple[float, float, float], ...]] = {
    **{f"{s}_hip_flex": ((0.15, 0.4, 0.0), (0.06, 0.6, 0.5), (-0.03, 0.45, 1.0)) for s in "lr"},
    **{f"{s}_knee_flex": ((0.25, 0.4, 0.0),) for s in "lr"},
    **{f"{s}_ankle_flex": ((0.1, 0.4, 0.0), (0.03, 0.45, 1.0)) for s in "lr"},
    "l_hip_abd": ((0.04, 0.27, 0.0),), "r_hip_abd": ((-0.04, 0.27, 0.0),),
    "l_ankle_abd": ((-0.04, 0.27, 0.0),), "r_ankle_abd": ((0.04, 0.27, 0.0),),
    "torso_flex": ((0.1, 0.5, 2.0),), "torso_abd": ((0.08, 0.33, 0.7),),
}
SQUAT_BOW = {"hip_flex": 0.15, "knee_flex": 0.25, "ankle_flex": 0.1, "torso_flex": 0.05}
KNEE_SPARING_SQUAT = {"hip_flex": 0.1, "knee_flex": 0.2, "ankle_flex": 0.1}


def _biped(name: str, description: str, duration_s: float, motion: Squat | Stepping,
           controllers: tuple[str, ...] = ("pd", "pdff"), **fields: Any) -> Scenario:
    return Scenario(name=name, robot="biped", description=description, duration_s=duration_s,
                    controllers=controllers, motion=motion, **fields)


BIPED_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        _biped("biped_stand", "standing still in the nominal posture (checks: forces sum to m g, eq 17 vs the plant)",
               3.0, Squat(1.0, {}, knee_extension=False)),
        _biped("biped_squat_slow",
               "squat/bow at 0.4 Hz (hip, knee, ankle, torso flexion), knee drifting to full extension",
               15.0, Squat(SLOW_HZ, SQUAT_BOW)),
        _biped("biped_squat_fast", "the slow squat/bow 5x faster: 2 Hz", 3.0, Squat(5 * SLOW_HZ, SQUAT_BOW)),
        _biped("biped_excitation",
               "an identification's excitation trajectory (fbid identify): bow, pelvis pitch, leg lean, lateral sway "
               "and torso flexion/abduction at 0.27-0.6 Hz, both feet down", 12.0, Excitation(EXCITATION, ramp_s=2.0),
               controllers=("pdff",)),
        _biped("biped_knee_sparing", "2 Hz squat, W = I vs weight 1e-5 on the left knee (eq 16)", 6.0,
               Squat(2.0, KNEE_SPARING_SQUAT, knee_extension=False), controllers=("pdff", "pdff_weighted"),
               weights={"l_knee_flex": 1e-5}),
        _biped("biped_stepping",
               "eq 19-20 balance (base x-y + orientation; both controllers' PD on the balance-corrected plan); "
               "stepping (double, right, double, left) every 3 s, 2 Hz squat, 200 N / 150 ms push toward -y every "
               "5 s from 4 s",
               15.0, Stepping(StepPattern(period_s=3.0, squat_hz=2.0, squat_m=0.01, lift_m=0.04, shift_fraction=0.45)),
               balance=BalanceGains(kp=50.0, kd=14.0, orientation_kp=15.0, orientation_kd=8.0), balance_reference=True,
               # lateral, always toward -y (the robot's right): see the module docstring for why
               pushes=PushSchedule(force_N=(0.0, -200.0, 0.0), duration_s=0.15, period_s=5.0, first_s=4.0,
                                   alternate=False)),
    ]
}
