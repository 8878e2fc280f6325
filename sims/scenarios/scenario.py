"""The scenario type: every parameter of one experiment (robot, motion, gains, pushes, terrain) in one value.

A :class:`Scenario` is data: the runner (:func:`sims.run.prepare`) builds the plant, the controller and
the motion from it, and :meth:`Scenario.parameters` is what the log's ``parameters`` metadata records.
Terrain and per-controller fields are ordinary fields (``terrain``, ``controller_overrides``), so
every scenario is the same type and the runner asks every one the same questions.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol

import numpy as np

from pipeline import RobotModel, RobotSpec
from pipeline.errors import InputError, UnknownNameError

from ..control.gains import BalanceGains
from ..control.motions import Motion, PlannedMotion
from ..control.reflexes import Reflexes
from ..plant.foot_sensors import FootSensing
from ..plant.ground import GroundParams
from ..plant.realism import RealismProfile, realism_profile
from ..plant.terrain import TERRAINS, Terrain

__all__ = ["CONTROL_DT_NS", "NO_VARIATION", "PLAN_CACHE_SIZE", "SEEDED_VARIATION", "SIM_DT_NS", "VARIATION_STREAM",
           "FallCriteria", "MotionSource", "PlannedSource", "PushSchedule", "Scenario", "TerrainSpec", "Variation"]

CONTROL_DT_NS = 2_000_000  # 500 Hz control, zero-order hold
SIM_DT_NS = 1_000_000  # 1 kHz simulation
VARIATION_STREAM = 3  # np.random.default_rng([seed, VARIATION_STREAM]): a run's physical variation


class MotionSource(Protocol):
    """How a scenario moves: builds the motion of a run and describes itself (the log's ``motion_params``).

    ``(spec, model, control_dt_s, duration_s, horizon_s)``: the motion's shape follows the scenario's full
    ``duration_s``; a shorter run (``horizon_s``) is the first part of the same motion.
    """

    def __call__(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                 horizon_s: float) -> Motion: ...

    def parameters(self) -> dict[str, Any]: ...

    def base_xy(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                horizon_s: float) -> np.ndarray | None:
        """The planned base x-y reference (T, 3, 2) every ``control_dt_s`` (:attr:`PlannedMotion.base_xy`),
        or None for a motion that plans no base; may be cheaper than building the motion."""
        ...


class PlannedSource:
    """A :class:`MotionSource` whose motion is a sampled plan (:class:`~sims.control.motions.PlannedMotion`)
    that does not depend on its length: a run plans only what it needs (its horizon plus one frame).

    A plan costs seconds (inverse kinematics at every frame) and depends only on the source, the robot,
    the control period and the horizon, not on the controller: the last :data:`PLAN_CACHE_SIZE` plans are
    kept (read-only) and given to every run that asks for the same one (the controllers of a scenario, the
    evaluation's runs recorded in one process); a shorter run of a source planned longer gets the first part of
    that plan (:meth:`PlannedMotion.first`: the same bit for bit as planning it, since the plan does not depend on
    its length). A subclass is a frozen dataclass (hashable, immutable).
    """

    def plan(self, spec: RobotSpec, model: RobotModel, dt_s: float, duration_s: float) -> PlannedMotion:
        raise NotImplementedError

    def __call__(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                 horizon_s: float) -> PlannedMotion:
        base = (self, json.dumps(spec.to_dict(), sort_keys=True), model.mass_scale, control_dt_s)
        key = (*base, horizon_s)
        plan = _PLANS.pop(key, None)
        if plan is None:  # a longer plan of the same source starts with this one (PlannedMotion.first)
            longer = [k for k in _PLANS if k[:-1] == base and k[-1] > horizon_s]
            if longer:
                plan = _PLANS[max(longer, key=lambda k: k[-1])].first(horizon_s + control_dt_s)
        if plan is None:
            plan = self.plan(spec, model, control_dt_s, horizon_s + control_dt_s)
        _PLANS[key] = plan  # (the most recent last)
        while len(_PLANS) > PLAN_CACHE_SIZE:
            _PLANS.popitem(last=False)
        return plan

    def base_xy(self, spec: RobotSpec, model: RobotModel, control_dt_s: float, duration_s: float,
                horizon_s: float) -> np.ndarray | None:
        return self(spec, model, control_dt_s, duration_s, horizon_s).base_xy


PLAN_CACHE_SIZE = 4  # plans kept by PlannedSource (a 15 s biped plan is about 3 MB)
_PLANS: OrderedDict[tuple[Any, ...], PlannedMotion] = OrderedDict()


@dataclass(frozen=True)
class PushSchedule:
    """A force on the base, world frame: ``force_N`` for ``duration_s`` every ``period_s`` from ``first_s``."""

    force_N: tuple[float, float, float] = (200.0, 0.0, 0.0)
    duration_s: float = 0.15
    period_s: float = 5.0
    first_s: float = 5.0
    alternate: bool = True  # flip the direction every other push

    def force_at(self, t: float) -> np.ndarray:
        if t < self.first_s:
            return np.zeros(3)
        k, u = divmod(t - self.first_s, self.period_s)
        if u >= self.duration_s:
            return np.zeros(3)
        sign = -1.0 if (self.alternate and int(k) % 2) else 1.0
        return sign * np.asarray(self.force_N, dtype=float)

    def scheduled(self, run_s: float) -> int:
        """Pushes that start within a run of ``run_s`` seconds (whether or not the robot is still up)."""
        if run_s <= self.first_s:
            return 0
        return int((run_s - self.first_s) // self.period_s) + 1

    def to_json(self) -> dict[str, Any]:
        return {"force_N": list(self.force_N), "duration_s": self.duration_s, "period_s": self.period_s,
                "first_s": self.first_s, "alternate": self.alternate}


@dataclass(frozen=True)
class Variation:
    """The physical variation a seed draws (uniformly, from ``[seed, VARIATION_STREAM]``): every joint's initial
    angle moved by up to ``+-joint_rad`` (its part that keeps the feet where they are:
    :func:`sims.run.initial_state`), the base's initial x-y by up to ``+-base_m`` (its height then set so the lowest
    contact point sinks the scenario's ``ground_sink_m``, as without variation), and the first push's onset delayed
    by ``U(0, push_onset_s)`` (the later pushes keep their period). :data:`NO_VARIATION`: the nominal run."""

    joint_rad: float = 0.0
    base_m: float = 0.0
    push_onset_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("joint_rad", "base_m", "push_onset_s"):
            val = getattr(self, name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val >= 0):
                raise InputError(f"variation {name} must be a finite number >= 0, got {val!r}")

    @property
    def active(self) -> bool:
        return self.joint_rad > 0 or self.base_m > 0 or self.push_onset_s > 0

    def draw(self, seed: int, n_joints: int) -> dict[str, Any]:
        """This seed's draw: ``{"push_delay_s": float, "joint_rad": (n,) list, "base_xy_m": [2]}`` (the push delay
        first, so it does not depend on the robot: :meth:`push_delay_s`)."""
        rng = np.random.default_rng([seed, VARIATION_STREAM])
        delay = float(self.push_onset_s * rng.uniform(0.0, 1.0))
        u = rng.uniform(-1.0, 1.0, n_joints + 2)
        return {"push_delay_s": delay, "joint_rad": (self.joint_rad * u[:n_joints]).tolist(),
                "base_xy_m": (self.base_m * u[n_joints:]).tolist()}

    def push_delay_s(self, seed: int) -> float:
        """The first push's delay this seed draws (s): the same as :meth:`draw`'s."""
        return self.draw(seed, 0)["push_delay_s"]

    def to_json(self) -> dict[str, float]:
        return {"joint_rad": self.joint_rad, "base_m": self.base_m, "push_onset_s": self.push_onset_s}


NO_VARIATION = Variation()
#: the evaluation's seeded variation: a few mrad and mm of initial posture (a robot never starts twice the same)
SEEDED_VARIATION = Variation(joint_rad=0.003, base_m=0.003)


@dataclass(frozen=True)
class FallCriteria:
    """A fall: base below ``min_height_fraction`` of nominal, or base tilted more than ``max_tilt_rad``."""

    min_height_fraction: float = 0.6
    max_tilt_rad: float = math.radians(45.0)

    def to_json(self) -> dict[str, float]:
        return {"min_height_fraction": self.min_height_fraction, "max_tilt_rad": self.max_tilt_rad}


@dataclass(frozen=True)
class TerrainSpec:
    """Rough ground drawn from the scenario's seed: ``TERRAINS[kind](rng, seed, **params)``."""

    kind: str = "flat"
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in TERRAINS:
            raise UnknownNameError("terrain", self.kind, sorted(TERRAINS))

    def build(self, seed: int) -> Terrain:
        """The terrain of ``seed`` (the same seed gives the same boxes)."""
        return TERRAINS[self.kind](np.random.default_rng(seed), seed, **self.params)


@dataclass(frozen=True)
class Scenario:
    """One experiment: robot, motion, controllers and their gains, ground, pushes, terrain, seed."""

    name: str
    robot: str
    description: str
    duration_s: float
    controllers: tuple[str, ...]
    motion: MotionSource
    gain_omega_rad_s: float = 40.0
    gain_zeta: float = 1.0
    gain_kp_cap: float = 1.0  # kp <= cap I_free / dt^2 (see Gains.design)
    gain_kd_cap: float = 0.5  # kd <= cap I_free / dt
    # the stance gains capped for the actuators' lag too, not only the swing gains (Gains.design; the quadruped)
    lag_capped_stance: bool = False
    contact_mode: str = "point"  # the paper: 4 point contacts per foot (rank-deficient J_C, reduced by SVD)
    drift_velocity: str = "measured"  # eq 15's Jdot_C qd at the measured or the planned velocity (ControllerConfig)
    weights: Mapping[str, float] = field(default_factory=dict)  # for controller "pdff_weighted"
    balance: BalanceGains | None = None
    # eq 19-20 only: the PD's reference integrated from qdd_d, pulled to the plan with this time constant (0: the PD
    # tracks the plan); PD only reaches the balance task through it (ControllerConfig.reference_leak_s)
    reference_leak_s: float = 0.0
    # eq 19-20 only: the PD tracks the plan corrected by the balance task at the position level (both controllers:
    # the task reaches PD only through its reference; ControllerConfig.balance_reference)
    balance_reference: bool = False
    pushes: PushSchedule | None = None
    fall: FallCriteria = field(default_factory=FallCriteria)
    ground_sink_m: float = 0.002
    ground_zeta: float = 0.2
    friction: float = 1.0
    seed: int = 0
    sim_dt_ns: int = SIM_DT_NS  # the plant's step; divides CONTROL_DT_NS
    # rough ground (None: flat ground, and the log's parameters hold no terrain)
    terrain: TerrainSpec | None = None
    # foot load cells (None: none) and the terrain reflexes that read them (None: the plan's stance, unchanged)
    foot_sensing: FootSensing | None = None
    reflexes: Reflexes | None = None
    # per controller, fields that differ from the scenario's (e.g. {"pd": {"gain_kp_cap": 1.0}})
    controller_overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    # the plant's realism (sims.plant.realism): None is the robot's "ideal" preset, the exact-model upper bound
    plant: RealismProfile | None = None
    variation: Variation = NO_VARIATION  # what the seed varies physically (initial posture, push onset)
    # keep the controller within the URDF torque limits and the contact-force limits (sims.control.limits)
    within_limits: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.sim_dt_ns, int) and self.sim_dt_ns > 0 and CONTROL_DT_NS % self.sim_dt_ns == 0):
            raise InputError(f"scenario {self.name!r}: sim_dt_ns must be a positive integer dividing the control "
                             f"period {CONTROL_DT_NS} ns, got {self.sim_dt_ns!r}")
        if self.reflexes is not None and self.foot_sensing is None:
            raise InputError(f"scenario {self.name!r}: reflexes need foot_sensing (the load cells they read)")
        names = {f.name for f in fields(self)} - {"name", "controllers", "controller_overrides"}
        for controller, over in self.controller_overrides.items():
            if controller not in self.controllers:
                raise UnknownNameError("controller", controller, self.controllers)
            unknown = sorted(set(over) - names)
            if unknown:
                raise InputError(f"scenario {self.name!r}: controller {controller!r} overrides unknown fields "
                                 f"{unknown} (fields: {sorted(names)})")

    def ground(self, mass_kg: float, n_points: int, model: str = "penalty") -> GroundParams:
        return GroundParams.for_robot(mass_kg, n_points, self.ground_sink_m, self.ground_zeta, self.friction, model)

    def with_overrides(self, **kw: Any) -> Scenario:
        return replace(self, **kw)

    @property
    def realism(self) -> RealismProfile:
        """The plant's realism profile (the robot's ``ideal`` preset when none is set)."""
        return self.plant if self.plant is not None else realism_profile(self.robot, "ideal")

    def with_plant(self, name: str, overrides: Mapping[str, Any] | None = None) -> Scenario:
        """This scenario on the robot's realism preset ``name`` (``ideal`` | ``realistic``) with overrides."""
        return replace(self, plant=realism_profile(self.robot, name, overrides))

    def for_controller(self, controller: str) -> Scenario:
        """This scenario as ``controller`` runs it: with the fields ``controller_overrides`` gives it."""
        over = dict(self.controller_overrides.get(controller, {}))
        return self.with_overrides(**over, controller_overrides={}) if over else self

    def build_terrain(self) -> Terrain | None:
        """The terrain of this scenario and seed, or None on flat ground."""
        return None if self.terrain is None else self.terrain.build(self.seed)

    def parameters(self) -> dict[str, Any]:
        """JSON-able description (the log's ``parameters`` metadata)."""
        out = {
            "scenario": self.name,
            "robot": self.robot,
            "description": self.description,
            "duration_s": self.duration_s,
            "motion_params": dict(self.motion.parameters()),
            "gain_omega_rad_s": self.gain_omega_rad_s,
            "gain_zeta": self.gain_zeta,
            "gain_kp_cap": self.gain_kp_cap,
            "gain_kd_cap": self.gain_kd_cap,
            "lag_capped_stance": self.lag_capped_stance,
            "contact_mode": self.contact_mode,
            "weights": dict(self.weights),
            "balance": None if self.balance is None else self.balance.to_json(),
            "reference_leak_s": self.reference_leak_s,
            "balance_reference": self.balance_reference,
            "pushes": None if self.pushes is None else self.pushes.to_json(),
            "fall": self.fall.to_json(),
            "seed": self.seed,
            "plant": self.realism.to_json(),
            "within_limits": self.within_limits,
        }
        if self.foot_sensing is not None:
            out["foot_sensing"] = self.foot_sensing.to_json()
        if self.reflexes is not None:
            out["reflexes"] = self.reflexes.to_json()
        if self.variation.active:
            out["variation"] = self.variation.to_json()
        if self.terrain is not None:
            out["terrain"] = self.terrain.build(self.seed).description
            out["controller_overrides"] = {c: dict(o) for c, o in self.controller_overrides.items()}
        return out
