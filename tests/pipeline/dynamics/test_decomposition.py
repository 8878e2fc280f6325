"""The orthogonal-decomposition core (eq 15-17) against references that share no code with it.

Seeded random states on both robots; every stance the paper uses (biped single and double support,
as 6-D foot frames and as sole-corner points; quadruped with 2, 3 and 4 feet).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import STANCES, achievable_qdd, random_state
from references import kkt_forward, pinocchio_constraint_dynamics

import pipeline
from pipeline import (
    InputError,
    UnknownNameError,
    canonical_qr,
    contact_decomposition,
    householder_qr,
    inverse_dynamics,
    projector,
)

# qdd and generalized forces are O(1-1e3) here; double-precision solves of 22x22 systems with
# condition ~1e4 lose ~5 digits, so 1e-8 relative is a tight bound that a wrong formula misses by far.
TOL_DYN = 1e-8
# the same quantity computed by two algebraically equal paths (batched vs loop, basis changes)
TOL_SAME = 1e-12



@pytest.fixture
def stance(request, biped_spec, quadruped_spec, biped, quadruped):
    robot, feet, mode = STANCES[request.param]
    spec, model = (biped_spec, biped) if robot == "biped" else (quadruped_spec, quadruped)
    return spec, model, spec.stance_contacts(feet, mode)


def _scale(x):
    return max(1.0, float(np.max(np.abs(x))))


@pytest.mark.parametrize("stance", list(STANCES), indirect=True)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_eq15_torque_realises_qdd_des_in_kkt_dynamics(stance, seed):
    """Applying the eq-15 torque in a KKT forward dynamics gives qdd_des; J^T lambda (eq 17) matches."""
    spec, model, names = stance
    rng = np.random.default_rng(seed)
    q, v = random_state(model, spec, names, rng)
    fd, qdd_des, _ = achievable_qdd(model, q, v, names, rng)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des)
    qdd, _, f_ref = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, res.tau)
    np.testing.assert_allclose(qdd, qdd_des, rtol=0, atol=TOL_DYN * _scale(qdd_des))
    np.testing.assert_allclose(fd.J_c.T @ res.contact_forces, f_ref, rtol=0, atol=TOL_DYN * _scale(f_ref))
    np.testing.assert_allclose(res.generalized_contact_force, f_ref, rtol=0, atol=TOL_DYN * _scale(f_ref))
    assert res.residual < TOL_DYN * _scale(f_ref)


@pytest.mark.parametrize("stance", list(STANCES), indirect=True)
def test_eq15_torque_realises_qdd_des_in_pinocchio_constraint_dynamics(stance):
    """Pinocchio's own constraintDynamics, driven by the eq-15 torque, reproduces qdd_des and forces."""
    spec, model, names = stance
    rng = np.random.default_rng(7)
    q, v = random_state(model, spec, names, rng)
    fd, qdd_des, _ = achievable_qdd(model, q, v, names, rng)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des)
    qdd, f_ref = pinocchio_constraint_dynamics(model, q, v, res.tau, names)
    np.testing.assert_allclose(qdd, qdd_des, rtol=0, atol=TOL_DYN * _scale(qdd_des))
    np.testing.assert_allclose(res.generalized_contact_force, f_ref, rtol=0, atol=TOL_DYN * _scale(f_ref))


def test_diagnostics_report_rows_ranks_and_underactuation(biped_spec, biped, quadruped_spec, quadruped):
    """Rows, rank of J_C, rank of S_u Q^T S^T and the under-actuation flag per stance."""
    expect = {  # name: (rows, rank J, rank A, underactuated)
        "biped_single_6d": (6, 6, 16, False),
        "biped_single_points": (12, 6, 16, False),
        "biped_double_6d": (12, 12, 10, False),
        "biped_double_points": (24, 12, 10, False),
        "quadruped_2_feet": (6, 6, 11, True),
        "quadruped_3_feet": (9, 9, 9, False),
        "quadruped_4_feet": (12, 12, 6, False),
    }
    rng = np.random.default_rng(3)
    for key, (robot, feet, mode) in STANCES.items():
        spec, model = (biped_spec, biped) if robot == "biped" else (quadruped_spec, quadruped)
        names = spec.stance_contacts(feet, mode)
        q, v = random_state(model, spec, names, rng)
        fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
        r = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
        got = (int(r.n_rows), int(r.rank), int(r.rank_A), bool(r.underactuated))
        assert got == expect[key], f"{key}: (rows, rank J, rank A, underactuated) = {got}"
        assert np.isfinite(r.cond_A) == (not r.underactuated), key


def test_flight_is_underactuated_least_squares(biped):
    """k = 0 (flight): no failure; tau is the least-squares solution of S^T tau = M qdd + h."""
    rng = np.random.default_rng(4)
    q = biped.neutral()
    q[7:] = rng.uniform(-0.3, 0.3, biped.n_joints)
    v = rng.normal(size=biped.nv)
    M, h = biped.mass_matrix(q), biped.bias(q, v)
    qdd = rng.normal(size=biped.nv)
    r = inverse_dynamics(M, h, np.zeros((0, biped.nv)), qdd)
    b = M @ qdd + h
    np.testing.assert_allclose(r.tau, b[6:], atol=TOL_SAME * _scale(b))
    assert r.rank == 0 and r.underactuated and r.contact_forces.shape == (0,)
    np.testing.assert_allclose(r.residual, np.linalg.norm(b[:6]), rtol=1e-12)


def test_underactuated_torque_is_least_squares(quadruped_spec, quadruped):
    """Two point feet: for a qdd_des the robot cannot realise, tau minimises ||S_u Q^T (b - S^T tau)||."""
    names = quadruped_spec.stance_contacts(["fl_foot", "hr_foot"])
    rng = np.random.default_rng(5)
    q, v = random_state(quadruped, quadruped_spec, names, rng)
    fd = quadruped.frame_dynamics(q, v, names)
    qdd = rng.normal(size=quadruped.nv)
    r = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    assert r.underactuated and r.residual > 1e-3

    def unconstrained_residual(tau):
        dec = contact_decomposition(fd.J_c)
        Qu = dec.Q[:, dec.rank :]
        g = fd.M @ qdd + fd.h
        g[6:] -= tau
        return np.linalg.norm(Qu.T @ g)

    np.testing.assert_allclose(unconstrained_residual(r.tau), r.residual, rtol=1e-10)
    for _ in range(20):
        assert unconstrained_residual(r.tau + rng.normal(scale=0.1, size=12)) >= r.residual - 1e-12


@pytest.mark.parametrize("stance", ["biped_double_6d", "biped_double_points", "quadruped_4_feet"], indirect=True)
def test_identity_weights_give_minimum_norm_torque(stance):
    """W = I: every other torque achieving qdd_des (a null-space perturbation) has a larger norm."""
    spec, model, names = stance
    rng = np.random.default_rng(11)
    q, v = random_state(model, spec, names, rng)
    fd, qdd_des, tau0 = achievable_qdd(model, q, v, names, rng)
    res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des)
    # tau0 (random) also achieves qdd_des; so does any tau + z with z in null(S_u Q^T S^T)
    np.testing.assert_array_less(np.linalg.norm(res.tau), np.linalg.norm(tau0))
    dec = contact_decomposition(fd.J_c)
    A = dec.Q[:, dec.rank :].T[:, 6:]
    _, s, Vt = np.linalg.svd(A)
    null = Vt[np.count_nonzero(s > 1e-9 * s[0]) :].T
    assert null.shape[1] == model.n_joints - (model.nv - int(dec.rank))
    for _ in range(10):
        tau = res.tau + null @ rng.normal(size=null.shape[1])
        qdd, _, _ = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, tau)
        np.testing.assert_allclose(qdd, qdd_des, atol=TOL_DYN * _scale(qdd_des))
        assert np.linalg.norm(tau) > np.linalg.norm(res.tau)


def test_small_knee_weight_spares_the_knee(biped_spec, biped):
    """Weight 1e-5 on the left knee lowers its |torque| (the paper's reading of eq 16); qdd stays qdd_des."""
    names = biped_spec.stance_contacts(["l_foot", "r_foot"])
    w = np.ones(biped.n_joints)
    knee = biped.joint_index("l_knee_flex")
    w[knee] = 1e-5
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, v = random_state(biped, biped_spec, names, rng)
        fd, qdd_des, _ = achievable_qdd(biped, q, v, names, rng)
        r_eye = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des)
        r_w = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des, weights=w)
        assert abs(r_w.tau[knee]) < 0.01 * abs(r_eye.tau[knee]) + 1e-6
        qdd, _, _ = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, r_w.tau)
        np.testing.assert_allclose(qdd, qdd_des, atol=TOL_DYN * _scale(qdd_des))


def test_weights_follow_eq16_with_weights_in_place_of_W_inverse(biped_spec, biped):
    """tau equals diag(w) A^T (A diag(w) A^T)^-1 b, eq 16 with W^-1 = diag(w), from numpy's own QR."""
    names = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    rng = np.random.default_rng(13)
    q, v = random_state(biped, biped_spec, names, rng)
    fd, qdd_des, _ = achievable_qdd(biped, q, v, names, rng)
    w = rng.uniform(0.1, 10.0, biped.n_joints)
    k = fd.J_c.shape[0]
    Q, _ = np.linalg.qr(fd.J_c.T, mode="complete")
    A = Q[:, k:].T[:, 6:]
    b = Q[:, k:].T @ (fd.M @ qdd_des + fd.h)
    Winv = np.diag(w)
    tau_ref = Winv @ A.T @ np.linalg.solve(A @ Winv @ A.T, b)
    r = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des, weights=w)
    np.testing.assert_allclose(r.tau, tau_ref, atol=TOL_SAME * _scale(tau_ref) * 1e2)
    assert np.sum(r.tau**2 / w) < np.sum(inverse_dynamics(fd.M, fd.h, fd.J_c, qdd_des).tau ** 2 / w)


def test_point_contacts_and_6d_frames_give_the_same_projector(biped_spec, biped):
    """Two flat feet as 8 points (24 rows, rank 12) and as 2 frames (12 rows): same P, tau, foot wrenches."""
    pts = biped_spec.stance_contacts(["l_foot", "r_foot"], "point")
    frames = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    rng = np.random.default_rng(14)
    q, v = random_state(biped, biped_spec, pts, rng)
    fd_p, qdd, _ = achievable_qdd(biped, q, v, pts, rng)
    fd_f = biped.frame_dynamics(q, v, frames)
    rp = inverse_dynamics(fd_p.M, fd_p.h, fd_p.J_c, qdd)
    rf = inverse_dynamics(fd_f.M, fd_f.h, fd_f.J_c, qdd)
    assert (int(rp.rank), int(rf.rank)) == (12, 12)
    np.testing.assert_allclose(rp.P, rf.P, atol=TOL_SAME)
    np.testing.assert_allclose(rp.tau, rf.tau, atol=TOL_SAME * _scale(rf.tau) * 10)
    # resultant force and moment of each foot, about the foot frame origin, world axes
    pos = biped.contact_positions(q, pts)
    origin = biped.contact_positions(q, frames)
    lam = rp.contact_forces.reshape(8, 3)
    for foot in range(2):
        f = lam[4 * foot : 4 * foot + 4]
        r = pos[4 * foot : 4 * foot + 4] - origin[foot]
        wrench = np.concatenate([f.sum(0), np.cross(r, f).sum(0)])
        np.testing.assert_allclose(wrench, rf.contact_forces[6 * foot : 6 * foot + 6],
                                   atol=TOL_DYN * _scale(wrench))


@pytest.mark.parametrize("stance", ["biped_double_6d", "quadruped_3_feet", "biped_single_6d"], indirect=True)
def test_projector_and_forces_ignore_the_choice_of_Q(stance):
    """tau, lambda and P are unchanged when Q's columns flip sign or its null-space block rotates."""
    spec, model, names = stance
    rng = np.random.default_rng(15)
    q, v = random_state(model, spec, names, rng)
    fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
    Q, R, rank = canonical_qr(fd.J_c)
    k = int(rank)
    assert np.all(np.diagonal(R) > 0)
    np.testing.assert_allclose(Q[:, :k] @ R, fd.J_c.T, atol=TOL_SAME * _scale(fd.J_c))
    P, _, _ = projector(Q, rank)
    b = fd.M @ qdd + fd.h
    tau = P @ b
    r = b.copy()
    r[6:] -= tau
    lam = np.linalg.solve(R, Q[:, :k].T @ r)  # eq 17: R^-1 S_c Q^T r
    ref = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    np.testing.assert_allclose(tau, ref.tau, atol=TOL_SAME * _scale(tau) * 10)
    np.testing.assert_allclose(lam, ref.contact_forces, atol=TOL_SAME * _scale(lam) * 10)
    nv = model.nv
    for _ in range(5):
        signs = rng.choice([-1.0, 1.0], size=nv)
        rot, _ = np.linalg.qr(rng.normal(size=(nv - k, nv - k)))
        Q2 = Q * signs
        Q2[:, k:] = Q2[:, k:] @ rot
        R2 = R * signs[:k, None]
        P2, _, _ = projector(Q2, rank)
        np.testing.assert_allclose(P2, P, atol=TOL_SAME)
        lam2 = np.linalg.solve(R2, Q2[:, :k].T @ r)
        np.testing.assert_allclose(lam2, lam, atol=TOL_SAME * _scale(lam) * 10)


def test_raw_householder_Q_jumps_while_projector_does_not(biped_spec, biped):
    """A 2e-9 change of J_C flips LAPACK's Q by O(1); canonical Q and P move only O(||dJ||)."""
    names = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    rng = np.random.default_rng(16)
    q, _ = random_state(biped, biped_spec, names, rng)
    J = biped.contact_jacobian(q, names)
    J1, J2 = J.copy(), J.copy()
    J1[0, 0], J2[0, 0] = 1e-9, -1e-9  # Householder's sign choice follows the sign of this entry
    Qr1, _ = householder_qr(J1)
    Qr2, _ = householder_qr(J2)
    Qc1, _, _ = canonical_qr(J1)
    Qc2, _, _ = canonical_qr(J2)
    P1, _, _ = projector(Qc1, np.array(12))
    P2, _, _ = projector(Qr2, np.array(12))
    dJ = np.linalg.norm(J1 - J2)
    assert np.max(np.abs(Qr1[:, :12] - Qr2[:, :12])) > 0.5, "raw Q did not jump"
    assert np.max(np.abs(Qc1[:, :12] - Qc2[:, :12])) < 100 * dJ
    assert np.max(np.abs(P1 - P2)) < 100 * dJ


def test_batched_equals_per_frame_loop(biped_spec, biped):
    """A batch of frames with different contact sets (zero-row padding) equals a loop of single calls."""
    rng = np.random.default_rng(17)
    sets = [
        biped_spec.stance_contacts(["l_foot", "r_foot"], "point"),
        biped_spec.stance_contacts(["l_foot"], "point"),
        biped_spec.stance_contacts(["r_foot"], "6d"),
        [],
        biped_spec.stance_contacts(["l_foot", "r_foot"], "6d"),
    ] * 3
    qs, vs, qdds = [], [], []
    for names in sets:
        q, v = random_state(biped, biped_spec, names, rng)
        qs.append(q)
        vs.append(v)
        qdds.append(rng.normal(size=biped.nv))
    fd = biped.batch_dynamics(np.array(qs), np.array(vs), sets)
    w = rng.uniform(0.5, 2.0, (len(sets), biped.n_joints))
    batch = inverse_dynamics(fd.M, fd.h, fd.J_c, np.array(qdds), weights=w)
    for i, names in enumerate(sets):
        one = biped.frame_dynamics(qs[i], vs[i], names)
        r = inverse_dynamics(one.M, one.h, one.J_c, qdds[i], weights=w[i])
        m = one.J_c.shape[0]
        np.testing.assert_allclose(batch.tau[i], r.tau, atol=TOL_SAME * _scale(r.tau))
        np.testing.assert_allclose(batch.P[i], r.P, atol=TOL_SAME)
        np.testing.assert_allclose(batch.generalized_contact_force[i], r.generalized_contact_force,
                                   atol=TOL_SAME * _scale(r.generalized_contact_force))
        np.testing.assert_allclose(batch.contact_forces[i, :m], r.contact_forces,
                                   atol=TOL_SAME * _scale(r.generalized_contact_force))
        np.testing.assert_allclose(batch.contact_forces[i, m:], 0.0, atol=TOL_SAME)
        assert (batch.rank[i], batch.rank_A[i], batch.underactuated[i]) == (r.rank, r.rank_A, r.underactuated)
    # extra leading axes
    shaped = inverse_dynamics(fd.M.reshape(3, 5, 22, 22), fd.h.reshape(3, 5, 22), fd.J_c.reshape(3, 5, -1, 22),
                              np.array(qdds).reshape(3, 5, 22))
    assert shaped.tau.shape == (3, 5, 16)
    np.testing.assert_allclose(shaped.tau.reshape(15, 16),
                               inverse_dynamics(fd.M, fd.h, fd.J_c, np.array(qdds)).tau, atol=TOL_SAME * 1e3)


@pytest.mark.parametrize("stance", ["biped_double_6d", "biped_double_points", "quadruped_4_feet"], indirect=True)
def test_force_feedback_baseline_equals_eq15_given_the_exact_previous_torque(stance):
    """eq 6 with tau_prev = tau_15 predicts the eq-17 forces, and eq 8 then returns tau_15 itself."""
    spec, model, names = stance
    rng = np.random.default_rng(18)
    q, v = random_state(model, spec, names, rng)
    fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
    r = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    tau_ff, lam = pipeline.force_feedback_id_from_previous(fd.M, fd.h, fd.J_c, fd.Jdot_v, qdd, r.tau)
    np.testing.assert_allclose(tau_ff, r.tau, atol=TOL_DYN * _scale(r.tau))
    np.testing.assert_allclose(fd.J_c.T @ lam, r.generalized_contact_force,
                               atol=TOL_DYN * _scale(r.generalized_contact_force))
    # and with a wrong previous torque it is wrong: the baseline depends on its force estimate
    tau_bad, _ = pipeline.force_feedback_id_from_previous(fd.M, fd.h, fd.J_c, fd.Jdot_v, qdd, r.tau + 5.0)
    assert np.max(np.abs(tau_bad - r.tau)) > 0.1


def test_eq6_constrained_dynamics_matches_kkt(biped_spec, biped):
    """eq 6 (Delassus form with M^-1) gives the same qdd and forces as the KKT solve."""
    names = biped_spec.stance_contacts(["l_foot", "r_foot"], "point")
    rng = np.random.default_rng(19)
    q, v = random_state(biped, biped_spec, names, rng)
    fd = biped.frame_dynamics(q, v, names)
    tau = rng.normal(scale=20, size=biped.n_joints)
    lam, qdd = pipeline.constrained_contact_forces(fd.M, fd.h, fd.J_c, fd.Jdot_v, tau)
    qdd_ref, _, f_ref = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, tau)
    np.testing.assert_allclose(qdd, qdd_ref, atol=TOL_DYN * _scale(qdd_ref))
    np.testing.assert_allclose(fd.J_c.T @ lam, f_ref, atol=TOL_DYN * _scale(f_ref))


# ------------------------------------------------------------------------------------ bad input
def _good(biped_spec, biped):
    names = biped_spec.stance_contacts(["l_foot"], "6d")
    q, v = random_state(biped, biped_spec, names, np.random.default_rng(20))
    fd = biped.frame_dynamics(q, v, names)
    return fd.M, fd.h, fd.J_c, np.zeros(biped.nv)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda a: (a[0][:5], *a[1:]), "M must have shape"),
        (lambda a: (a[0], a[1][:-1], *a[2:]), "h has shape"),
        (lambda a: (a[0], a[1], a[2][:, :-1], a[3]), "J_c has 21 columns, expected nv=22"),
        (lambda a: (*a[:3], np.zeros(3)), "qdd_des has shape"),
        (lambda a: (a[0], np.full_like(a[1], np.nan), *a[2:]), "h contains 22 NaN/Inf"),
        (lambda a: (*a[:3], np.full(22, np.inf)), "qdd_des contains 22 NaN/Inf"),
        (lambda a: (a[0], a[1], [["x"] * 22], a[3]), "J_c is not a numeric array"),
    ],
)
def test_bad_arrays_raise_input_error(biped_spec, biped, mutate, message):
    """Wrong shapes and non-finite values raise InputError with a message naming the argument."""
    args = mutate(_good(biped_spec, biped))
    with pytest.raises(InputError, match=message):
        inverse_dynamics(*args)


@pytest.mark.parametrize(
    ("weights", "message"),
    [(np.zeros(16), "positive"), (-np.ones(16), "positive"), (np.ones(15), r"shape \(\.\.\., 16\)"),
     (np.full(16, np.nan), "NaN")],
)
def test_bad_weights_raise_input_error(biped_spec, biped, weights, message):
    """Non-positive, NaN or mis-sized weights raise InputError."""
    with pytest.raises(InputError, match=message):
        inverse_dynamics(*_good(biped_spec, biped), weights=weights)


def test_unknown_names_list_the_valid_ones(biped_spec, biped):
    """Unknown joint, contact, foot and link names raise UnknownNameError listing valid names."""
    with pytest.raises(UnknownNameError, match=r"unknown joint 'l_kne'.*l_knee_flex"):
        biped.joint_index("l_kne")
    with pytest.raises(UnknownNameError, match=r"unknown contact 'l_foot_c9'.*l_foot_c0"):
        biped.contact_jacobian(biped.neutral(), ["l_foot_c9"])
    with pytest.raises(UnknownNameError, match=r"unknown foot 'm_foot'.*l_foot"):
        biped_spec.stance_contacts(["m_foot"])
    with pytest.raises(UnknownNameError, match=r"unknown link 'nope'.*pelvis"):
        biped.add_contact(pipeline.Contact("x", "nope"))
    assert issubclass(UnknownNameError, pipeline.FbidError)


def test_canonical_qr_of_dependent_rows_is_a_continuous_basis(biped_spec, biped):
    """8 sole points (rank 12 of 24 rows): canonical Q is orthogonal, Q_c R = J^T, and it moves O(||dJ||)
    under a small change of the state, where the SVD basis (repeated singular values of two
    symmetric feet) may rotate freely."""
    names = biped_spec.stance_contacts(["l_foot", "r_foot"], "point")
    q = biped.neutral()
    q[2] = biped_spec.nominal_base_height_m
    q[7:] = biped.joint_vector(biped_spec.nominal_q)  # symmetric posture: repeated singular values
    J1 = biped.contact_jacobian(q, names)
    q2 = q.copy()
    q2[7:] += 1e-7
    J2 = biped.contact_jacobian(q2, names)
    Q1, R1, k1 = canonical_qr(J1)
    Q2, _, k2 = canonical_qr(J2)
    assert int(k1) == int(k2) == 12
    np.testing.assert_allclose(Q1.T @ Q1, np.eye(22), atol=TOL_SAME)
    np.testing.assert_allclose(Q1[:, :12] @ R1[:12], J1.T, atol=TOL_SAME * 10)
    dJ = np.linalg.norm(J1 - J2)
    assert np.max(np.abs(Q1[:, :12] - Q2[:, :12])) < 1e3 * dJ
    P1, _, _ = projector(Q1, k1)
    P2, _, _ = projector(Q2, k2)
    assert np.max(np.abs(P1 - P2)) < 1e3 * dJ
