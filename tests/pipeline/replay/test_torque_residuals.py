"""The two torque residuals of a robot's log (:func:`pipeline.replay.steps.torque_residuals`): ``tau - tau_id``,
which in double support holds the internal force between the feet, and the model residual ``tau - tau*``, the part
of the measured torque that no torque consistent with the dynamics has.

References that share no code with eq 15: the motion comes from the constrained forward dynamics (a KKT solve) of a
known torque, and the closest consistent torque from an equality-constrained least squares (another KKT solve)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import achievable_qdd, random_state

from pipeline.dynamics.decomposition import inverse_dynamics
from pipeline.replay.steps import torque_residuals

TWO_FEET = ["l_foot_frame", "r_foot_frame"]
#: Round-off of eq 15 and of the KKT solves on the biped (torques of tens of N m).
ROUNDOFF_NM = 1e-9


def _closest_consistent(M, h, J, qdd, tau_meas):
    """``argmin ||tau - tau_meas||`` over the torques ``tau`` for which some ``lambda`` gives
    ``M qdd + h = S^T tau + J^T lambda``: the KKT system of that least squares (variables ``tau, lambda``)."""
    nv, n, m = M.shape[0], M.shape[0] - 6, J.shape[0]
    C = np.hstack([np.vstack([np.zeros((6, n)), np.eye(n)]), J.T])  # (nv, n + m)
    H = np.zeros((n + m, n + m))
    H[:n, :n] = np.eye(n)
    K = np.block([[H, C.T], [C, np.zeros((nv, nv))]])
    rhs = np.concatenate([tau_meas, np.zeros(m), M @ qdd + h])
    return np.linalg.lstsq(K, rhs, rcond=None)[0][:n]


def _case(biped, biped_spec, names, seed, mass_scale=1.0):
    """A state in contact, the motion a known torque ``tau0`` produces on a robot with the masses times
    ``mass_scale`` (forward dynamics), and the nominal model's dynamics at that state."""
    rng = np.random.default_rng(seed)
    q, v = random_state(biped, biped_spec, names, rng)
    robot = biped_spec.model(mass_scale=mass_scale)
    _, qdd, tau0 = achievable_qdd(robot, q, v, names, rng)
    fd = biped.frame_dynamics(q, v, names)
    return fd, qdd, tau0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_internal_force_torque_has_no_model_residual(biped, biped_spec, seed):
    """Two feet down, a torque that produces the motion (forward dynamics of a random torque): it differs from the
    eq-15 least-norm torque by tens of N m (the internal force between the feet), yet its model residual is zero
    to round-off, and its consistent part ``tau - model residual`` is the torque itself."""
    fd, qdd, tau0 = _case(biped, biped_spec, TWO_FEET, seed)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    diff, model = torque_residuals(tau0, res)
    assert np.linalg.norm(diff) > 10.0  # a random 20 N m torque is far from the least-norm one
    np.testing.assert_allclose(diff, tau0 - res.tau, rtol=0, atol=0)
    np.testing.assert_allclose(model, 0.0, atol=ROUNDOFF_NM)


@pytest.mark.parametrize("seed", [0, 1])
def test_wrong_mass_shows_in_the_model_residual(biped, biped_spec, seed):
    """The motion of a robot 10 % heavier than the model, replayed with the nominal model: the model residual is
    the distance to the closest consistent torque (an independent least squares) and is tens of N m."""
    fd, qdd, tau0 = _case(biped, biped_spec, TWO_FEET, seed, mass_scale=1.1)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    _, model = torque_residuals(tau0, res)
    tau_star = _closest_consistent(fd.M, fd.h, fd.J_c, qdd, tau0)
    np.testing.assert_allclose(tau0 - model, tau_star, rtol=0, atol=ROUNDOFF_NM)
    assert np.linalg.norm(model) > 1.0


def test_one_foot_both_residuals_are_the_same(biped, biped_spec):
    """One 6-D foot down: ``A = S_u Q^T S^T`` is square and invertible, the consistent torque is unique, and the
    difference equals the model residual (the heavy robot's torque against the nominal model)."""
    fd, qdd, tau0 = _case(biped, biped_spec, ["l_foot_frame"], 3, mass_scale=1.1)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    diff, model = torque_residuals(tau0, res)
    np.testing.assert_allclose(model, diff, rtol=0, atol=ROUNDOFF_NM)
    np.testing.assert_allclose(tau0 - model, _closest_consistent(fd.M, fd.h, fd.J_c, qdd, tau0), atol=ROUNDOFF_NM)


def test_batched_frames_give_the_per_frame_residuals(biped, biped_spec):
    """Frames stacked (different contact sets padded to one J_C) give each frame's own residuals."""
    cases = [_case(biped, biped_spec, names, s, 1.1) for s, names in enumerate([TWO_FEET, ["r_foot_frame"], TWO_FEET])]
    m = max(fd.J_c.shape[0] for fd, _, _ in cases)
    J = np.stack([np.vstack([fd.J_c, np.zeros((m - fd.J_c.shape[0], fd.J_c.shape[1]))]) for fd, _, _ in cases])
    M = np.stack([fd.M for fd, _, _ in cases])
    h = np.stack([fd.h for fd, _, _ in cases])
    qdd = np.stack([c[1] for c in cases])
    tau = np.stack([c[2] for c in cases])
    diff, model = torque_residuals(tau, inverse_dynamics(M, h, J, qdd))
    for k, (fd, qdd_k, tau_k) in enumerate(cases):
        d1, m1 = torque_residuals(tau_k, inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_k))
        np.testing.assert_allclose(diff[k], d1, atol=ROUNDOFF_NM)
        np.testing.assert_allclose(model[k], m1, atol=ROUNDOFF_NM)
