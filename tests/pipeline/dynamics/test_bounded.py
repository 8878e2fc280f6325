"""Inverse dynamics within limits (:func:`pipeline.bounded_inverse_dynamics`) against references that share no code
with it: the KKT system of the constrained forward dynamics (``tests/references.py``), the KKT conditions of the QP
solved with numpy on the active set, scipy's bounded least squares, and contact wrenches built by hand."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from helpers import achievable_qdd, random_state
from references import kkt_forward

import sims.robots
from pipeline import ForceLimits, bounded_inverse_dynamics, inverse_dynamics, point_cone_rows, wrench_cone_rows

ACTIVE_NM = 1e-7  # a torque this close to its bound is on it (the QP is solved to 1e-10)
QP_NM = 1e-6  # proxsuite's solution against the active set's exact KKT solve (its 1e-10 accuracy, conditioned)
QDD_TOL = 1e-8  # constrained forward dynamics of the solution against qdd_des: rounding of two KKT solves
LSQ_NM = 1e-5  # scipy.optimize.lsq_linear's own tolerance on the bounded least squares


@pytest.fixture(scope="module")
def stance():
    """The biped on both feet (8 sole-corner points) at a seeded random state, and an achievable ``qdd`` (the
    constrained forward dynamics of a random torque: consistent with the contacts)."""
    spec = sims.robots.load("biped")
    model = spec.model()
    names = spec.stance_contacts(["l_foot", "r_foot"], "point")
    rng = np.random.default_rng(7)
    q, v = random_state(model, spec, names, rng)
    fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
    return spec, model, names, fd, qdd


def _kkt_active_set(H, A, b, rows, vals):
    """min 1/2 x^T H x s.t. A x = b, rows x = vals (numpy KKT solve): x and the multipliers of ``rows``."""
    E = np.vstack([A, rows])
    e = np.concatenate([b, vals])
    n, m = H.shape[0], E.shape[0]
    K = np.block([[H, E.T], [E, np.zeros((m, m))]])
    sol = np.linalg.lstsq(K, np.concatenate([np.zeros(n), e]), rcond=1e-12)[0]
    return sol[:n], sol[n + A.shape[0]:]


def test_within_the_bounds_it_is_eq15_bit_for_bit(stance):
    """Bounds and force limits that eq 15 satisfies give eq 15's torque and forces exactly (status ``eq15``)."""
    _, model, _, fd, qdd = stance
    ref = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    big = np.full(model.n_joints, 1e4)
    res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -big, big)
    assert res.status == "eq15" and res.residual == 0.0
    np.testing.assert_array_equal(res.tau, ref.tau)
    np.testing.assert_array_equal(res.contact_forces, ref.contact_forces)


def test_redistribution_is_the_optimal_feasible_torque(stance):
    """With the joint eq 15 loads most bounded at a third of its eq-15 torque, the torque is redistributed: within
    every bound, realising ``qdd_des`` exactly (the KKT forward dynamics of the solution reproduces it), and optimal:
    it equals the numpy KKT solve of the QP on its active set, whose bound multipliers push the right way."""
    _, model, _, fd, qdd = stance
    tau15 = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd).tau
    i = int(np.argmax(np.abs(tau15)))
    hi, lo = np.full(model.n_joints, 1e4), np.full(model.n_joints, -1e4)
    hi[i], lo[i] = abs(tau15[i]) / 3, -abs(tau15[i]) / 3
    res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, lo, hi)
    assert res.status == "redistributed"
    assert np.all(res.tau <= hi + ACTIVE_NM) and np.all(res.tau >= lo - ACTIVE_NM)
    assert abs(res.tau[i]) == pytest.approx(abs(tau15[i]) / 3, abs=ACTIVE_NM)
    qdd_k, _, _ = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, res.tau)
    np.testing.assert_allclose(qdd_k, qdd, atol=QDD_TOL)
    # optimality: the unconstrained equations A tau = b_u (S_u Q^T from an SVD of J_c) plus the active bound
    _, s, Vt = np.linalg.svd(fd.J_c)
    k = int(np.sum(s > 1e-9 * s[0]))
    A, b_u = Vt[k:, 6:], Vt[k:] @ (fd.M @ qdd + fd.h)
    row = np.zeros((1, model.n_joints))
    row[0, i] = 1.0
    x, mult = _kkt_active_set(np.eye(model.n_joints), A, b_u, row, [res.tau[i]])
    np.testing.assert_allclose(res.tau, x, atol=QP_NM)
    # H x + E^T mu = 0: a bound that holds the optimum back has its multiplier of the bound's sign (KKT: mu >= 0 on
    # x_i <= hi, mu <= 0 on x_i >= lo)
    assert np.sign(mult[0]) == np.sign(res.tau[i]) and abs(mult[0]) > QP_NM


def test_without_a_feasible_torque_it_is_the_nearest_within_the_bounds(stance):
    """Single support with tight bounds: no torque within them realises ``qdd_des``; the result is the bounded least
    squares of the unconstrained equations (scipy's ``lsq_linear`` agrees), within the bounds, status ``clamped``
    with the residual it leaves."""
    spec, model, _, _, _ = stance
    names = spec.stance_contacts(["l_foot"], "point")
    rng = np.random.default_rng(3)
    q, v = random_state(model, spec, names, rng)
    fd, qdd, _ = achievable_qdd(model, q, v, names, rng, tau_scale=50.0)
    lim = np.full(model.n_joints, 5.0)
    res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -lim, lim)
    assert res.status == "clamped" and res.residual > 1.0
    assert np.all(np.abs(res.tau) <= lim)
    _, s, Vt = np.linalg.svd(fd.J_c)
    k = int(np.sum(s > 1e-9 * s[0]))
    A, b_u = Vt[k:, 6:], Vt[k:] @ (fd.M @ qdd + fd.h)
    ref = scipy.optimize.lsq_linear(A, b_u, bounds=(-lim, lim), tol=1e-12)
    np.testing.assert_allclose(res.tau, ref.x, atol=LSQ_NM)
    assert res.residual == pytest.approx(np.linalg.norm(A @ ref.x - b_u), abs=LSQ_NM)


def test_force_limits_are_kept_where_the_torque_can_move(stance):
    """A limit that eq 15's forces violate (the left foot's total normal force at most half of eq 15's): the
    redistributed torque keeps it (within the QP's accuracy), still realises ``qdd_des`` and stays in its bounds;
    limits eq 15 already meets leave it unchanged."""
    _, model, names, fd, qdd = stance
    ref = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd)
    C = np.zeros((1, fd.J_c.shape[0]))
    for n in names[:4]:  # the left foot's points: their z rows
        C[0, 3 * names.index(n) + 2] = 1.0
    fz = float((C @ ref.contact_forces)[0])
    big = np.full(model.n_joints, 1e4)
    res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -big, big, force_limits=ForceLimits(C, [0.5 * fz]))
    assert res.status == "redistributed" and res.force_violation <= 1e-6
    assert float((C @ res.contact_forces)[0]) <= 0.5 * fz + 1e-6
    np.testing.assert_allclose(kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, res.tau)[0], qdd, atol=QDD_TOL)
    same = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -big, big, force_limits=ForceLimits(C, [2.0 * fz]))
    np.testing.assert_array_equal(same.tau, ref.tau)


def test_wrench_cone_rows_catch_each_infeasible_wrench():
    """A flat foot's rows (a 0.24 x 0.16 m sole, mu 0.7, the foot rotated): a wrench pressing down with its centre of
    pressure inside the sole and its tangential force inside the pyramid passes; a pulling one fails the unilateral
    row (and with it every row that scales with the normal force), one sliding outside the pyramid and one with its
    centre of pressure beyond an edge fail exactly their row."""
    sole = np.array([[-0.12, -0.08], [0.12, -0.08], [0.12, 0.08], [-0.12, 0.08]])
    R = np.array([[np.cos(0.4), -np.sin(0.4), 0.0], [np.sin(0.4), np.cos(0.4), 0.0], [0.0, 0.0, 1.0]])
    C, d = wrench_cone_rows(R, sole, 0.7)

    def world(f_local, cop_local):
        f = np.asarray(f_local, dtype=float)
        p = np.array([*cop_local, 0.0])
        return np.concatenate([R @ f, R @ np.cross(p, f)])  # the force at the CoP, moment about the origin

    def failing(w):
        return set(np.flatnonzero(C @ w - d > 1e-9))

    assert failing(world([10.0, -5.0, 300.0], [0.05, -0.03])) == set()
    assert 0 in failing(world([0.0, 0.0, -50.0], [0.0, 0.0]))
    assert failing(world([250.0, 0.0, 300.0], [0.0, 0.0])) == {1}
    assert failing(world([0.0, 0.0, 300.0], [0.15, 0.0])) == {5 + 1}  # beyond the +x edge (the second one)
    Cp, dp = point_cone_rows(0.5)
    assert set(np.flatnonzero(Cp @ [1.0, 0.0, 10.0] - dp > 0)) == set()
    assert set(np.flatnonzero(Cp @ [0.0, 6.0, 10.0] - dp > 0)) == {3}


def _distinct_solutions(solve, repeats: int = 150) -> int:
    """How many different bit patterns ``solve()`` returns when called ``repeats`` times between allocations of
    random sizes (each call's buffers then fall elsewhere in memory)."""
    rng = np.random.default_rng(0)
    held, seen = [], set()
    for _ in range(repeats):
        held.append(np.empty(int(rng.integers(1, 400))))
        seen.add(solve().tobytes())
    return len(seen)


@pytest.mark.parametrize("fraction", [0.9, 0.5])
def test_the_qp_solution_does_not_depend_on_where_its_buffers_fall(fraction):
    """The QPs give the same bits wherever their work buffers fall: proxsuite's portable build is loaded. The
    quadruped on four feet at a seeded state, each point in its friction pyramid (mu 0.3) and every torque bound at
    ``fraction`` of eq 15's largest: its AVX2 build gave 2 different solutions in 150 calls of each of these
    problems (and of 20 of 24 such problems of the two robots), the portable build 1; a simulation through them
    differed from run to run of one seed. And a fresh process that imports ``pipeline`` loads the portable build; one
    that imported proxsuite first is warned (on a CPU where its package picks a vector build)."""
    import subprocess
    import sys

    spec = sims.robots.load("quadruped")
    model = spec.model()
    names = spec.stance_contacts(list(spec.feet), "point")
    rng = np.random.default_rng(0)
    q, v = random_state(model, spec, names, rng)
    fd, qdd, _ = achievable_qdd(model, q, v, names, rng)
    Cp, d = point_cone_rows(0.3)
    limits = ForceLimits(np.kron(np.eye(len(names)), Cp), np.tile(d, len(names)))
    bound = fraction * np.abs(inverse_dynamics(fd.M, fd.h, fd.J_c, qdd).tau).max() * np.ones(model.n_joints)
    res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -bound, bound, force_limits=limits)
    assert res.status in {"no_force_limits", "clamped"}  # a QP was solved
    assert _distinct_solutions(lambda: bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -bound, bound,
                                                                force_limits=limits).tau) == 1
    code = "import pipeline, proxsuite; print(proxsuite._submodule.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["proxsuite.proxsuite_pywrap"]
    # proxsuite imported first keeps the build its package picked, and pipeline says so
    first = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", "import proxsuite, pipeline"],
                           capture_output=True, text=True)
    assert (first.returncode != 0) == ("proxsuite.proxsuite_pywrap_" in first.stderr)
    assert first.returncode == 0 or "imported before pipeline" in first.stderr
