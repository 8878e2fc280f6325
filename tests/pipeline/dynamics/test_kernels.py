"""The compiled kernels (pipeline.dynamics.kernels) against numpy's LAPACK and the SVD path, to rounding.

Random matrices of the sizes the decomposition meets (and the edges: square, one column, zero and repeated columns,
graded scales, rank deficiency), the robots' contact Jacobians in every stance of the paper, and bad buffers (a
clear error, no crash).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import STANCES, achievable_qdd, random_state

from pipeline import contact_decomposition, inverse_dynamics, projector
from pipeline.dynamics import _kernels, kernels
from pipeline.dynamics.grouped import _fast_group, frame_basis
from pipeline.dynamics.svd import svd_contact_forces

EPS = np.finfo(float).eps


def _shapes_n_ge_k():
    return [(22, 8), (22, 12), (24, 12), (22, 1), (6, 6), (1, 1), (18, 17), (30, 3)]


@pytest.mark.parametrize(("n", "k"), _shapes_n_ge_k())
@pytest.mark.parametrize("mode", ["complete", "reduced"])
def test_qr_is_numpys_householder_qr(n, k, mode):
    """Q and R as numpy gives them, signs included (LAPACK's dlarfg convention), on random, graded, rank-deficient
    and partly zero matrices."""
    rng = np.random.default_rng(n * 100 + k)
    A = rng.normal(size=(40, n, k))
    A[1] *= np.logspace(0, -12, k)  # graded columns
    if k > 1:
        A[2, :, -1] = A[2, :, 0]  # a repeated column: rank deficient
        A[3, :, 1] = 0.0  # a zero column
    A[4, 1:, 0] = 0.0  # nothing below the first pivot: H_0 = I (tau 0)
    A[5] = 0.0
    Q, R = kernels.qr(A, mode)
    Qn, Rn = np.linalg.qr(A, mode=mode)
    scale = np.max(np.abs(A), axis=(-2, -1), keepdims=True) + 1e-300
    # Q and R are unique once the signs are fixed, except past a rank deficiency (the repeated column's residual
    # is rounding noise, whose reflector is anybody's): there only the factorization is compared
    unique = np.ones(A.shape[0], dtype=bool)
    unique[2] = k == 1
    np.testing.assert_allclose(Q[unique], Qn[unique], atol=64 * EPS)
    np.testing.assert_allclose((R / scale)[unique], (Rn[..., :k, :] / scale)[unique], atol=64 * EPS)
    # the factorization itself, whatever numpy does
    np.testing.assert_allclose(Q[..., :, :k] @ R, A, atol=64 * EPS * float(np.max(scale)))
    np.testing.assert_allclose(np.swapaxes(Q, -1, -2) @ Q, np.broadcast_to(np.eye(Q.shape[-1]), Q.shape[:-2] +
                                                                          (Q.shape[-1],) * 2), atol=64 * EPS)


@pytest.mark.parametrize(("p", "q"), [(6, 16), (16, 6), (6, 10), (6, 3), (8, 8), (12, 12), (1, 9), (9, 1), (3, 3)])
def test_singular_values_are_numpys(p, q):
    """One-sided Jacobi against numpy's SVD: every value to rounding of the largest, descending (zero, repeated and
    rank-1 matrices among them)."""
    rng = np.random.default_rng(p * 31 + q)
    A = rng.normal(size=(50, p, q))
    A[0] = 0.0
    if min(p, q) > 1:
        A[1, :, -1] = A[1, :, 0] if q > 1 else A[1, :, -1]
        A[2] = rng.normal(size=(p, 1)) @ rng.normal(size=(1, q))  # rank 1
    s = kernels.singular_values(A)
    sn = np.linalg.svd(A, compute_uv=False)
    np.testing.assert_allclose(s, sn, atol=32 * EPS * max(p, q) * float(np.max(sn)))
    assert np.all(np.diff(s, axis=-1) <= 0)


def test_singular_values_of_nan_are_nan_and_do_not_hang():
    A = np.ones((2, 6, 10))
    A[1, 2, 3] = np.nan
    s = kernels.singular_values(A)
    assert np.all(np.isfinite(s[0])) and np.all(np.isnan(s[1]))


def test_upper_inverse_and_gram_solve_are_numpys():
    rng = np.random.default_rng(3)
    U = np.triu(rng.normal(size=(30, 12, 12))) + 4.0 * np.eye(12)
    L = np.tril(rng.normal(size=(30, 12, 12)), -1)  # below the diagonal: not read
    X = kernels.upper_inverse(U + L)
    np.testing.assert_allclose(X, np.linalg.inv(U), atol=64 * EPS)
    assert np.all(np.isinf(kernels.upper_inverse(np.zeros((1, 3, 3))))[0, 2, 2])
    N = rng.normal(size=(30, 16, 10))
    ref = N @ np.linalg.inv(np.swapaxes(N, -1, -2) @ N)
    np.testing.assert_allclose(kernels.gram_solve(N), ref, atol=1e-12 * float(np.max(np.abs(ref))))
    N[0, :, 1] = N[0, :, 0]  # N^T N singular: NaN, no error
    assert np.all(np.isnan(kernels.gram_solve(N[:1])))


def _robot_jacobians(model, spec, feet, mode, frames, seed):
    rng = np.random.default_rng(seed)
    names = spec.stance_contacts(feet, mode)
    out = []
    for _ in range(frames):
        q, v = random_state(model, spec, names, rng)
        out.append(model.frame_dynamics(q, v, names).J_c)
    return np.array(out)


@pytest.fixture
def stance_J(request, biped_spec, quadruped_spec, biped, quadruped):
    robot, feet, mode = STANCES[request.param]
    spec, model = (biped_spec, biped) if robot == "biped" else (quadruped_spec, quadruped)
    return _robot_jacobians(model, spec, feet, mode, 12, 5)


@pytest.mark.parametrize("stance_J", list(STANCES), indirect=True)
def test_group_qr_and_null_projector_are_the_numpy_references(stance_J):
    """A group's factorization and its projector: the kernels against the numpy code they replaced, on the robots'
    contact Jacobians (the columns a representative frame picks, as the grouped path does)."""
    J = stance_J
    JT = np.swapaxes(J, -1, -2)
    k = int(contact_decomposition(J[:1]).rank[0])
    from pipeline.dynamics.grouped import _pivot_columns

    sel = np.arange(J.shape[1]) if k == J.shape[1] else _pivot_columns(JT[0], k)
    got = kernels.group_qr(J, sel)
    ref = kernels.reference_group_qr(J, sel)
    for name, a, b in zip(("Q", "C", "e2", "R_C", "R_C^-1", "C^+"), got, ref, strict=True):
        tol = 1e-28 if name == "e2" else 1e-11 * max(1.0, float(np.max(np.abs(b))))
        np.testing.assert_allclose(a, b, atol=tol, err_msg=name)
    N = np.ascontiguousarray(got[0][:, :, k:])
    if N.shape[-1] <= N.shape[-2] - 6:
        mu, P = kernels.null_projector(N)
        mu_ref, P_ref = kernels.reference_null_projector(N)
        np.testing.assert_allclose(mu, mu_ref, atol=1e-13)
        # P where the grouped path uses it: A = N_j^T well conditioned (its smallest singular value sqrt(1 - mu_1^2))
        used = np.sqrt(np.maximum(1.0 - mu[:, 0] ** 2, 0.0)) >= 0.125
        np.testing.assert_allclose(P[used], P_ref[used], atol=1e-12)
        if N.shape[1] - k == 12 and J.shape[1] == 6:  # two point feet of the quadruped: a base rotation unactuated
            np.testing.assert_allclose(mu[:, 0], 1.0, atol=1e-12)
        else:
            assert np.all(used)


@pytest.mark.parametrize("stance_J", list(STANCES), indirect=True)
def test_contact_qr_matches_the_svd_subspaces(stance_J):
    """The pivoted QR of one frame: the SVD's rank, range(B) = range(V_k) (equal orthogonal projectors), C = B^T J^T,
    E's column norms, and C^+ giving the SVD's minimum-norm forces; every frame certified."""
    J = stance_J
    rtol = 1e-9
    k, sel, Q, C, e2, s_min, Cp = kernels.contact_qr(J, rtol)
    dec = contact_decomposition(J, rtol)
    np.testing.assert_array_equal(k, dec.rank)
    rng = np.random.default_rng(0)
    for i in range(J.shape[0]):
        ki = int(k[i])
        B, V = Q[i][:, :ki], dec.Q[i][:, :ki]
        np.testing.assert_allclose(B @ B.T, V @ V.T, atol=1e-12)
        np.testing.assert_allclose(Q[i].T @ Q[i], np.eye(Q.shape[-1]), atol=1e-14)
        JT = J[i].T
        np.testing.assert_allclose(C[i][:ki], B.T @ JT, atol=1e-13)
        np.testing.assert_allclose(C[i][ki:], 0.0, atol=0.0)
        E = JT - B @ C[i][:ki]
        np.testing.assert_allclose(e2[i], np.sum(E * E, axis=0), atol=1e-28)
        s_k = dec.s[i][ki - 1]
        assert s_k / 2 ** 0.5 / np.sqrt(ki) <= s_min[i] <= s_k * (1 + 1e-12)
        r = rng.normal(size=J.shape[-1]) * 100.0
        lam_ref, _ = svd_contact_forces(contact_decomposition(J[i], rtol), r)
        lam = Cp[i][:, :ki] @ (B.T @ r)
        np.testing.assert_allclose(lam, lam_ref, atol=1e-10 * float(np.max(np.abs(lam_ref))))
        assert sorted(sel[i][:ki]) == sorted(set(sel[i][:ki])) and np.all(sel[i][ki:] == -1)
        assert frame_basis(J[i], rtol) is not None


@pytest.mark.parametrize("stance", list(STANCES))
def test_one_frame_inverse_dynamics_is_the_svd_path(stance, biped_spec, quadruped_spec, biped, quadruped):
    """A controller's single-frame call (the certified compiled QR, the normal-equation projector) against the SVD
    path assembled from its public pieces: tau, P, lambda, J^T lambda and the diagnostics to rounding."""
    robot, feet, mode = STANCES[stance]
    spec, model = (biped_spec, biped) if robot == "biped" else (quadruped_spec, quadruped)
    names = spec.stance_contacts(feet, mode)
    rng = np.random.default_rng(11)
    for _ in range(4):
        q, v = random_state(model, spec, names, rng)
        fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
        assert frame_basis(fd.J_c) is not None
        res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
        dec = contact_decomposition(fd.J_c)
        P, rank_A, cond = projector(dec.Q, dec.rank)
        b = fd.M @ qdd + fd.h
        tau = P @ b
        r = b.copy()
        r[6:] -= tau
        lam, fc = svd_contact_forces(dec, r)
        scale = max(1.0, float(np.max(np.abs(b))))
        np.testing.assert_allclose(res.P, P, atol=1e-12)
        np.testing.assert_allclose(res.tau, tau, atol=1e-12 * scale)
        np.testing.assert_allclose(res.generalized_contact_force, fc, atol=1e-12 * scale)
        np.testing.assert_allclose(res.contact_forces, lam, atol=1e-10 * scale)
        assert (int(res.rank), int(res.rank_A)) == (int(dec.rank), int(rank_A))
        np.testing.assert_allclose(float(res.cond_A), float(cond), rtol=1e-10)


def test_frame_basis_declines_a_rank_near_the_threshold(biped_spec, biped):
    """A singular value within the certificate's factor-2 margin of the rank threshold: no certificate, the SVD
    decides (and the one-frame call still equals the SVD path)."""
    J = _robot_jacobians(biped, biped_spec, ["l_foot"], "6d", 1, 2)[0]
    U, s, Vt = np.linalg.svd(J)
    rtol = 1e-9
    s2 = s.copy()
    s2[-1] = 1.5 * rtol * s[0]  # just above the threshold: the SVD keeps it, the margin does not certify it
    Jn = (U[:, : s.size] * s2) @ Vt[: s.size]
    assert frame_basis(Jn, rtol) is None
    assert frame_basis(J, rtol) is not None
    assert int(contact_decomposition(Jn, rtol).rank) == 6


def test_group_certificate_still_rejects_bad_picks(biped_spec, biped):
    """The grouped path with the kernel: a group whose frames lose a rank keeps the certified frames only."""
    J = _robot_jacobians(biped, biped_spec, ["l_foot", "r_foot"], "point", 6, 8)
    J[3, :, :] = 0.0
    J[3, 0, :] = 1.0  # rank 1: the group's pick of 12 columns cannot certify it
    g = _fast_group(J, np.arange(6), np.arange(J.shape[1]), 1e-9)
    assert g is not None and 3 not in g.idx and g.idx.size == 5


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: _kernels.householder_qr(np.zeros(5), 1, 3, 2, 3, np.zeros(9), np.zeros(4)), "A: buffer"),
        (lambda: _kernels.householder_qr(np.zeros(6), 1, 2, 3, 2, np.zeros(4), np.zeros(9)), "n >= k"),
        (lambda: _kernels.singular_values(np.zeros(6), 1, 2, 3, np.zeros(3)), "s: buffer"),
        (lambda: _kernels.group_qr(np.zeros(6), 1, 3, 2, np.array([1, 0]), 2, np.zeros(9), np.zeros(4),
                                   np.zeros(2), np.zeros(4), np.zeros(4), np.zeros(4)), "ascending"),
        (lambda: _kernels.projector(np.zeros(10), 1, 10, 1, np.zeros(1), np.zeros(39)), "P: buffer"),
        (lambda: kernels.qr(np.zeros((3, 2, 3))), "rows >= columns"),
        (lambda: kernels.qr(np.zeros(3)), "needs"),
    ],
)
def test_bad_buffers_raise_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_read_only_output_is_refused():
    Q = np.zeros(9)
    Q.flags.writeable = False
    with pytest.raises(TypeError):
        _kernels.householder_qr(np.zeros(6), 1, 3, 2, 3, Q, np.zeros(4))


def test_empty_batches_and_empty_matrices():
    """No frames, no columns, no rows: numpy's shapes and values, no error."""
    Q, R = kernels.qr(np.zeros((0, 5, 3)), "complete")
    assert Q.shape == (0, 5, 5) and R.shape == (0, 3, 3)
    Q, R = kernels.qr(np.ones((2, 4, 0)), "complete")
    np.testing.assert_array_equal(Q, np.broadcast_to(np.eye(4), (2, 4, 4)))
    assert R.shape == (2, 0, 0)
    assert kernels.singular_values(np.zeros((0, 3, 3))).shape == (0, 3)
    k, _, Q, C, _, _, Cp = kernels.contact_qr(np.zeros((1, 0, 7)), 1e-9)
    assert int(k[0]) == 0 and Q.shape == (1, 7, 7) and C.shape == (1, 0, 0) and Cp.shape == (1, 0, 0)
    np.testing.assert_array_equal(Q[0], np.eye(7))
    assert frame_basis(np.zeros((0, 7))) is None and frame_basis(np.zeros((3, 7))) is None


def test_frame_basis_reuses_only_the_same_jacobian(biped_spec, biped):
    """The one-entry reuse (a controller's two calls on one J_C): the same values and rtol give the same read-only
    result; any other bit or rtol is factored anew."""
    J = _robot_jacobians(biped, biped_spec, ["l_foot", "r_foot"], "point", 1, 4)[0]
    fb = frame_basis(J)
    assert fb is not None and frame_basis(J.copy()) is fb
    assert not fb.QT.flags.writeable and not fb.L.flags.writeable
    J2 = J.copy()
    J2[0, 7] = np.nextafter(J2[0, 7], np.inf)
    fb2 = frame_basis(J2)
    assert fb2 is not None and fb2 is not fb
    assert frame_basis(J, 1e-8) is not fb and frame_basis(J) is not fb  # rtol is part of the key
    np.testing.assert_allclose(frame_basis(J).QT, fb.QT, atol=0.0)


def test_random_shapes_agree_with_numpy():
    """300 random sizes (1-29 rows and columns, duplicated columns, zero matrices): every kernel against numpy on
    each, so an indexing error in any size shows as a wrong value (the kernels were also run under AddressSanitizer
    and UBSan on 3000 such draws, clean)."""
    rng = np.random.default_rng(2024)
    for _ in range(300):
        n, m = int(rng.integers(1, 30)), int(rng.integers(1, 30))
        J = rng.normal(size=(2, m, n))
        if m > 1 and rng.random() < 0.3:
            J[:, -1] = J[:, 0]
        if rng.random() < 0.05:
            J[:] = 0.0
        k, _, Q, C, e2, _, _ = kernels.contact_qr(J, 1e-9)
        s = np.linalg.svd(J, compute_uv=False)
        np.testing.assert_array_equal(k, np.count_nonzero(s > 1e-9 * np.maximum(s[:, :1], 1e-300), axis=1))
        for i in range(2):
            B = Q[i][:, : k[i]]
            np.testing.assert_allclose(Q[i].T @ Q[i], np.eye(n), atol=1e-13)
            np.testing.assert_allclose(C[i][: k[i]], B.T @ J[i].T, atol=1e-12 * max(1.0, np.abs(J).max()))
            np.testing.assert_allclose(e2[i], np.sum((J[i].T - B @ C[i][: k[i]]) ** 2, axis=0), atol=1e-24)
        kk = int(rng.integers(1, min(n, m) + 1))
        sel = np.sort(rng.choice(m, kk, replace=False))
        Jg = rng.normal(size=(2, m, n))
        for name, a, b in zip("Q C e2 Rc Ri Cp".split(), kernels.group_qr(Jg, sel), kernels.reference_group_qr(Jg, sel),
                              strict=True):
            np.testing.assert_allclose(a, b, atol=1e-9 * max(1.0, float(np.nanmax(np.abs(b)))), err_msg=name)
        p, q = int(rng.integers(1, 20)), int(rng.integers(1, 20))
        A = rng.normal(size=(2, p, q))
        np.testing.assert_allclose(kernels.singular_values(A), np.linalg.svd(A, compute_uv=False), atol=1e-13 * p * q)


def test_certificates_decline_jacobians_whose_squares_underflow():
    """A J_C at 1e-154 whose second row differs at 1e-162 has rank 2 (the SVD's), but the unscaled sums of squares
    lose that residual: outside the certificate's norm range the frame takes the SVD, in both fast paths."""
    a, d = 1e-154, 1e-162
    J = np.zeros((2, 7))
    J[0, 0] = J[1, 0] = a
    J[1, 1] = d
    assert int(contact_decomposition(J).rank) == 2
    assert frame_basis(J) is None
    res = inverse_dynamics(np.eye(7), np.ones(7), J, np.zeros(7))
    assert int(res.rank) == 2
    g = _fast_group(np.stack([J, J]), np.arange(2), np.arange(2), 1e-9)
    assert g is None  # both frames to the SVD
    np.testing.assert_array_equal(inverse_dynamics(np.stack([np.eye(7)] * 2), np.ones((2, 7)), np.stack([J, J]),
                                                   np.zeros((2, 7))).rank, [2, 2])
    assert frame_basis(J * 1e150) is not None  # the same shape at a sane scale is certified


def test_nan_propagates_and_bad_sizes_are_refused():
    """A NaN below a pivot reaches every output (it is not dropped as a zero subcolumn); sizes whose byte counts
    overflow, a float selection, complex input and wrong ranks are refused with an error, never a crash."""
    J = np.random.default_rng(0).standard_normal((1, 3, 8))
    J[0, 0, 5] = np.nan
    Q, C, e2, _, Ri, _ = kernels.group_qr(J, np.array([0, 1, 2]))
    assert np.isnan(Q).any() and np.isnan(C).any() and np.isnan(e2).any() and np.isnan(Ri).any()
    with pytest.raises(ValueError, match="out of range"):
        _kernels.upper_inverse(np.zeros(0), 1, 2**31, np.zeros(0))
    with pytest.raises(ValueError, match="out of range"):
        _kernels.singular_values(np.zeros(1), 2**61 + 1, 1, 1, np.zeros(1))
    with pytest.raises(ValueError, match="column indices"):
        kernels.group_qr(np.ones((1, 3, 8)), np.array([0.7, 1.2]))
    with pytest.raises(ValueError, match="needs"):
        kernels.group_qr(np.ones((3, 8)), np.array([0, 1]))
    with pytest.raises(ValueError, match="nv > 6"):
        kernels.null_projector(np.ones((1, 5, 2)))
    with pytest.raises(TypeError, match="real"):
        kernels.qr(np.ones((2, 3, 2), dtype=complex))
