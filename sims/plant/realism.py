"""The plant realism profile: what separates the simulated robot from the controller's ideal model, as data.

One frozen dataclass per effect, gathered in a :class:`RealismProfile`:

- :class:`Actuators` (plant, between the controller's command and the joint): torque saturation at the URDF effort
  limits (each clamp episode logged as events), a transport delay, a first-order torque bandwidth;
- :class:`JointFriction` (plant, DART): Coulomb friction (DART's joint Coulomb-friction constraint: true stiction,
  no regularisation) and viscous damping (DART's implicit joint damping) at every joint;
- :class:`Sensors` (what the controller and the log see): encoder quantization and white noise on the joint
  positions, white noise on the joint velocities, torque-sensor noise on the logged torque;
- :class:`BaseState` (what the controller and the log see of the floating base): the truth, or the truth plus
  first-order Gauss-Markov errors on position, orientation, linear and angular velocity (``noisy_truth``: no
  estimator runs; the errors have the size and correlation time of a leg-odometry + IMU estimator's);
- :class:`ModelError` (the controller's model): seeded per-body mass, centre-of-mass and rotational-inertia errors.

Presets :data:`PRESETS` ``[robot][name]``, ``name`` in :data:`PROFILE_NAMES` (``ideal``: the exact-model upper
bound, every effect off; ``realistic``: the values below, each with its source in :data:`SOURCES`). A profile is
built with :func:`realism_profile` (preset + overrides ``"effect.field": value``) and stored in a log's
``parameters["plant"]`` as :meth:`RealismProfile.to_json` (with the per-joint values it resolves to).

Seeds: a run's seed draws the sensor noise (``np.random.default_rng([seed, SENSOR_STREAM])``) and the model error
(``[seed, MODEL_STREAM]``), independent streams, so the same seed gives the same model error whatever the noise.

Stable API (the quadruped's crawl uses it): the dataclasses and their fields, :data:`PRESETS`, :data:`PROFILE_NAMES`,
:func:`realism_profile`, :meth:`RealismProfile.with_overrides`, :meth:`RealismProfile.to_json` /
:meth:`RealismProfile.from_json`, :func:`parse_overrides`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from pipeline import BodyInertia, RobotModel, body_inertias
from pipeline.errors import InputError, UnknownNameError

__all__ = ["BASE_SOURCES", "MODEL_STREAM", "PRESETS", "PROFILE_NAMES", "SENSOR_STREAM", "SOURCES", "Actuators",
           "BaseState", "JointFriction", "ModelError", "RealismProfile", "Sensors", "parse_overrides",
           "realism_profile"]

PROFILE_NAMES = ("ideal", "realistic")
BASE_SOURCES = ("truth", "noisy_truth")
SENSOR_STREAM = 1  # np.random.default_rng([seed, SENSOR_STREAM]): sensor and base-state noise
MODEL_STREAM = 2  # np.random.default_rng([seed, MODEL_STREAM]): the controller's model error


def _check_nonneg(owner: str, **values: float) -> None:
    for name, val in values.items():
        if isinstance(val, bool) or not isinstance(val, int | float) or not (math.isfinite(val) and val >= 0):
            raise InputError(f"realism {owner}.{name} must be a finite number >= 0, got {val!r}")


@dataclass(frozen=True)
class Actuators:
    """Joint actuators: the command (controller, 500 Hz zero-order hold) passes through

    1. saturation: clamped to ``+-effort_scale x`` the URDF effort limit when ``saturate`` (N m);
    2. a transport delay of ``delay_s`` (rounded to whole simulation steps, 1 ms);
    3. a first-order lag of cut-off ``bandwidth_hz`` (0: none), discretised exactly for a piecewise-constant
       input at the simulation step: ``y += (1 - exp(-2 pi f dt)) (u - y)``;

    the result is the torque the actuator applies to the joint (before joint friction) and what the log's ``tau``
    measures (plus :attr:`Sensors.torque_noise_fraction`).
    """

    saturate: bool = False
    effort_scale: float = 1.0
    delay_s: float = 0.0
    bandwidth_hz: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.saturate, bool):
            raise InputError(f"realism actuator.saturate must be true or false, got {self.saturate!r}")
        _check_nonneg("actuator", effort_scale=self.effort_scale, delay_s=self.delay_s,
                      bandwidth_hz=self.bandwidth_hz)
        if self.effort_scale == 0:
            raise InputError("realism actuator.effort_scale must be > 0")

    @property
    def active(self) -> bool:
        return self.saturate or self.delay_s > 0 or self.bandwidth_hz > 0


@dataclass(frozen=True)
class JointFriction:
    """Joint friction, per joint from its URDF limits (friction in a gear train scales with its rated torque):
    Coulomb ``coulomb_fraction x effort`` (N m) and viscous ``viscous_fraction x effort / velocity limit``
    (N m s/rad: the viscous torque at the velocity limit is ``viscous_fraction`` of the effort limit)."""

    coulomb_fraction: float = 0.0
    viscous_fraction: float = 0.0

    def __post_init__(self) -> None:
        _check_nonneg("friction", coulomb_fraction=self.coulomb_fraction, viscous_fraction=self.viscous_fraction)

    @property
    def active(self) -> bool:
        return self.coulomb_fraction > 0 or self.viscous_fraction > 0

    def per_joint(self, effort_Nm: np.ndarray, velocity_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(coulomb_Nm (n,), viscous_Nms_per_rad (n,))`` for joints with these limits (``inf``: no friction)."""
        effort = np.where(np.isfinite(effort_Nm), effort_Nm, 0.0)
        velocity = np.where(np.isfinite(velocity_radps), velocity_radps, np.inf)
        return self.coulomb_fraction * effort, self.viscous_fraction * effort / velocity


@dataclass(frozen=True)
class Sensors:
    """Joint sensors: positions quantized to ``2 pi / 2^encoder_bits`` (0: not quantized) plus white noise
    ``q_noise_rad`` (standard deviation); velocities plus white noise ``v_noise_radps``; the logged torque plus white
    noise ``torque_noise_fraction x effort`` (a joint torque sensor's; the controller does not read it)."""

    encoder_bits: int = 0
    q_noise_rad: float = 0.0
    v_noise_radps: float = 0.0
    torque_noise_fraction: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.encoder_bits, bool) or not isinstance(self.encoder_bits, int) or not (
                0 <= self.encoder_bits <= 32):
            raise InputError(f"realism sensors.encoder_bits must be an integer 0-32, got {self.encoder_bits!r}")
        _check_nonneg("sensors", q_noise_rad=self.q_noise_rad, v_noise_radps=self.v_noise_radps,
                      torque_noise_fraction=self.torque_noise_fraction)

    @property
    def resolution_rad(self) -> float:
        """The encoder's step (rad), 0 when not quantized."""
        return 2.0 * math.pi / 2.0**self.encoder_bits if self.encoder_bits else 0.0

    @property
    def active(self) -> bool:
        return bool(self.encoder_bits) or self.q_noise_rad > 0 or self.v_noise_radps > 0 \
            or self.torque_noise_fraction > 0


@dataclass(frozen=True)
class BaseState:
    """The floating base's pose and twist the controller (and the log) gets.

    ``truth``: DART's state. ``noisy_truth``: the truth plus first-order Gauss-Markov errors (stationary standard
    deviation ``*_std``, correlation time ``*_correlation_s``; 0 s: white) on the position (world, m), the
    orientation (a rotation vector in the base frame, rad), the linear velocity (base frame, m/s) and the angular
    velocity (base frame, rad/s). No estimator runs: the errors stand for a leg-odometry + IMU filter's.
    """

    source: str = "truth"
    position_std_m: float = 0.0
    position_correlation_s: float = 0.0
    orientation_std_rad: float = 0.0
    orientation_correlation_s: float = 0.0
    linear_velocity_std_mps: float = 0.0
    linear_velocity_correlation_s: float = 0.0
    angular_velocity_std_radps: float = 0.0
    angular_velocity_correlation_s: float = 0.0

    def __post_init__(self) -> None:
        if self.source not in BASE_SOURCES:
            raise UnknownNameError("base state source", self.source, BASE_SOURCES)
        _check_nonneg("base", **{f.name: getattr(self, f.name) for f in fields(self) if f.name != "source"})

    @property
    def active(self) -> bool:
        return self.source != "truth"


@dataclass(frozen=True)
class ModelError:
    """The controller's model, per body (a Pinocchio joint's body, the base included), drawn uniformly from the
    seed: mass ``x (1 + u)``, ``u`` in ``+-mass_fraction``; centre of mass moved by up to ``+-com_m`` per axis;
    rotational inertia about the centre of mass ``x (1 + u')``, ``u'`` in ``+-inertia_fraction`` (a positive
    scale keeps every body physically consistent). The plant keeps the URDF's values."""

    mass_fraction: float = 0.0
    com_m: float = 0.0
    inertia_fraction: float = 0.0

    def __post_init__(self) -> None:
        _check_nonneg("model_error", mass_fraction=self.mass_fraction, com_m=self.com_m,
                      inertia_fraction=self.inertia_fraction)
        for name in ("mass_fraction", "inertia_fraction"):
            if getattr(self, name) >= 1:
                raise InputError(f"realism model_error.{name} must be < 1 (a body keeps a positive mass/inertia)")

    @property
    def active(self) -> bool:
        return self.mass_fraction > 0 or self.com_m > 0 or self.inertia_fraction > 0

    def draw(self, model: RobotModel, rng: np.random.Generator) -> dict[str, BodyInertia]:
        """The controller's bodies (link name -> parameters), drawn from ``rng`` for every body of ``model`` in
        its order (5 uniform numbers per body: mass, 3 CoM offsets, inertia)."""
        out: dict[str, BodyInertia] = {}
        for name, b in body_inertias(model.model).items():
            u = rng.uniform(-1.0, 1.0, 5)
            out[name] = BodyInertia(b.mass_kg * (1.0 + self.mass_fraction * u[0]), b.com_m + self.com_m * u[1:4],
                                    b.inertia_kg_m2 * (1.0 + self.inertia_fraction * u[4]))
        return out


_EFFECTS = {"actuator": Actuators, "friction": JointFriction, "sensors": Sensors, "base": BaseState,
            "model_error": ModelError}


@dataclass(frozen=True)
class RealismProfile:
    """Every realism effect of a plant (see the module docstring); ``name`` is the preset it came from and
    ``overrides`` the ``"effect.field": value`` changes made to it (both recorded in the log)."""

    name: str = "ideal"
    robot: str = ""
    actuator: Actuators = field(default_factory=Actuators)
    friction: JointFriction = field(default_factory=JointFriction)
    sensors: Sensors = field(default_factory=Sensors)
    base: BaseState = field(default_factory=BaseState)
    model_error: ModelError = field(default_factory=ModelError)
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "overrides", dict(self.overrides))

    def __hash__(self) -> int:  # (overrides is a dict: hash its items)
        return hash((self.name, self.robot, self.actuator, self.friction, self.sensors, self.base, self.model_error,
                     tuple(sorted((k, repr(v)) for k, v in self.overrides.items()))))

    @property
    def is_ideal(self) -> bool:
        """True when no effect is on: the plant is the controller's model exactly."""
        return not any(getattr(self, e).active for e in _EFFECTS)

    def with_overrides(self, overrides: Mapping[str, Any]) -> RealismProfile:
        """This profile with ``{"effect.field": value}`` replaced (values of the field's type; strings from a
        command line are converted, :func:`parse_overrides`)."""
        out = self
        done = dict(self.overrides)
        for key, value in overrides.items():
            effect, _, name = key.partition(".")
            cls = _EFFECTS.get(effect)
            if cls is None:
                raise InputError(f"unknown realism effect {effect!r} in {key!r}; effects: {', '.join(_EFFECTS)}")
            names = [f.name for f in fields(cls)]
            if name not in names:
                raise InputError(f"unknown realism {effect} field {name!r}; fields: {', '.join(names)}")
            current = getattr(out, effect)
            val = _convert(key, value, type(getattr(current, name)))
            out = replace(out, **{effect: replace(current, **{name: val})})
            done[key] = val
        return replace(out, overrides=done)

    def to_json(self) -> dict[str, Any]:
        """The log's ``parameters["plant"]`` (without the per-joint values, which the runner adds)."""
        return {"name": self.name, "robot": self.robot, **{e: asdict(getattr(self, e)) for e in _EFFECTS},
                "overrides": dict(self.overrides)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RealismProfile:
        """The profile of :meth:`to_json` (keys it does not know are ignored: the resolved per-joint values)."""
        try:
            effects = {e: c(**dict(d.get(e, {}))) for e, c in _EFFECTS.items()}
            return cls(name=str(d.get("name", "custom")), robot=str(d.get("robot", "")),
                       overrides=d.get("overrides", {}), **effects)
        except TypeError as err:
            raise InputError(f"realism profile is malformed: {err}") from err


def _convert(key: str, value: Any, kind: type) -> Any:
    """``value`` as ``kind`` (bool, int, float or str); strings as a command line gives them."""
    if isinstance(value, str) and kind is not str:
        text = value.strip().lower()
        if kind is bool:
            if text not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise InputError(f"realism {key} must be true or false, got {value!r}")
            return text in ("true", "1", "yes", "on")
        try:
            return kind(float(text)) if kind is float else kind(text)
        except ValueError:
            raise InputError(f"realism {key} must be a number, got {value!r}") from None
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """``["actuator.delay_s=0.004", ...]`` (a command line's) as ``{"actuator.delay_s": "0.004"}``."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or "." not in key:
            raise InputError(f"realism override {item!r} must be EFFECT.FIELD=VALUE (e.g. actuator.delay_s=0.004); "
                             f"effects: {', '.join(_EFFECTS)}")
        out[key.strip()] = value.strip()
    return out


# ------------------------------------------------------------------------------------------------- presets
# The realistic values, each with its source and why it applies (rendered into results.md by the evaluation).
# They were set from these sources before any experiment ran and are never tuned to the paper's numbers.
SOURCES: dict[str, dict[str, str]] = {
    "biped": {
        "actuator.saturate": "the URDF effort limits (40-200 N m, after the Sarcos lower body's class of joints): "
                             "no actuator delivers more than its rated torque",
        "actuator.delay_s": "one 500 Hz control period (2 ms) from sensing to torque: a sense-compute-command loop "
                            "over a 1 kHz fieldbus (EtherCAT class) with the command applied in the next cycle",
        "actuator.bandwidth_hz": "50 Hz first order: joint torque loops of hydraulic and series-elastic legged "
                                 "robots are tens of Hz (the paper's Sarcos robot is hydraulic, torque-controlled)",
        "friction": "Coulomb 1% of the effort limit (knee 1.5 N m) and viscous 1% of it at the velocity limit "
                    "(knee 0.19 N m s/rad): the size of the trial in DESIGN.md (1 N m + 0.2 N m s/rad), "
                    "geared/hydraulic joints of this torque class",
        "sensors": "16-bit absolute joint encoders (9.6e-5 rad) with half a count of noise; joint velocity noise "
                   "0.01 rad/s (a filtered encoder difference at 500 Hz); strain-gauge joint torque sensors, "
                   "0.5% of full scale",
        "base": "noisy truth: position 3 mm / orientation 3 mrad (0.5 s correlation: the drift of a leg-odometry + "
                "IMU filter, Bloesch et al. 2013), linear velocity 0.01 m/s (20 ms), angular velocity 2 mrad/s "
                "white (a MEMS gyro)",
        "model_error": "per-body mass +-20%, centre of mass +-2 cm, inertia +-20%: CAD vs built robot (cables, "
                       "hoses, electronics), the trial in DESIGN.md; 2 cm is 5% of a 0.4 m link",
    },
    "quadruped": {
        "actuator.saturate": "the URDF effort limits (3 N m: LittleDog's geared DC motors' class)",
        "actuator.delay_s": "one 500 Hz control period (2 ms), as for the biped",
        "actuator.bandwidth_hz": "100 Hz first order: current-controlled geared DC motors (electrical time constant "
                                 "~1 ms) behind a gearbox's compliance and backlash",
        "friction": "Coulomb 3% of the effort limit (0.09 N m) and viscous 2% of it at the velocity limit: small "
                    "high-ratio gearboxes lose more to friction than large joints",
        "sensors": "14-bit joint encoders (3.8e-4 rad, a small magnetic encoder) with half a count of noise; "
                   "velocity noise 0.02 rad/s; torque from motor current, 1% of full scale",
        "base": "noisy truth: position 2 mm / orientation 5 mrad (0.5 s; a small robot's cheaper IMU), linear "
                "velocity 0.01 m/s (20 ms), angular velocity 3 mrad/s white",
        "model_error": "per-body mass +-20%, centre of mass +-5 mm (5% of its 0.1 m links), inertia +-20%",
    },
}

_REALISTIC: dict[str, RealismProfile] = {
    "biped": RealismProfile(
        name="realistic", robot="biped",
        actuator=Actuators(saturate=True, delay_s=0.002, bandwidth_hz=50.0),
        friction=JointFriction(coulomb_fraction=0.01, viscous_fraction=0.01),
        sensors=Sensors(encoder_bits=16, q_noise_rad=0.5 * 2 * math.pi / 2**16, v_noise_radps=0.01,
                        torque_noise_fraction=0.005),
        base=BaseState("noisy_truth", position_std_m=0.003, position_correlation_s=0.5, orientation_std_rad=0.003,
                       orientation_correlation_s=0.5, linear_velocity_std_mps=0.01, linear_velocity_correlation_s=0.02,
                       angular_velocity_std_radps=0.002, angular_velocity_correlation_s=0.0),
        model_error=ModelError(mass_fraction=0.2, com_m=0.02, inertia_fraction=0.2),
    ),
    "quadruped": RealismProfile(
        name="realistic", robot="quadruped",
        actuator=Actuators(saturate=True, delay_s=0.002, bandwidth_hz=100.0),
        friction=JointFriction(coulomb_fraction=0.03, viscous_fraction=0.02),
        sensors=Sensors(encoder_bits=14, q_noise_rad=0.5 * 2 * math.pi / 2**14, v_noise_radps=0.02,
                        torque_noise_fraction=0.01),
        base=BaseState("noisy_truth", position_std_m=0.002, position_correlation_s=0.5, orientation_std_rad=0.005,
                       orientation_correlation_s=0.5, linear_velocity_std_mps=0.01, linear_velocity_correlation_s=0.02,
                       angular_velocity_std_radps=0.003, angular_velocity_correlation_s=0.0),
        model_error=ModelError(mass_fraction=0.2, com_m=0.005, inertia_fraction=0.2),
    ),
}

#: ``PRESETS[robot][name]``: ``ideal`` (every effect off) and ``realistic`` per robot
PRESETS: dict[str, dict[str, RealismProfile]] = {
    robot: {"ideal": RealismProfile(name="ideal", robot=robot), "realistic": realistic}
    for robot, realistic in _REALISTIC.items()
}


def realism_profile(robot: str, name: str = "ideal", overrides: Mapping[str, Any] | None = None) -> RealismProfile:
    """The preset ``name`` of ``robot`` with ``overrides`` (``{"effect.field": value}``) applied. A robot without
    presets (e.g. example-robot-data's) has only ``ideal``: every effect off."""
    presets = PRESETS.get(robot, {"ideal": RealismProfile(name="ideal", robot=robot)})
    if name not in presets:
        raise UnknownNameError("plant profile", name, list(presets))
    profile = presets[name]
    return profile.with_overrides(overrides) if overrides else profile
