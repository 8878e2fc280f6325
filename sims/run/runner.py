"""Run a scenario: plant (1 kHz) + controller (500 Hz, zero-order hold) + motion, into a sink.

Per control frame the sink gets the measured state (what the controller sees: the scenario's realism profile's
sensors and base state, :class:`~sims.plant.sensors.SensorModel`), the desired motion, ``qdd_des``, the
feedforward and feedback torques (their sum is the command), the measured applied torque (``tau``: the
actuators' output at the frame's first simulation step, after saturation, delay and bandwidth,
:class:`~sims.plant.actuators.ActuatorModel`, before joint friction, plus the torque sensor's noise) and the
controller's contact set; after the first simulation step of the frame it gets the ground-truth force at every
contact point (the penalty force computed from the state at the control instant). Events: contact switches, push
start and end, a fall (which ends the run; judged on the true state), foot slips and stumbles
(:class:`~sims.run.events.ContactMonitor`), torque clamps per joint (``torque_clamp_start`` / ``_end``), the
controller's departures from eq 15 (``id_limited_start`` / ``_end``, :mod:`sims.control.limits`), an interruption
(SIGINT/SIGTERM through :class:`~sims.run.signals.StopSignals`), the end.

Seeds (``scenario.seed``): the terrain (``default_rng(seed)``), the physical variation
(:class:`~sims.scenarios.Variation`), the sensor noise and the model error (:mod:`sims.plant.realism`), each its
own stream.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import sims.robots
from pipeline import BodyInertia, LogHeader, LogWriter, RobotModel, RobotProfile, RobotSpec, inertias_to_json
from pipeline.errors import InputError

from ..control.controller import Controller, ControllerConfig, Reference
from ..control.gains import Gains
from ..control.limits import ControlLimits
from ..control.motions import Motion
from ..control.reflexes import TerrainReflexes
from ..plant.actuators import ActuatorModel
from ..plant.foot_sensors import FootLoadSensors
from ..plant.plant import Plant
from ..plant.realism import MODEL_STREAM, SENSOR_STREAM, RealismProfile
from ..plant.sensors import SensorModel
from ..scenarios.scenario import CONTROL_DT_NS, Scenario
from .events import ContactEventCriteria, ContactMonitor, Episodes
from .signals import StopSignals
from .sinks import McapSink, Sink

ENFORCE_LIMITS = True
FOOT_SENSOR_STREAM = 0x5E45  # the foot sensors' noise: numpy.random.default_rng((seed, FOOT_SENSOR_STREAM))

__all__ = ["RunResult", "Setup", "controller_config", "initial_state", "prepare", "record", "simulate"]

Event = tuple[int, str, dict[str, Any]]


@dataclass(frozen=True)
class RunResult:
    scenario: str
    controller: str
    simulated_s: float
    frames: int
    fell: bool
    fall_time_s: float | None
    wall_s: float
    events: tuple[Event, ...]
    interrupted: str | None = None  # the signal (SIGINT, SIGTERM) that stopped the run early

    @property
    def realtime_factor(self) -> float:
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.inf


def controller_config(scenario: Scenario, controller: str, spec: RobotSpec, q0: np.ndarray,
                      mass_scale: float = 1.0, gain_scale: float = 1.0,
                      body_inertias: dict[str, BodyInertia] | None = None) -> ControllerConfig:
    """The controller of a scenario: ``pd``, ``pdff`` or ``pdff_weighted`` (eq 16 weights), its gains designed
    from its own model (``body_inertias``: the model error of a realistic plant) and capped for the actuators'
    delay and bandwidth (:meth:`Gains.design`), within the robot's limits when the scenario says so
    (:attr:`Scenario.within_limits`)."""
    if controller not in scenario.controllers:
        raise InputError(f"scenario {scenario.name!r} has controllers {list(scenario.controllers)}, "
                         f"not {controller!r}")
    model = spec.model(mass_scale=mass_scale, body_inertias=body_inertias)
    act = scenario.realism.actuator
    gains = Gains.design(spec, model, q0, scenario.gain_omega_rad_s, scenario.gain_zeta,
                         control_dt=CONTROL_DT_NS * 1e-9, kp_cap=scenario.gain_kp_cap,
                         kd_cap=scenario.gain_kd_cap, actuator_lag_s=Gains.loop_lag_s(act.delay_s, act.bandwidth_hz),
                         lag_capped_stance=scenario.lag_capped_stance)
    if gain_scale != 1.0:
        gains = gains.scaled(gain_scale)
    weights = None
    if controller == "pdff_weighted":
        weights = model.joint_vector(scenario.weights, default=1.0)
    mode = "pd" if controller == "pd" else "pdff"
    limits = None
    if scenario.within_limits:
        limits = ControlLimits(RobotProfile.from_spec(spec, model).effort_limit_Nm, mu=scenario.friction)
    return ControllerConfig(mode=mode, gains=gains, weights=weights, contact_mode=scenario.contact_mode,
                            mass_scale=mass_scale, body_inertias=body_inertias, limits=limits,
                            balance=scenario.balance, control_dt=CONTROL_DT_NS * 1e-9,
                            reference_leak_s=scenario.reference_leak_s,
                            balance_reference=scenario.balance_reference, drift_velocity=scenario.drift_velocity)


def initial_state(spec: RobotSpec, ref: Reference, sink_m: float, joint_offset_rad: np.ndarray | None = None,
                  base_xy_m: np.ndarray | None = None) -> np.ndarray:
    """Joints at the motion's start, base upright at ``base_xy_m`` (default 0), lowest contact point ``sink_m``
    below z = 0.

    ``joint_offset_rad`` (a seed's variation) moves the posture by its part that keeps the stance's contacts where
    they are (the offset, base fixed, projected on the null space of the stance's ``J_C`` with the base free: the
    base moves instead of the feet, to first order): joint offsets against planted feet would leave the PD
    fighting the closed chain for the whole run instead of a transient; joints stay within their limits."""
    model = spec.model()
    q = model.neutral()
    q[7:] = ref.q_des
    if joint_offset_rad is not None:
        names = spec.stance_contacts(ref.stance, "point")
        dv = np.concatenate([np.zeros(6), joint_offset_rad])
        if names:
            J = model.contact_jacobian(q, names)
            dv = dv - np.linalg.pinv(J, rcond=1e-10) @ (J @ dv)
        q = model.integrate(q, dv)
        lower, upper = model.model.lowerPositionLimit[7:], model.model.upperPositionLimit[7:]
        q[7:] = np.clip(q[7:], lower, upper)
    if base_xy_m is not None:
        q[0:2] = base_xy_m
    z = model.contact_positions(q, [c.name for c in spec.contact_points])[:, 2]
    q[2] = -float(np.min(z)) - sink_m
    return q


def _tilt(q: np.ndarray) -> float:
    """Angle (rad) between the base's z axis and the world's of a unit quaternion x, y, z, w in q[3:7]:
    ``2 atan2(|(x, y)|, |(z, w)|)`` (accurate at every angle, unlike ``acos(1 - 2 (x^2 + y^2))`` near 0)."""
    x, y, z, w = q[3:7].tolist()
    return 2.0 * math.atan2(math.hypot(x, y), math.hypot(z, w))


@dataclass
class Setup:
    """Everything a run needs, built once: plant, controller, motion and the log header."""

    scenario: Scenario
    controller_name: str
    spec: RobotSpec
    plant: Plant
    controller: Controller
    motion: Motion
    q0: np.ndarray
    duration_s: float
    contact_names: list[str]
    header: LogHeader
    actuators: ActuatorModel
    sensors: SensorModel  # what the controller and the log see of the joints and the base
    foot_sensors: FootLoadSensors | None = None  # the foot load cells (scenario.foot_sensing)
    reflexes: TerrainReflexes | None = None  # the stance set from sensed contact (scenario.reflexes)


def _varied_scenario(scenario: Scenario, n_joints: int) -> tuple[Scenario, dict[str, Any] | None]:
    """The scenario with its seed's physical variation drawn (the first push delayed), and the draw (None: none)."""
    if not scenario.variation.active:
        return scenario, None
    drawn = scenario.variation.draw(scenario.seed, n_joints)
    if scenario.pushes is not None and drawn["push_delay_s"] > 0:
        scenario = scenario.with_overrides(pushes=replace(scenario.pushes,
                                                          first_s=scenario.pushes.first_s + drawn["push_delay_s"]))
    return scenario, drawn


def _plant_json(profile: RealismProfile, robot: RobotProfile, coulomb: np.ndarray, viscous: np.ndarray,
                actuators: ActuatorModel) -> dict[str, Any]:
    """The log's ``parameters["plant"]``: the profile and the per-joint values it resolves to."""
    names = robot.joint_names

    def per_joint(a: np.ndarray) -> dict[str, float | None]:
        return {n: (float(x) if math.isfinite(x) else None) for n, x in zip(names, a.tolist(), strict=True)}

    return {**profile.to_json(), "resolved": {
        "effort_limit_Nm": per_joint(actuators.limit_Nm), "coulomb_friction_Nm": per_joint(coulomb),
        "viscous_friction_Nms_per_rad": per_joint(viscous), "delay_steps": actuators.delay_steps,
        "bandwidth_alpha_per_step": actuators.alpha, "encoder_resolution_rad": profile.sensors.resolution_rad}}


def _controller_json(controller: str, config: ControllerConfig, joint_names: tuple[str, ...], mass_scale: float,
                     gain_scale: float) -> dict[str, Any]:
    """The log's ``parameters["controller"]``: everything a replay needs to rebuild the controller's model."""
    out = {
        "name": controller,
        "mode": config.mode,
        "gains": config.gains.to_json(joint_names),
        "weights": None if config.weights is None else dict(zip(joint_names, config.weights.tolist(), strict=True)),
        "contact_mode": config.contact_mode,
        "model_mass_scale": mass_scale,
        "gain_scale": gain_scale,
        "balance": None if config.balance is None else {"kp": config.balance.kp, "kd": config.balance.kd},
        "reference_leak_s": config.reference_leak_s,
        "balance_reference": config.balance_reference,
        "drift_velocity": config.drift_velocity,
        "limits": None if config.limits is None else config.limits.to_json(joint_names),
    }
    if config.body_inertias is not None:
        out["model_body_inertias"] = inertias_to_json(config.body_inertias)
    return out


def prepare(
    scenario: Scenario,
    controller: str,
    *,
    duration_s: float | None = None,
    ground_model: str = "penalty",
    mass_scale: float = 1.0,
    gain_scale: float = 1.0,
    controller_inertias: dict[str, BodyInertia] | None = None,
) -> Setup:
    """Build the plant, controller and motion of ``scenario`` and the header its log will carry.
    ``controller_inertias``: the controller's model's bodies (link name -> parameters, e.g. a calibrated URDF's)
    instead of the realism profile's seeded model error; everything else (plant, sensors and their noise, the
    seed's variation) is the scenario's."""
    scenario = scenario.for_controller(controller)
    spec = sims.robots.load(scenario.robot)
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a positive number of seconds, got {duration_s!r}")
    control_dt = CONTROL_DT_NS * 1e-9
    plant_model = spec.model()
    profile = scenario.realism
    scenario, drawn = _varied_scenario(scenario, plant_model.n_joints)
    motion = scenario.motion(spec, plant_model, control_dt, scenario.duration_s, duration)
    q0 = initial_state(spec, motion(0.0), scenario.ground_sink_m,
                       None if drawn is None else np.array(drawn["joint_rad"]),
                       None if drawn is None else np.array(drawn["base_xy_m"]))
    bodies = _model_error(profile, plant_model, scenario.seed) if controller_inertias is None else controller_inertias
    config = controller_config(scenario, controller, spec, q0, mass_scale, gain_scale, bodies)
    ctrl = Controller(spec, config)
    ground = scenario.ground(plant_model.total_mass_kg, len(spec.contact_points), ground_model)
    plant = Plant(spec, plant_model, ground, sim_dt=scenario.sim_dt_ns * 1e-9, terrain=scenario.build_terrain(),
                  enforce_joint_limits=ENFORCE_LIMITS)
    robot = RobotProfile.from_spec(spec, plant_model, friction_coefficient=scenario.friction)
    coulomb, viscous = profile.friction.per_joint(robot.effort_limit_Nm, robot.velocity_limit_radps)
    if profile.friction.active:
        plant.set_joint_friction(coulomb, viscous)
    actuators = ActuatorModel(profile.actuator, robot.effort_limit_Nm, scenario.sim_dt_ns * 1e-9)
    sensors = SensorModel(profile.sensors, profile.base, robot.effort_limit_Nm, control_dt,
                          np.random.default_rng([scenario.seed, SENSOR_STREAM]))
    plant.reset(q0)
    foot_sensors = None if scenario.foot_sensing is None else FootLoadSensors(
        spec, plant, scenario.foot_sensing, (scenario.seed, FOOT_SENSOR_STREAM))
    reflexes = None if scenario.reflexes is None else TerrainReflexes(spec, ctrl.model, scenario.reflexes,
                                                                      motion.stance_at, control_dt)
    contact_names = spec.stance_contacts(list(spec.feet), scenario.contact_mode)  # the log's contact_active order
    joint_names = plant_model.joint_names
    params = {
        **scenario.parameters(),
        "run_duration_s": duration,
        "motion": motion.parameters(),
        "controller": _controller_json(controller, config, joint_names, mass_scale, gain_scale),
        "plant": _plant_json(profile, robot, coulomb, viscous, actuators),
        "ground": asdict(ground),
        "joint_limits_enforced": ENFORCE_LIMITS,
    }
    if drawn is not None:
        params["variation"] = {**scenario.variation.to_json(), "drawn": drawn}
    header = LogHeader(
        robot_spec=spec,
        joint_names=joint_names,
        contact_names=tuple(contact_names),
        truth_point_names=plant.point_names,
        scenario=scenario.name,
        controller=controller,
        seed=scenario.seed,
        control_dt_ns=CONTROL_DT_NS,
        sim_dt_ns=scenario.sim_dt_ns,
        parameters=params,
    )
    return Setup(scenario, controller, spec, plant, ctrl, motion, q0, duration, contact_names, header, actuators,
                 sensors,
                 foot_sensors, reflexes)


def _model_error(profile: RealismProfile, model: RobotModel, seed: int) -> dict[str, BodyInertia] | None:
    """The controller's per-body model error of this seed (None: the controller's model is the plant's)."""
    if not profile.model_error.active:
        return None
    return profile.model_error.draw(model, np.random.default_rng([seed, MODEL_STREAM]))


class _Loop:
    """The state of one run between control frames: events so far, stance, push, contact flags."""

    def __init__(self, setup: Setup, sink: Sink, criteria: ContactEventCriteria) -> None:
        self.setup, self.sink = setup, sink
        plant = setup.plant
        self.monitor = ContactMonitor(setup.spec.feet, plant.point_names, float(plant.skel.getMass()) * 9.81,
                                      plant.ground.friction, criteria)
        self.index = {n: i for i, n in enumerate(setup.contact_names)}
        self.events: list[Event] = []
        self.last_stance: tuple[str, ...] | None = None
        self.pushing = False
        self.active_of: dict[tuple[str, ...], np.ndarray] = {}  # contact_active flags per contact set
        self.predict = sink.wants_predicted_forces
        dt = CONTROL_DT_NS * 1e-9
        self.clamps = Episodes("torque_clamp", plant.map.joint_names, dt)
        self.limited = Episodes("id_limited", ("feedforward",), dt)
        self.ideal = setup.actuators.passthrough and setup.sensors.passthrough

    def event(self, t_ns: int, kind: str, detail: dict[str, Any]) -> None:
        self.events.append((t_ns, kind, detail))
        self.sink.event(t_ns, kind, detail)

    def fallen(self, t_ns: int, q: np.ndarray) -> bool:
        """A fall at this frame (base too low or too tilted): its event, and True."""
        fall = self.setup.scenario.fall
        tilt = _tilt(q)
        if q[2] < fall.min_height_fraction * self.setup.q0[2] or tilt > fall.max_tilt_rad:
            self.event(t_ns, "fall", {"base_height_m": float(q[2]), "tilt_rad": tilt})
            return True
        return False

    def control(self, t_ns: int, q: np.ndarray, v: np.ndarray) -> tuple[Reference, np.ndarray, np.ndarray]:
        """The controller at this frame on the measured state of the true ``q``, ``v`` (a contact switch event
        when the motion's stance changes; clamp and eq-15 episodes), to the sink. Returns the reference, the
        clamped command and the torque applied at the frame's first simulation step."""
        ref = self.setup.motion(t_ns * 1e-9)
        if self.setup.reflexes is not None and self.setup.foot_sensors is not None:
            ref, reflex_events = self.setup.reflexes(t_ns * 1e-9, q, ref, self.setup.foot_sensors.read())
            for kind, detail in reflex_events:
                self.event(t_ns, kind, detail)
        if ref.stance != self.last_stance:
            if self.last_stance is not None:
                self.event(t_ns, "contact_switch", {"from": list(self.last_stance), "to": list(ref.stance)})
            self.last_stance = ref.stance
        q_m, v_m = self.setup.sensors.measure(q, v)
        out = self.setup.controller.compute(q_m, v_m, ref, predict_forces=self.predict)
        active = self.active_of.get(out.contacts)
        if active is None:
            active = self.active_of[out.contacts] = np.zeros(len(self.index), dtype=bool)
            active[[self.index[c] for c in out.contacts]] = True
            active.flags.writeable = False  # shared by every frame with this contact set
        for kind, detail in self.limited.update([out.id_status != "eq15"], [0.0],
                                                {0: {"status": out.id_status}}):
            self.event(t_ns, kind, detail)
        if self.ideal:
            self.sink.frame(t_ns, q_m, v_m, ref, out, active)
            return ref, out.tau, out.tau
        act = self.setup.actuators
        command, clamped = act.clamp(out.tau)
        for kind, detail in self.clamps.update(clamped, out.tau, {i: {"limit_Nm": float(act.limit_Nm[i])}
                                                                   for i in np.flatnonzero(clamped)}):
            self.event(t_ns, kind, detail)
        applied = act.step(command)
        self.sink.frame(t_ns, q_m, v_m, ref, out._replace(tau=self.setup.sensors.measure_torque(applied)), active)
        return ref, command, applied

    def close_episodes(self, t_ns: int) -> None:
        """End events of the clamp and eq-15 episodes still open at the run's end."""
        for kind, detail in [*self.clamps.close(), *self.limited.close()]:
            self.event(t_ns, kind, detail)

    def push(self, t_ns: int, t: float) -> None:
        """The base push at simulation time ``t`` (s), its start and end events."""
        pushes = self.setup.scenario.pushes
        if pushes is None:
            return
        f = pushes.force_at(t)
        now = bool(f.any())
        if now != self.pushing:
            self.event(t_ns, "push_start" if now else "push_end", {"force_N": f.tolist()} if now else {})
            self.pushing = now
            self.setup.plant.set_base_force(f)
        elif now:  # (between pushes the plant's base force stays zero)
            self.setup.plant.set_base_force(f)

    def steps(self, t_ns: int, ref: Reference, command: np.ndarray, applied: np.ndarray) -> None:
        """The simulation steps of one control frame (the command held; ``applied`` at the first step, then the
        actuators' output); truth and contact events after the first."""
        plant = self.setup.plant
        t = t_ns * 1e-9
        forces = plant.joint_forces(applied)  # DART's generalized forces (ideal: the same for every step)
        stance_at = self.setup.motion.stance_at
        sim_dt_ns = self.setup.scenario.sim_dt_ns
        for s in range(CONTROL_DT_NS // sim_dt_ns):
            self.push(t_ns + s * sim_dt_ns, t + s * sim_dt_ns * 1e-9)
            if s and not self.ideal:
                forces = plant.joint_forces(self.setup.actuators.step(command))
            plant.step_forces(forces)
            if s == 0:
                self.sink.truth(t_ns, *plant.truth())
                soon = stance_at(t + self.monitor.criteria.touchdown_window_s)
                for kind, detail in self.monitor.update(t, ref.stance, soon, plant.force, plant.position):
                    self.event(t_ns, kind, detail)


def simulate(setup: Setup, sink: Sink, progress: Callable[[float], None] | None = None,
             contact_events: ContactEventCriteria | None = None, stop: StopSignals | None = None) -> RunResult:
    """Run a prepared scenario to its end (or a fall, or a signal caught by ``stop``), feeding ``sink``."""
    loop = _Loop(setup, sink, contact_events or ContactEventCriteria())
    control_dt = CONTROL_DT_NS * 1e-9
    n_frames = round(setup.duration_s / control_dt) + 1
    fall_t: float | None = None
    interrupted: str | None = None
    frames = 0
    t_wall = time.perf_counter()
    for k in range(n_frames):
        if stop is not None and stop.signal is not None:
            interrupted = stop.signal
            break
        t_ns = k * CONTROL_DT_NS
        state = setup.plant.finite_state()
        if state is None:
            loop.event(t_ns, "fall", {"reason": "non-finite state (simulation diverged)"})
        if state is None or loop.fallen(t_ns, state[0]):
            fall_t = t_ns * 1e-9
            break
        ref, command, applied = loop.control(t_ns, *state)
        frames += 1
        loop.steps(t_ns, ref, command, applied)
        if progress is not None and k % 250 == 0:
            progress(t_ns * 1e-9)
    end_ns = (frames - 1) * CONTROL_DT_NS if frames else 0
    events = loop.events
    loop.close_episodes(max(end_ns, events[-1][0] if events else 0))
    if interrupted is not None:
        loop.event(max(end_ns, events[-1][0] if events else 0), "interrupted",
                   {"signal": interrupted, "frames": frames})
    fell = fall_t is not None
    loop.event(max(end_ns, events[-1][0] if events else 0), "end", {"fell": fell, "frames": frames})
    wall = time.perf_counter() - t_wall
    simulated = max(frames - 1, 0) * control_dt
    return RunResult(setup.scenario.name, setup.controller_name, simulated, frames, fell, fall_t, wall, tuple(events),
                     interrupted)


def record(setup: Setup, path: str | Path, *, overwrite: bool = False,
           progress: Callable[[float], None] | None = None, stop: StopSignals | None = None,
           live: Any = None) -> RunResult:
    """Run a prepared scenario and write its log to ``path`` (refuses to overwrite unless told to).

    SIGINT or SIGTERM during the run ends it after the current frame (``stop``, or a :class:`StopSignals`
    of its own): the log gets an ``interrupted`` event and is closed properly; ``result.interrupted``
    names the signal. ``live``: a :class:`pipeline.viz.live.LiveViewer` the run is also streamed to, batch by batch
    (:class:`~sims.run.live.LiveSink`)."""
    with contextlib.ExitStack() as stack:
        if stop is None:
            stop = stack.enter_context(StopSignals())
        writer = stack.enter_context(LogWriter(path, setup.header, overwrite=overwrite))
        if live is None:
            return simulate(setup, McapSink(writer), progress, stop=stop)
        from .live import LiveSink, TeeSink  # only a live run imports rerun

        view = LiveSink(setup.header, live)
        try:
            result = simulate(setup, TeeSink(McapSink(writer), view), progress, stop=stop)
        except BaseException:
            view.abort()
            raise
        view.close()
        return result
