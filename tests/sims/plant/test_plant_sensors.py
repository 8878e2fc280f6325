"""The foot load cells (:class:`sims.plant.foot_sensors.FootLoadSensors`) and the plant's contact numerics."""

from __future__ import annotations

import numpy as np
import pytest

import sims.robots
from sims.plant import (
    Box,
    DartPinocchioMap,
    FootLoadSensors,
    FootSensing,
    GroundParams,
    PenaltyGround,
    Plant,
    Terrain,
    load_skeleton,
)
from sims.plant.plant import lightest_point_mass_kg


@pytest.fixture(scope="module")
def quadruped_plant():
    spec = sims.robots.load("quadruped")
    model = spec.model()
    plant = Plant(spec, model, GroundParams.for_robot(model.total_mass_kg, 4), sim_dt=5e-4)
    q = model.neutral()
    q[7:] = model.joint_vector(spec.nominal_q)
    q[2] = spec.nominal_base_height_m - 0.002  # feet 2 mm into the ground
    plant.reset(q)
    for _ in range(3):
        plant.step(np.zeros(model.n_joints))
    return spec, model, plant


def test_foot_sensors_read_the_ground_force_in_each_shank_frame(quadruped_plant):
    """Without noise each foot's reading is its ground force (the plant's, world frame) in its shank's frame
    (DART's body rotation), to rounding: turned back into the world it is the plant's force; the feet of a
    robot standing on the ground push up with 3.3-4.5 N each (25 N over four feet)."""
    spec, _, plant = quadruped_plant
    forces = FootLoadSensors(spec, plant, FootSensing(noise_N=0.0), seed=0).read()
    assert forces.shape == (4, 3)
    for k, foot in enumerate(spec.feet):
        (point,) = spec.feet[foot]
        i = plant.point_names.index(point)
        R = plant.skel.getBodyNode(spec.contact_points[i].link).getWorldTransform().matrix()[:3, :3]
        np.testing.assert_allclose(R @ forces[k], plant.force[i], rtol=0, atol=1e-12)
        assert 3.0 < plant.force[i][2] < 5.0


def test_load_cell_noise_is_seeded_with_the_stated_spread(quadruped_plant):
    """The same seed gives the same readings; 4000 readings of 0.1 N noise have a standard deviation
    within 5% of 0.1 N (the sampling error of a standard deviation over 4000 draws is 1.1%)."""
    spec, _, plant = quadruped_plant
    clean = FootLoadSensors(spec, plant, FootSensing(noise_N=0.0), seed=0).read()
    a = FootLoadSensors(spec, plant, FootSensing(noise_N=0.1), seed=7)
    b = FootLoadSensors(spec, plant, FootSensing(noise_N=0.1), seed=7)
    ra = np.array([a.read() for _ in range(1000)])
    np.testing.assert_array_equal(ra, np.array([b.read() for _ in range(1000)]))
    assert abs(float(np.std(ra - clean)) - 0.1) < 0.005


def test_lightest_point_mass_matches_darts_operational_inertia(quadruped_plant):
    """``lightest_point_mass_kg`` (Pinocchio) equals the least eigenvalue of DART's ``(J M^-1 J^T)^-1`` of
    the feet in the nominal posture (26 g for the quadruped's feet, sideways)."""
    spec, model, _ = quadruped_plant
    skel = load_skeleton(spec.urdf_xml, spec.name)
    q = model.neutral()
    q[2], q[7:] = spec.nominal_base_height_m, model.joint_vector(spec.nominal_q)
    DartPinocchioMap(skel, model).set_dart_state(skel, q)
    Minv = np.linalg.inv(np.asarray(skel.getMassMatrix()))
    masses = []
    for c in spec.contact_points:
        J = np.asarray(skel.getWorldJacobian(skel.getBodyNode(c.link), np.asarray(c.offset_m)))[3:]  # linear rows
        masses.append(np.linalg.eigvalsh(np.linalg.inv(J @ Minv @ J.T)).min())
    np.testing.assert_allclose(lightest_point_mass_kg(spec, model), min(masses), rtol=1e-8)
    assert 0.02 < min(masses) < 0.03


def test_wall_friction_viscous_slope_is_capped():
    """A point 2 mm into a box's side wall, sliding down it at 1 mm/s: the regularised friction would be
    ``mu f_n v / V_REG``; with the cap ``c_max`` it is ``c_max v`` when that is smaller (and unchanged when not)."""
    box = Box(x=0.5, y=0.0, size_x=0.1, size_y=0.1, height=0.03)
    ground = GroundParams.for_robot(2.56, 4)
    k, b, mu = ground.stiffness_N_per_m, ground.damping_Ns_per_m, ground.friction
    vz = -0.001
    fn = k * 0.002
    for cap, expected in ((10.0, -10.0 * vz), (1e9, -mu * fn * vz / PenaltyGround.WALL_V_REG_MPS)):
        penalty = PenaltyGround(ground, Terrain((box,)), 1, max_wall_viscous_Ns_per_m=cap)
        penalty.terrain_contact(0, 0.449, 0.0, 0.01, 0.0, 0.0, 0.0, k, b, mu)  # outside, then in through -x
        _, wall = penalty.terrain_contact(0, 0.452, 0.0, 0.01, 0.0, 0.0, vz, k, b, mu)
        np.testing.assert_allclose(wall, (-fn, 0.0, expected), rtol=1e-12)


FOOT_MASS_KG = 0.026  # the quadruped foot's least effective mass (test_lightest_point_mass_...)
PUSH_N = 3.0  # pressing the point into the wall
GRAVITY = 9.81


def _slide_down_a_wall(cap_Ns_per_m: float, dt_s: float, steps: int) -> np.ndarray:
    """A free point of mass ``FOOT_MASS_KG`` pushed 3 N into a box's -x side wall (entered through it, 1 cm
    above the ground), under gravity, integrated as DART does (semi-implicit Euler, the ground's forces
    from the state before each step); its vertical velocity after each step (m/s)."""
    box = Box(x=0.5, y=0.0, size_x=0.1, size_y=0.1, height=0.03)
    penalty = PenaltyGround(GroundParams.for_robot(2.56, 4), Terrain((box,)), 1, max_wall_viscous_Ns_per_m=cap_Ns_per_m)
    p, v = np.array([0.449, 0.0, 0.01]), np.zeros(3)
    penalty.reset([p.tolist()])
    penalty.forces([p.tolist()], [v.tolist()])  # outside the footprint
    p[0] = 0.451  # 1 mm behind the face: it came through the wall
    external_N = np.array([PUSH_N, 0.0, -FOOT_MASS_KG * GRAVITY])
    vz = []
    for _ in range(steps):
        (f,), _ = penalty.forces([p.tolist()], [v.tolist()])
        v = v + dt_s * (np.asarray(f) + external_N) / FOOT_MASS_KG
        p = p + dt_s * v
        vz.append(v[2])
    return np.array(vz)



def test_uncapped_wall_friction_oscillates_at_the_step_rate_and_the_cap_creeps_smoothly():
    """The rock board's chatter at its source. Pressed on a wall with f_n = 3 N, the regularised friction's
    slope ``mu f_n / V_REG`` = 300 N s/m gives ``c dt / m`` = 5.8 at 0.5 ms, beyond the explicit step's
    limit 2: the point's vertical velocity alternates every step (a period-2 limit cycle, +-3 cm/s,
    while the physical creep is -m g / c = -0.85 mm/s: the same model integrated at 0.1 ms, where
    ``c dt / m`` = 1.2, settles there). Capped at ``m / dt`` (``c dt / m`` = 1) it settles at the capped
    creep ``-m g / c_max`` with no alternation."""
    dt = 5e-4
    uncapped = _slide_down_a_wall(np.inf, dt, 400)
    d = np.diff(uncapped[-100:])
    assert np.all(d[1:] * d[:-1] < 0)  # every step reverses the acceleration: period 2
    assert np.ptp(uncapped[-100:]) > 0.03
    fine = _slide_down_a_wall(np.inf, 1e-4, 2000)
    creep = -FOOT_MASS_KG * GRAVITY / (1.0 * PUSH_N / PenaltyGround.WALL_V_REG_MPS)  # mu = 1
    np.testing.assert_allclose(fine[-10:], creep, rtol=1e-6)
    c_max = FOOT_MASS_KG / dt
    capped = _slide_down_a_wall(c_max, dt, 400)
    np.testing.assert_allclose(capped[-100:], -FOOT_MASS_KG * GRAVITY / c_max, rtol=1e-6)
    assert np.all(np.diff(capped) <= 1e-12)  # monotone from rest: no step-rate oscillation
