"""``biped_excitation``'s trajectory (:class:`sims.control.motions.ExcitationMotion`): analytic derivatives, every joint
but the yaw joints excited, and both soles kept still by the joint motion alone (a closed chain the base can follow)."""

from __future__ import annotations

import numpy as np

from sims.scenarios import SCENARIOS

DT_S = 1e-5  # central differences' step (s)
#: central differences of a sum of sinusoids of at most 0.6 Hz (and the cubic ramp) at DT_S: truncation ~1e-10, rounding
#: ~1e-11 / DT_S (rad/s, rad/s^2)
DIFFERENCE_ATOL = 1e-5
#: the soles' velocity no base velocity can cancel, relative to the joints' contribution: measured 0.021 (the lateral
#: sway's parallelogram is exact only for straight legs: the hip's abduction axis turns with its flexion)
CHAIN_RTOL = 0.05


def _motion(biped_spec):
    sc = SCENARIOS["biped_excitation"]
    model = biped_spec.model()
    return sc.motion(biped_spec, model, 0.002, sc.duration_s, sc.duration_s), model


def test_velocities_and_accelerations_are_the_derivatives_of_the_positions(biped_spec):
    """During the ramp and after it, ``v_des`` and ``a_des`` equal the central differences of ``q_des`` and
    ``v_des``; every joint moves (more than 0.01 rad over the run) except the four yaw joints, which stay nominal."""
    motion, model = _motion(biped_spec)
    for t in (0.5, 1.7, 4.3, 11.0):
        lo, hi = motion(t - DT_S), motion(t + DT_S)
        r = motion(t)
        np.testing.assert_allclose(r.v_des, (hi.q_des - lo.q_des) / (2 * DT_S), atol=DIFFERENCE_ATOL)
        np.testing.assert_allclose(r.a_des, (hi.v_des - lo.v_des) / (2 * DT_S), atol=DIFFERENCE_ATOL)
    q = np.array([motion(t).q_des for t in np.arange(0.0, 12.0, 0.01)])
    span = q.max(axis=0) - q.min(axis=0)
    for j, name in enumerate(model.joint_names):
        assert (span[j] == 0.0) if name.endswith("_rot") else (span[j] > 0.01), (name, span[j])


def test_the_joint_motion_keeps_both_soles_still(biped_spec):
    """With both feet as 6-D contacts, a base velocity cancels the soles' velocity that the joints' reference velocity
    makes, to CHAIN_RTOL of it, through the run: the reference is a closed chain over planted feet."""
    motion, model = _motion(biped_spec)
    feet = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    for t in np.linspace(2.0, 12.0, 21):
        r = motion(t)
        q = model.neutral()
        q[7:] = r.q_des
        J = model.contact_jacobian(q, feet)
        rhs = -J[:, 6:] @ r.v_des
        v_base = np.linalg.lstsq(J[:, :6], rhs, rcond=None)[0]
        assert np.linalg.norm(J[:, :6] @ v_base - rhs) <= CHAIN_RTOL * np.linalg.norm(rhs), t
