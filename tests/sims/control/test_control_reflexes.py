"""Terrain reflexes (:mod:`sims.control.reflexes`) on the quadruped's crawl plan, without a simulator.

The "robot" here tracks perfectly: its measured joints are the reflexes' last joint targets, and the
foot loads are written by the test (a foot touches down when the test says so). What is checked is the
reflexes' own contract: the stance set from sensed contact, a swing stopped by an early touch-down and
held where it touched, a late touch-down extended down at the stated speed, and targets whose
velocities are the time derivative of their positions.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import sims.robots
from sims.control.gaits import CrawlGait, crawl_plan, foot_reference
from sims.control.reflexes import ContactEstimator, Reflexes, TerrainReflexes

DT = 0.002
GAIT = CrawlGait(stride_m=0.08, lift_m=0.05, shift_s=0.5, swing_s=0.4)  # the scenarios' crawl
LOADED_N = 5.0  # a stance foot's load in the test (N); the contact thresholds are 1.0 / 0.5 N
IK_TOL_M = 1e-8  # the reflexes solve the leg IK to 1e-9 m (8 Gauss-Newton steps from the plan's joints)
# central differences of positions sampled every 2 ms vs the reference's analytic velocity: the error is
# dt^2 / 6 times the third derivative (a minimum-jerk search start: up to ~2e3 rad/s^3 at the knee)
FD_TOL_RADPS = 2e-3


@pytest.fixture(scope="module")
def crawl():
    spec = sims.robots.load("quadruped")
    model = spec.model()
    plan = crawl_plan(spec, model, GAIT, dt_s=DT, duration_s=1.8)
    return spec, model, plan


def _sensed(crawl, q: np.ndarray, loads: np.ndarray, horizontal_N: float = 0.0) -> np.ndarray:
    """Foot sensor readings (n_feet, 3; each in its link's frame) of vertical world forces ``loads`` (N), plus
    ``horizontal_N`` along world -x, with the robot at ``q``."""
    spec, model, _ = crawl
    data = model.model.createData()
    pin.framesForwardKinematics(model.model, data, q)
    return np.array([data.oMf[model.model.getFrameId(foot_reference(spec, f))].rotation.T @ [-horizontal_N, 0, load]
                     for f, load in zip(spec.feet, loads, strict=True)])


def _run(crawl, load_of, t_end: float, config: Reflexes | None = None):
    """Step the reflexes from t = 0 to ``t_end``; ``load_of(foot, t, planned_stance)`` gives each vertical
    load (N). The measured base is the plan's (upright at the spec's standing height). Returns per frame
    (t, reference, events) and the reflexes."""
    spec, model, plan = crawl
    R = TerrainReflexes(spec, model, config or Reflexes(), plan.stance_at, DT)
    q = model.neutral()
    q[7:] = plan.q[0]
    out = []
    for k in range(round(t_end / DT) + 1):
        t = k * DT
        ref = plan(t)
        q[:2], q[2] = ref.base_xy[0], spec.nominal_base_height_m
        loads = np.array([load_of(f, t, f in ref.stance) for f in R.feet])
        new, events = R(t, q, ref, _sensed(crawl, q, loads))
        q = q.copy()
        q[7:] = new.q_des  # perfect tracking
        out.append((t, new, events))
    return out, R


def _foot_world(crawl, ref, foot: str) -> np.ndarray:
    """A foot's target in the plan's world: the plan's base x-y (z = 0: the base's height is left out, as in
    the reflexes) plus the leg's forward kinematics."""
    spec, model, _ = crawl
    data = model.model.createData()
    q = model.neutral()
    q[7:] = ref.q_des
    pin.framesForwardKinematics(model.model, data, q)
    p = data.oMf[model.model.getFrameId(foot_reference(spec, foot))].translation.copy()
    p[:2] += ref.base_xy[0]
    return p


def _events(out, kind: str) -> list[tuple[float, dict]]:
    return [(t, d) for t, _, evs in out for k, d in evs if k == kind]


def test_contact_estimator_hysteresis_and_debounce():
    """Contact turns on after two readings above 1.0 N, off after two below 0.5 N; readings between the
    thresholds, or a single reading across one, change nothing."""
    est = ContactEstimator(1, Reflexes())
    loads = [0.0, 1.2, 0.0, 1.2, 1.3, 0.8, 0.4, 0.7, 0.4, 0.3, 0.9]
    flags = [bool(est.update(np.array([x]))[0]) for x in loads]
    assert flags == [False, False, False, False, True, True, True, True, True, False, False]


def test_early_touchdown_stops_the_swing_and_holds_where_it_touched(crawl):
    """hl swings from 1.0 s to 1.4 s (plan). Its load rises at 1.30 s (u = 0.75, still 2.4 cm above the
    plan's landing): a touch-down "early" 2 frames later (debounce), hl in the stance set from then on
    (before the plan's 1.4 s), and after settling (50 ms) its target stays, to the IK tolerance, where the
    foot was at the touch-down, 3 mm lower (the preload), while the plan's foot would have gone on down."""
    t_touch = 1.30
    out, _ = _run(crawl, lambda f, t, st: LOADED_N if (st and f != "hl_foot") or (f == "hl_foot" and (
        t < 1.0 or t >= t_touch)) else 0.0, 1.8)
    (t_ev, d), = _events(out, "touchdown")
    assert d["foot"] == "hl_foot" and d["timing"] == "early"
    np.testing.assert_allclose(t_ev, t_touch + DT, atol=1e-9)
    k_ev = round(t_ev / DT)
    for t, ref, _ in out:
        assert ("hl_foot" in ref.stance) == (t < 1.0 or t >= t_ev - 1e-9), t
    p_touch = _foot_world(crawl, out[k_ev - 1][1], "hl_foot")  # the measured foot at the detection
    plan_land = _foot_world(crawl, crawl[2](1.4), "hl_foot")
    assert p_touch[2] - plan_land[2] > 0.02  # it stopped above the plan's (flat-ground) landing point
    hold = p_touch - np.array([0.0, 0.0, Reflexes().preload_m])
    for t, ref, _ in out[k_ev + round(Reflexes().settle_s / DT):]:
        np.testing.assert_allclose(_foot_world(crawl, ref, "hl_foot"), hold, atol=IK_TOL_M, err_msg=f"t = {t}")


def test_late_touchdown_extends_the_foot_down_until_it_senses_the_ground(crawl):
    """No load at hl's planned touch-down (1.4 s): a "search" event, hl out of the stance set, and its
    target goes down from the plan's landing point by ``v (tau - t_r / 2)`` after the ramp ``t_r`` (0.1 m/s,
    50 ms; 7.5 mm by 1.5 s, within the hind leg's reach while the body shifts forward); when the load comes
    (1.5 s) a "late" touch-down puts it back in the set."""
    c = Reflexes()
    t_load = 1.5
    out, _ = _run(crawl, lambda f, t, st: LOADED_N if (st and f != "hl_foot") or (f == "hl_foot" and (
        t < 1.0 or t >= t_load)) else 0.0, 1.8)
    (t_s, _), = _events(out, "search")
    np.testing.assert_allclose(t_s, 1.4, atol=1e-9)
    (t_td, d), = _events(out, "touchdown")
    assert d["timing"] == "late" and abs(t_td - (t_load + DT)) < 1e-9
    plan_land = _foot_world(crawl, out[round(t_s / DT)][1], "hl_foot")
    for t, ref, _ in out:
        if t_s + c.search_ramp_s <= t < t_td - 1e-9:
            assert "hl_foot" not in ref.stance
            depth = min(c.search_speed_mps * (t - t_s - c.search_ramp_s / 2), c.max_extension_m)
            np.testing.assert_allclose(_foot_world(crawl, ref, "hl_foot"), plan_land - [0, 0, depth],
                                       atol=IK_TOL_M, err_msg=f"t = {t}")
    assert "hl_foot" in out[-1][1].stance


@pytest.mark.parametrize("case", ["early", "late"])
def test_target_velocities_are_the_derivative_of_the_targets(crawl, case):
    """In swing, in the search and in a settled stance, ``v_des`` of the adapted reference equals the
    central difference of its ``q_des`` (to the sampling error ``FD_TOL_RADPS``), away from mode switches
    (3 frames) and from the 50 ms settling (whose rate is deliberately not asked of ``v_des``)."""
    t_touch = 1.30 if case == "early" else 1.5
    out, _ = _run(crawl, lambda f, t, st: LOADED_N if (st and f != "hl_foot") or (f == "hl_foot" and (
        t < 1.0 or t >= t_touch)) else 0.0, 1.8)
    switches = [t for t, _, evs in out if evs] + [1.0, 1.4]
    worst = 0.0
    for k in range(1, len(out) - 1):
        t = out[k][0]
        if min(abs(t - s) for s in switches) < 3 * DT or any(0 <= t - s < Reflexes().settle_s + 3 * DT
                                                                  for s in switches):
            continue
        fd = (out[k + 1][1].q_des - out[k - 1][1].q_des) / (2 * DT)
        worst = max(worst, float(np.abs(fd - out[k][1].v_des).max()))
    assert worst < FD_TOL_RADPS, worst


def test_support_load_is_the_vertical_force_within_the_cone(crawl):
    """The support load is the sensed force's vertical world component (the sensor reads in the shank's frame,
    the shanks lean 15-30 degrees): 5 N straight up reads 5 N; 5 N up with 4 N sideways (39 degrees from the
    vertical, inside the 45-degree cone) still 5 N; 3 N up with 4 N sideways (53 degrees: a box's wall) 0."""
    spec, model, plan = crawl
    R = TerrainReflexes(spec, model, Reflexes(), plan.stance_at, DT)
    q = model.neutral()
    q[2], q[7:] = spec.nominal_base_height_m, plan.q[0]
    _, X_m = R._kinematics(q[7:])
    n = len(spec.feet)
    for up, side, expected in ((5.0, 0.0, 5.0), (5.0, 4.0, 5.0), (3.0, 4.0, 0.0)):
        loads = R.support_loads(q, X_m, _sensed(crawl, q, np.full(n, up), side))
        np.testing.assert_allclose(loads, np.full(n, expected), atol=1e-12)


def test_planned_drift_keeps_the_measured_velocity_out_of_the_desired_accelerations(crawl):
    """``drift_velocity="planned"``: ``qdd_d`` is the same for any measured velocity (to rounding), and it
    satisfies ``J_C qdd_d = -Jdot_C(q, v_p) v_p`` at the plan's contact-consistent velocity ``v_p``;
    with ``"measured"`` a 0.5 rad/s change of one stance knee's velocity changes ``qdd_d``."""
    from sims.control.controller import Controller, ControllerConfig
    from sims.control.gains import Gains

    spec, model, plan = crawl
    ref = plan(1.2)  # hl swings; three feet in contact
    q = model.neutral()
    q[2], q[7:] = spec.nominal_base_height_m, ref.q_des
    rng = np.random.default_rng(3)
    v1 = np.concatenate([rng.normal(0, 0.05, 6), ref.v_des])
    v2 = v1.copy()
    v2[6 + model.joint_names.index("fl_knee_flex")] += 0.5
    gains = Gains(np.ones(12), np.full(12, 0.01))
    qdd = {}
    for mode in ("planned", "measured"):
        c = Controller(spec, ControllerConfig("pdff", gains, contact_mode="point", drift_velocity=mode))
        names = c.contacts_for(ref.stance)
        qdd[mode] = [c.desired_accelerations(q, v, ref, c.model.frame_dynamics(q, v, names)) for v in (v1, v2)]
    np.testing.assert_allclose(qdd["planned"][0], qdd["planned"][1], rtol=0, atol=1e-12)
    assert np.abs(qdd["measured"][0] - qdd["measured"][1]).max() > 1e-3
    J = model.contact_jacobian(q, names)
    v_p = np.concatenate([-np.linalg.lstsq(J[:, :6], J[:, 6:] @ ref.v_des, rcond=None)[0], ref.v_des])
    np.testing.assert_allclose(J @ qdd["planned"][0], -model.contact_drift(q, v_p, names), atol=1e-9)
