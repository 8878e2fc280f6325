"""The controller's limits (:mod:`sims.control.limits`) and gains within the actuators' reach (:class:`Gains`)."""

from __future__ import annotations

import numpy as np
import pytest

import sims.robots
from pipeline import RobotProfile, point_cone_rows, wrench_cone_rows
from pipeline.errors import InputError
from sims.control.gains import Gains
from sims.control.limits import ContactForceLimits, ControlLimits, shrink_polygon
from sims.run import Setup, prepare
from sims.scenarios import get_scenario

ROUNDING = 1e-12  # the same products summed in another order


@pytest.mark.parametrize(("robot", "mode"), [("biped", "point"), ("biped", "6d"), ("quadruped", "point")])
def test_contact_force_limits_act_on_each_foots_resultant(robot, mode, seeded_configuration):
    """The rows on eq 17's forces equal the rows built by hand on each flat foot's resultant wrench at its frame
    (the points' forces summed with their moments about it; a 6-D contact's own wrench), rotated into the foot and
    its sole shrunk by the margin, and on each point foot's force; at a seeded random configuration."""
    spec = sims.robots.load(robot)
    model = spec.model()
    prof = RobotProfile.from_spec(spec, model)
    lim = ControlLimits(prof.effort_limit_Nm, mu=0.8)
    q = seeded_configuration(model, spec, np.random.default_rng(1))
    names = spec.stance_contacts(list(spec.feet), mode)
    model.frame_dynamics(q, np.zeros(model.nv), names)
    fl = ContactForceLimits(prof, lim)(model, names)
    lam = np.random.default_rng(2).normal(size=fl.C.shape[1])
    _, P = model.contact_placements(names)
    col = {}
    row = 0
    for n in names:
        col[n] = row
        row += model.contacts[n].rows
    rows = []
    for foot in prof.feet:
        if foot.has_sole:
            Rf, o = model.contact_placements([foot.frame])
            if mode == "6d":
                w = lam[col[foot.frame]:col[foot.frame] + 6]
            else:
                w = np.zeros(6)
                for p in foot.points:
                    f = lam[col[p]:col[p] + 3]
                    w += np.concatenate([f, np.cross(P[names.index(p)] - o[0], f)])
            C, _ = wrench_cone_rows(Rf[0], shrink_polygon(foot.sole_polygon_m, lim.sole_margin_m), lim.pyramid_mu)
            rows.append(C @ w)
        else:
            rows += [point_cone_rows(lim.pyramid_mu)[0] @ lam[col[p]:col[p] + 3] for p in foot.points]
    np.testing.assert_allclose(fl.C @ lam, np.concatenate(rows), atol=ROUNDING * np.abs(fl.C).max() * 10)
    assert lim.pyramid_mu == pytest.approx(0.8 / np.sqrt(2))


def _contact_sets(spec) -> list[list[str]]:
    """The controller's sets (every foot by points, every foot by its 6-D frame, one foot) and mixed ones no mode
    builds: one foot's frame with its own points and the other feet's points; the points in reverse order."""
    feet = list(spec.feet)
    points = spec.stance_contacts(feet, "point")
    first_frame = spec.stance_contacts(feet[:1], "6d")
    return [points, spec.stance_contacts(feet, "6d"), spec.stance_contacts(feet[:1], "point"), first_frame + points,
            points[::-1]]


@pytest.mark.parametrize("robot", ["biped", "quadruped"])
def test_force_limit_margins_without_C_equal_Cs(robot, seeded_configuration):
    """``margins`` (each foot's rows on its resultant wrench, no ``C`` built) equals ``C lambda - d`` row by row on
    every contact set, at random forces of three magnitudes; ``violation`` is its maximum; a force that is not
    finite makes every margin and the violation NaN (never "within the limits", also in a column without rows), and
    a wrong length is refused."""
    spec = sims.robots.load(robot)
    model = spec.model()
    prof = RobotProfile.from_spec(spec, model)
    limits = ContactForceLimits(prof, ControlLimits(prof.effort_limit_Nm, mu=0.8))
    rng = np.random.default_rng(5)
    q = seeded_configuration(model, spec, rng)
    for names in _contact_sets(spec):
        model.frame_dynamics(q, np.zeros(model.nv), names)
        fl = limits(model, names)
        assert fl.n_forces == model.contact_rows(names) and fl.d.shape == (fl.C.shape[0],)
        for scale in (1e-3, 1.0, 1e3):
            lam = scale * rng.normal(size=fl.n_forces)
            lam[2::3] = np.abs(lam[2::3]) * rng.uniform(0.0, 3.0, size=lam[2::3].shape)  # some rows in, some out
            ref = fl.C @ lam - fl.d
            tol = ROUNDING * 10 * max(1.0, float(np.abs(fl.C).max(initial=0.0) * np.abs(lam).sum()))
            np.testing.assert_allclose(fl.margins(lam), ref, rtol=0, atol=tol, err_msg=str(names))
            assert fl.violation(lam) == (pytest.approx(float(ref.max()), abs=tol) if ref.size else 0.0)
        for bad in (np.nan, np.inf):
            lam = rng.normal(size=fl.n_forces)
            lam[-1] = bad  # the last contact: a point's or a frame's column
            assert np.isnan(fl.margins(lam)).all() and np.isnan(fl.violation(lam)) == bool(fl.d.size)
        with pytest.raises(InputError, match="act on"):
            fl.margins(np.zeros(fl.n_forces + 1))


def test_shrunk_sole_keeps_its_shape_inside():
    """A rectangle shrunk by 1 cm is the rectangle 1 cm smaller on every side; a margin larger than the sole
    leaves a smaller polygon of the same orientation inside it, never an inverted one."""
    rect = np.array([[-0.12, -0.08], [0.12, -0.08], [0.12, 0.08], [-0.12, 0.08]])
    np.testing.assert_allclose(shrink_polygon(rect, 0.01), rect * np.array([0.11 / 0.12, 0.07 / 0.08]), atol=1e-15)
    small = shrink_polygon(rect, 1.0)
    assert np.all(np.abs(small) < np.abs(rect)) and np.all(np.sign(small) == np.sign(rect))


#: the realistic profile without its seeded model error: the controller's model is the plant's, so the gains differ
#: only by what the actuators' lag does to them
_NO_MODEL_ERROR = {"model_error.mass_fraction": 0.0, "model_error.com_m": 0.0, "model_error.inertia_fraction": 0.0}


def _ideal_and_realistic(scenario: str) -> tuple[Setup, Setup]:
    """``scenario``'s PD+FF setup on the ideal plant and on the realistic one without model error."""
    sc = get_scenario(scenario)
    return (prepare(sc, "pdff", duration_s=0.01),
            prepare(sc.with_plant("realistic", _NO_MODEL_ERROR), "pdff", duration_s=0.01))


def test_swing_gains_are_capped_by_the_actuators_lag():
    """Ideal actuators give one set of gains (the zero-order hold's caps); a realistic profile's delay and bandwidth
    lower the caps of a leg whose foot is in the air, to ``I_free / (dt + lag)^2`` and ``/ (dt + lag)``, and keep the
    stance gains; the controller uses the swing gains on the joints of the feet not in its stance."""
    ideal, real = _ideal_and_realistic("biped_stepping")
    gi, gr = ideal.controller.config.gains, real.controller.config.gains
    assert not gi.scheduled and gr.scheduled
    np.testing.assert_array_equal(gr.kp, gi.kp)
    np.testing.assert_array_equal(gr.kd, gi.kd)
    act = real.scenario.realism.actuator
    T = 0.002 + Gains.loop_lag_s(act.delay_s, act.bandwidth_hz)
    i_free, _ = Gains.inertias(real.spec, real.controller.model, real.q0)
    sc = real.scenario
    assert np.all(gr.kp_swing <= sc.gain_kp_cap * i_free / T**2 * (1 + 1e-12))
    assert np.all(gr.kd_swing <= sc.gain_kd_cap * i_free / T * (1 + 1e-12))
    assert np.any(gr.kp_swing < gr.kp)
    kp, _ = real.controller.gains_for(("r_foot",))
    left = [real.controller.model.joint_index(j) for j in real.controller.model.joint_names if j.startswith("l_")]
    right = [real.controller.model.joint_index(j) for j in real.controller.model.joint_names if j.startswith("r_")]
    np.testing.assert_array_equal(kp[left], gr.kp_swing[left])
    np.testing.assert_array_equal(kp[right], gr.kp[right])


def test_the_quadrupeds_stance_gains_are_capped_by_the_lag_too():
    """The quadruped (``lag_capped_stance``): under the realistic actuators every gain, stance and swing, is capped
    for the loop's delay with the lag, ``kp = min(omega^2 I_load, kp_cap I_free / (dt + lag)^2)`` and ``kd`` alike,
    below the ideal plant's zero-order-hold caps; on the ideal plant the gains are those caps, as before."""
    ideal, real = _ideal_and_realistic("quadruped_flat")
    gi, gr = ideal.controller.config.gains, real.controller.config.gains
    sc, act = real.scenario, real.scenario.realism.actuator
    assert sc.lag_capped_stance and not gi.scheduled and not gr.scheduled
    i_free, i_load = Gains.inertias(real.spec, real.controller.model, real.q0)
    T = 0.002 + Gains.loop_lag_s(act.delay_s, act.bandwidth_hz)
    w = sc.gain_omega_rad_s
    np.testing.assert_allclose(gr.kp, np.minimum(w**2 * i_load, sc.gain_kp_cap * i_free / T**2), rtol=1e-12)
    np.testing.assert_allclose(gr.kd, np.minimum(2 * sc.gain_zeta * w * i_load, sc.gain_kd_cap * i_free / T),
                               rtol=1e-12)
    np.testing.assert_allclose(gi.kp, np.minimum(w**2 * i_load, sc.gain_kp_cap * i_free / 0.002**2), rtol=1e-12)
    assert np.all(gr.kp < gi.kp) and np.all(gr.kd < gi.kd)
