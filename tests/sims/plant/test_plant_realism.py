"""The plant realism profile (:mod:`sims.plant.realism`): one test per effect, on short runs or the plant itself.

Each effect is switched on alone (the others off through overrides) so that the property checked is the effect's:
the torque clamp engages and is logged; joint friction opposes motion with the stated Coulomb and viscous
magnitudes (against Pinocchio's dynamics of the same state); the delay shifts the applied torque by the stated time
and the bandwidth is a first-order lag; the sensors quantize and add noise of the stated size; the seeded model
error is reproducible and the replay rebuilds it from the log.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest

import sims.robots
from pipeline import RobotProfile, open_log
from pipeline.errors import InputError
from pipeline.replay import run_replay
from sims.plant import GroundParams, Plant
from sims.plant.actuators import ActuatorModel
from sims.plant.realism import (
    MODEL_STREAM,
    PRESETS,
    Actuators,
    BaseState,
    RealismProfile,
    Sensors,
    parse_overrides,
    realism_profile,
)
from sims.plant.sensors import SensorModel
from sims.run import MemorySink, prepare, record, simulate
from sims.scenarios import SEEDED_VARIATION, get_scenario

#: every effect off, to switch one on at a time
OFF = {"actuator.saturate": False, "actuator.delay_s": 0.0, "actuator.bandwidth_hz": 0.0,
       "friction.coulomb_fraction": 0.0, "friction.viscous_fraction": 0.0, "sensors.encoder_bits": 0,
       "sensors.q_noise_rad": 0.0, "sensors.v_noise_radps": 0.0, "sensors.torque_noise_fraction": 0.0,
       "base.source": "truth", "model_error.mass_fraction": 0.0, "model_error.com_m": 0.0,
       "model_error.inertia_fraction": 0.0}
MACHINE_NM = 1e-9  # a replay's eq-15 torque against the logged feedforward: rounding of the same computation
STEP_FRACTION = 0.01  # one 1 ms step differenced to an acceleration (first order; the base rotates meanwhile): 1%


def _only(**effect: object) -> dict[str, object]:
    return {**OFF, **{k.replace("__", "."): v for k, v in effect.items()}}


def _run(name: str, controller: str, duration_s: float, overrides: dict[str, object], **fields: object):
    sc = get_scenario(name).with_plant("realistic", overrides)
    if fields:
        sc = sc.with_overrides(**fields)
    setup = prepare(sc, controller, duration_s=duration_s)
    sink = MemorySink()
    return simulate(setup, sink), sink, setup


def test_profiles_are_data_with_overrides_and_a_metadata_form():
    """The presets: ``ideal`` has every effect off, ``realistic`` every one on, per robot; an override changes one
    field (strings from a command line converted to its type) and is recorded; unknown names and bad values are
    refused with one line naming them; the metadata form reads back to the same profile."""
    for robot, presets in PRESETS.items():
        assert presets["ideal"].is_ideal and not presets["realistic"].is_ideal, robot
        p = presets["realistic"]
        assert p.actuator.active and p.friction.active and p.sensors.active and p.base.active and p.model_error.active
    p = realism_profile("biped", "realistic", parse_overrides(["actuator.delay_s=0.004", "actuator.saturate=false"]))
    assert p.actuator.delay_s == 0.004 and p.actuator.saturate is False
    assert p.overrides == {"actuator.delay_s": 0.004, "actuator.saturate": False}
    assert RealismProfile.from_json(json.loads(json.dumps(p.to_json()))) == p
    with pytest.raises(InputError, match="unknown realism friction field 'bogus'"):
        p.with_overrides({"friction.bogus": 1})
    with pytest.raises(InputError, match="must be a number"):
        p.with_overrides({"actuator.delay_s": "soon"})
    with pytest.raises(InputError, match=r">= 0"):
        Actuators(delay_s=-1.0)
    with pytest.raises(InputError, match=r"EFFECT\.FIELD=VALUE"):
        parse_overrides(["delay"])


def test_torque_clamp_engages_and_is_logged():
    """With the limits at 5% of the URDF's (saturation alone), PD's command exceeds them: the applied torque never
    exceeds the limit, it equals the command clamped to it, and each clamp episode is a ``torque_clamp_start`` /
    ``torque_clamp_end`` pair naming the joint and its limit."""
    result, sink, setup = _run("biped_squat_slow", "pd", 0.3,
                               _only(actuator__saturate=True, actuator__effort_scale=0.05))
    limit = setup.actuators.limit_Nm
    effort = RobotProfile.from_spec(setup.spec).effort_limit_Nm
    np.testing.assert_allclose(limit, 0.05 * effort)
    command = sink.array("tau_ff") + sink.array("tau_fb")
    applied = sink.array("tau")
    assert np.any(np.abs(command) > limit)  # the clamp had something to do
    assert np.all(np.abs(applied) <= limit)
    np.testing.assert_array_equal(applied, np.clip(command, -limit, limit))
    starts = [e for e in result.events if e[1] == "torque_clamp_start"]
    ends = [e for e in result.events if e[1] == "torque_clamp_end"]
    assert starts and len(starts) == len(ends)
    names = setup.plant.map.joint_names
    for _, _, d in starts:
        assert d["limit_Nm"] == pytest.approx(limit[names.index(d["name"])])
        assert abs(d["value"]) > d["limit_Nm"]


def test_joint_friction_opposes_motion_with_the_stated_magnitude():
    """The realistic knee's friction (1% of its 150 N m effort limit, Coulomb, and 1% of it at its 8 rad/s velocity
    limit, viscous), alone on a floating biped without gravity or ground, its knee moving at 1 rad/s and no torque:
    the generalized force over one 1 ms step (Pinocchio's ``M qdd + h`` of DART's motion) is ``-(coulomb + viscous
    v)`` at the knee and zero everywhere else; a torque below the Coulomb level leaves the knee at rest, above it the
    knee accelerates with the difference."""
    spec = sims.robots.load("biped")
    model = spec.model()
    ground = GroundParams(model="penalty")
    plant = Plant(spec, model, ground, sim_dt=1e-3)
    plant.world.setGravity([0.0, 0.0, 0.0])
    model = spec.model()  # the reference: Pinocchio's dynamics without gravity either
    model.model.gravity = pin.Motion.Zero()
    rp = RobotProfile.from_spec(spec, model)
    coulomb, viscous = PRESETS["biped"]["realistic"].friction.per_joint(rp.effort_limit_Nm, rp.velocity_limit_radps)
    k = model.joint_index("l_knee_flex")
    assert coulomb[k] == pytest.approx(0.01 * 150.0) and viscous[k] == pytest.approx(0.01 * 150.0 / 8.0)
    only = np.zeros_like(coulomb)
    only[k] = 1.0
    plant.set_joint_friction(coulomb * only, viscous * only)  # the knee's alone: the others move freely
    q = model.neutral()
    q[2] = 5.0  # far above the ground
    q[7:] = model.joint_vector(spec.nominal_q)
    v = np.zeros(model.nv)
    v[6 + k] = 1.0
    plant.reset(q, v)
    plant.step(np.zeros(model.n_joints))
    _, v1 = plant.state()
    qdd = (v1 - v) / 1e-3
    gen = model.mass_matrix(q) @ qdd + model.bias(q, v)  # = S^T tau_friction (no other force acts)
    # DART's damping is implicit (-b v at the step's end): the viscous part lies between b v1 and b v
    lo, hi = sorted((coulomb[k] + viscous[k] * v1[6 + k], coulomb[k] + viscous[k] * v[6 + k]))
    tol = STEP_FRACTION * coulomb[k]
    assert -hi - tol <= gen[6 + k] <= -lo + tol
    np.testing.assert_allclose(np.delete(gen, 6 + k), 0.0, atol=tol)
    # stiction: 0.5 x coulomb at rest stays at rest; 2 x coulomb accelerates with (2 - 1) x coulomb
    for factor, moves in ((0.5, False), (2.0, True)):
        plant.reset(q, np.zeros(model.nv))
        tau = np.zeros(model.n_joints)
        tau[k] = factor * coulomb[k]
        plant.step(tau)
        _, v1 = plant.state()
        if not moves:
            assert abs(v1[6 + k]) < 1e-9
        else:
            gen = model.mass_matrix(q) @ (v1 / 1e-3) + model.bias(q, np.zeros(model.nv))
            assert gen[6 + k] == pytest.approx((factor - 1.0) * coulomb[k], abs=STEP_FRACTION * coulomb[k])


def test_delay_shifts_the_applied_torque_by_the_stated_time():
    """A 4 ms transport delay alone: the applied (logged) torque of every frame is the command of the frame 4 ms
    earlier, 2 control periods (the first frames: the steady state at the first command); a first-order bandwidth
    alone reaches 1 - 1/e of a step after one time constant."""
    delay_s = 0.004
    _, sink, setup = _run("biped_squat_slow", "pdff", 0.2, _only(actuator__delay_s=delay_s))
    frames = round(delay_s / (setup.plant.sim_dt * 2))
    command = sink.array("tau_ff") + sink.array("tau_fb")
    applied = sink.array("tau")
    np.testing.assert_array_equal(applied[frames:], command[:-frames])
    np.testing.assert_array_equal(applied[:frames], np.repeat(command[:1], frames, axis=0))
    act = ActuatorModel(Actuators(bandwidth_hz=10.0), np.array([np.inf]), 1e-3)
    act.step(np.zeros(1))
    y = [act.step(np.ones(1))[0] for _ in range(200)]
    tau_steps = 1.0 / (2 * math.pi * 10.0) / 1e-3  # 15.9 steps
    assert y[int(tau_steps) - 1] < 1 - math.exp(-1) < y[int(tau_steps)]


def test_sensors_quantize_and_add_the_stated_noise():
    """Encoder positions are multiples of 2 pi / 2^bits; the position, velocity and base errors have the stated
    standard deviations (10000 draws, 5% for sampling); a Gauss-Markov base error of correlation time T has lag-one
    autocorrelation exp(-dt / T); the same seed gives the same noise."""
    bits, dt = 12, 0.002
    res = 2 * math.pi / 2**bits
    sens = Sensors(encoder_bits=bits, q_noise_rad=0.0, v_noise_radps=0.02)
    base = BaseState("noisy_truth", position_std_m=0.003, position_correlation_s=0.5, angular_velocity_std_radps=0.002)
    q = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, np.linspace(-1, 1, 4)]
    v = np.zeros(10)

    def draws(seed: int) -> tuple[np.ndarray, np.ndarray]:
        m = SensorModel(sens, base, np.full(4, 10.0), dt, np.random.default_rng(seed))
        out = [m.measure(q, v) for _ in range(10000)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    qm, vm = draws(1)
    np.testing.assert_allclose(qm[:, 7:] / res, np.round(qm[:, 7:] / res), atol=1e-9)
    assert np.std(vm[:, 6:]) == pytest.approx(0.02, rel=0.05)
    assert np.std(vm[:, 3:6]) == pytest.approx(0.002, rel=0.05)
    e = qm[:, 0] - q[0]
    assert np.std(e) == pytest.approx(0.003, rel=0.3)  # correlated over 0.5 s: 40 s of samples
    assert np.corrcoef(e[:-1], e[1:])[0, 1] == pytest.approx(math.exp(-dt / 0.5), abs=1e-3)
    np.testing.assert_array_equal(draws(1)[1], vm)


def test_seeded_model_error_is_reproducible_and_replayed_from_the_log(tmp_path):
    """The model error alone: the same seed draws the same per-body parameters (and another seed others), the log
    records them, and its replay rebuilds the controller's model: the eq-15 torque reproduces the logged
    feedforward to rounding, while a replay with the URDF's model does not."""
    spec = sims.robots.load("biped")
    err = PRESETS["biped"]["realistic"].model_error
    a = err.draw(spec.model(), np.random.default_rng([3, MODEL_STREAM]))
    b = err.draw(spec.model(), np.random.default_rng([3, MODEL_STREAM]))
    c = err.draw(spec.model(), np.random.default_rng([4, MODEL_STREAM]))
    assert all(a[n].mass_kg == b[n].mass_kg and np.array_equal(a[n].com_m, b[n].com_m) for n in a)
    assert any(a[n].mass_kg != c[n].mass_kg for n in a)
    sc = get_scenario("biped_squat_slow").with_plant("realistic", _only(model_error__mass_fraction=0.2,
                                                                        model_error__com_m=0.02,
                                                                        model_error__inertia_fraction=0.2))
    sc = sc.with_overrides(seed=3, variation=SEEDED_VARIATION)
    path = tmp_path / "model_error.mcap"
    record(prepare(sc, "pdff", duration_s=0.2), path)
    with open_log(path) as log:
        logged = log.header.parameters["controller"]["model_body_inertias"]
    assert logged["l_thigh"]["mass_kg"] == a["l_thigh"].mass_kg
    assert run_replay(path)["tau_ff_max_error_Nm"] < MACHINE_NM
    from pipeline.replay import ReplayConfig

    assert run_replay(path, ReplayConfig(model_mass_scale=1.0))["tau_ff_max_error_Nm"] > 0.1
