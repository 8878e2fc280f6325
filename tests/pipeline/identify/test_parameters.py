"""The pieces of the identification against independent references: Pinocchio's own parametrizations, the
equations of motion from the model's M and h, the SVD of stacked rows, and a hand-built URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pipeline.dynamics.svd import contact_decomposition
from pipeline.identify.accumulate import RowFactor
from pipeline.identify.bodies import body_list, metric, pseudo_inertia
from pipeline.identify.regressor import friction_columns, null_space_rows, projected_rows, reference_rows
from pipeline.identify.solve import REFERENCE_RTOL, ParameterSpace, _reference_subspaces
from pipeline.identify.urdf_out import with_inertials
from pipeline.robot.model import RobotModel

ROUNDING = 1e-12  # relative: a few hundred floating-point operations on O(1) numbers


def _random_inertias(rng: np.random.Generator, n: int) -> list[pin.Inertia]:
    """Physical bodies: the rotational inertia ``tr(S) I - S`` of a random positive-definite second moment ``S``."""
    out = []
    for _ in range(n):
        B = rng.normal(scale=0.1, size=(3, 3))
        S = B @ B.T + 1e-3 * np.eye(3)
        m = rng.uniform(0.1, 5.0)
        out.append(pin.Inertia(m, rng.normal(scale=0.2, size=3), m * (np.trace(S) * np.eye(3) - S)))
    return out


def test_pseudo_inertia_matches_pinocchio_and_is_positive_exactly_for_physical_bodies():
    """``pseudo_inertia`` equals Pinocchio's ``PseudoInertia`` for random physical bodies (and is positive definite);
    a negative mass, or principal moments breaking the triangle inequality, make it indefinite."""
    rng = np.random.default_rng(0)
    for inertia in _random_inertias(rng, 20):
        pi = inertia.toDynamicParameters()
        J_ref = pin.PseudoInertia.FromDynamicParameters(pi).toMatrix()
        np.testing.assert_allclose(pseudo_inertia(pi), J_ref, rtol=0, atol=ROUNDING * np.abs(J_ref).max())
        assert np.linalg.eigvalsh(pseudo_inertia(pi))[0] > 0
    pi = pin.Inertia(1.0, np.zeros(3), np.diag([0.01, 0.01, 0.01])).toDynamicParameters()
    negative = pi.copy()
    negative[0] = -0.5
    triangle = pi.copy()
    triangle[4], triangle[6], triangle[9] = 0.001, 0.001, 0.01  # I_zz > I_xx + I_yy about the CoM
    for bad in (negative, triangle):
        assert np.linalg.eigvalsh(pseudo_inertia(bad))[0] < 0


def test_metric_is_the_affine_invariant_one():
    """``|G dpi|^2 = tr(J0^-1 J(dpi) J0^-1 J(dpi))`` for random deviations (the formula, evaluated directly)."""
    rng = np.random.default_rng(1)
    for inertia in _random_inertias(rng, 10):
        pi0 = inertia.toDynamicParameters()
        G = metric(pi0)
        J0i = np.linalg.inv(pseudo_inertia(pi0))
        for _ in range(5):
            d = rng.normal(size=10) * np.abs(pi0).max()
            Jd = pseudo_inertia(d)
            ref = np.trace(J0i @ Jd @ J0i @ Jd)
            np.testing.assert_allclose(np.sum((G @ d) ** 2), ref, rtol=1e-10)


def test_projected_rows_are_the_constraint_free_equations(biped_spec):
    """For random states in double support, ``A pi - b`` equals ``N^T (M qdd + h - S^T tau)`` computed from the
    model's own M and h (Pinocchio's crba/nle, not the regressor), ``N^T`` annihilates ``J_C^T``, and the friction
    columns are ``N^T S^T B_f``."""
    model = biped_spec.model()
    pm = model.model
    rng = np.random.default_rng(2)
    names = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    F = 8
    q = np.stack([pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq)) for _ in range(F)])
    v, a, tau = rng.normal(size=(F, pm.nv)), rng.normal(size=(F, pm.nv)), rng.normal(size=(F, pm.nv - 6))
    fd = model.batch_dynamics(q, v, names)
    dec = contact_decomposition(fd.J_c)
    NT = null_space_rows(dec)
    np.testing.assert_allclose(NT @ np.swapaxes(fd.J_c, -1, -2), 0.0, atol=1e-12)
    rows = projected_rows(pm, dec, None, q, v, a, tau, friction=True)
    pi = np.concatenate([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)])
    phi = rng.uniform(0.0, 2.0, 2 * model.n_joints)
    r = rows.A @ np.concatenate([pi, phi]) - rows.b
    gen = (fd.M @ a[:, :, None])[:, :, 0] + fd.h
    gen[:, 6:] += (friction_columns(v[:, 6:]) @ phi[:, None])[:, :, 0] - tau
    np.testing.assert_allclose(r, (NT @ gen[:, :, None])[:, :, 0], atol=1e-9 * np.abs(gen).max())


def test_row_factor_gives_the_sum_of_squares_of_its_rows():
    """Buffered, folded and merged factors give ``|A x - b|^2`` of the stacked rows (direct evaluation)."""
    rng = np.random.default_rng(3)
    parts = [rng.normal(size=(n, 6)) for n in (3, 5000, 40)]
    f = [RowFactor(6) for _ in parts]
    for acc, rows in zip(f, parts, strict=True):
        for chunk in np.array_split(rows, 7):
            acc.add(chunk)
    x = rng.normal(size=5)
    allrows = np.concatenate(parts)
    ref = float(np.sum((allrows[:, :5] @ x - allrows[:, 5]) ** 2))
    merged = RowFactor.merged(f, 6)
    np.testing.assert_allclose(merged.sum_squares(x), ref, rtol=1e-10)
    assert merged.rows == len(allrows)
    np.testing.assert_allclose(f[1].sum_squares(x), float(np.sum((parts[1][:, :5] @ x - parts[1][:, 5]) ** 2)),
                               rtol=1e-10)


def test_a_foot_always_in_6d_contact_is_hidden_and_the_reference_has_a_clear_gap(biped_spec):
    """Random states in double support (both feet 6-D) hide exactly each foot's 10 parameters beyond the structural
    null space, and the reference spectrum has a gap of many orders of magnitude at :data:`REFERENCE_RTOL`."""
    model = biped_spec.model()
    bodies = body_list(model.model, biped_spec.urdf_xml)
    space = ParameterSpace.build(bodies, model.joint_names, None)
    both = tuple(biped_spec.stance_contacts(["l_foot", "r_foot"], "6d"))
    flight = reference_rows(model, [()], False, 40)
    contact = reference_rows(model, [both], False, 40)
    structural, hidden, cand = _reference_subspaces(space, flight, contact)
    assert hidden.shape[1] == 20 and structural.shape[1] + hidden.shape[1] + cand.shape[1] == space.n_z
    for foot in ("l_foot", "r_foot"):
        i = next(k for k, b in enumerate(bodies) if b.name == foot)
        c = space.body_coords(i)
        np.testing.assert_allclose(np.sum(hidden[c] ** 2) + np.sum(structural[c] ** 2), 10.0, atol=1e-9)
    s = np.linalg.svd(contact @ space.T, compute_uv=False)
    s = s / s[0]
    kept = s[s > REFERENCE_RTOL]
    assert kept.min() > 1e3 * REFERENCE_RTOL and s[len(kept):].max(initial=0.0) < 1e-3 * REFERENCE_RTOL


def _with_fixed_link(xml: str) -> str:
    """The biped with a 0.5 kg sensor box rigidly attached (fixed joint) to the pelvis, off its centre."""
    extra = ('  <link name="imu_box">\n    <inertial>\n      <origin xyz="0.01 0.02 0.03" rpy="0.3 0 0.2"/>\n'
             '      <mass value="0.5"/>\n      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/>'
             '\n    </inertial>\n  </link>\n  <joint name="imu_fixed" type="fixed">\n'
             '    <origin xyz="0.05 0 0.1" rpy="0 0.1 0"/>\n    <parent link="pelvis"/>\n    <child link="imu_box"/>\n'
             '  </joint>\n')
    return xml.replace("</robot>", extra + "</robot>")


def test_urdf_rewrite_changes_only_inertials_and_keeps_fixed_links(biped_spec):
    """New parameters written into a URDF with a fixed-joint link: Pinocchio's model of the new text has exactly
    those body parameters, the fixed link's own ``<inertial>`` is untouched, and every line outside the changed
    ``<inertial>`` elements is as it was."""
    xml = _with_fixed_link(biped_spec.urdf_xml)
    pm = RobotModel.from_urdf(xml).model
    bodies = body_list(pm, xml)
    assert bodies[0].name == "pelvis" and bodies[0].fixed_links == ("imu_box",)
    rng = np.random.default_rng(4)
    new = []
    for b in bodies:
        inertia = pin.Inertia.FromDynamicParameters(b.own)
        own = pin.Inertia(inertia.mass * rng.uniform(0.8, 1.2), inertia.lever + rng.uniform(-0.02, 0.02, 3),
                          inertia.inertia * rng.uniform(0.8, 1.2)).toDynamicParameters()
        new.append(own + b.fixed)
    out = with_inertials(xml, bodies, np.array(new))
    pm2 = RobotModel.from_urdf(out).model
    for j, p in enumerate(new, start=1):
        np.testing.assert_allclose(pm2.inertias[j].toDynamicParameters(), p, rtol=0, atol=1e-13)
    old_lines, new_lines = xml.splitlines(), out.splitlines()
    assert len(old_lines) == len(new_lines)
    changed = [i for i, (a, b) in enumerate(zip(old_lines, new_lines, strict=True)) if a != b]
    assert all(old_lines[i].strip().startswith(("<origin", "<mass", "<inertia")) for i in changed)
    box = xml.index('<link name="imu_box">')
    assert out[out.index('<link name="imu_box">'):][:300] == xml[box:][:300]


def _pinocchio_rank(biped_spec, names: list, n_states: int, seed: int) -> int:
    """Rank of Pinocchio's own joint-torque regressor over random states, each projected on the null space of its
    contact Jacobian by SciPy's SVD-based ``null_space`` (no part of the identification's code but ``J_c``)."""
    from scipy.linalg import null_space

    model = biped_spec.model()
    pm, data = model.model, model.model.createData()
    rng = np.random.default_rng(seed)
    stack = []
    for _ in range(n_states):
        q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
        v, a = rng.normal(size=pm.nv), rng.normal(size=pm.nv)
        Y = np.asarray(pin.computeJointTorqueRegressor(pm, data, q, v, a))
        if names:
            J_c = model.batch_dynamics(q[None], v[None], names).J_c[0]
            Y = null_space(J_c).T @ Y
        stack.append(Y)
    return int(np.linalg.matrix_rank(np.concatenate(stack)))


def test_reference_subspaces_have_the_rank_of_pinocchios_regressor(biped_spec):
    """The structural null space has the dimension ``n_z - rank`` of Pinocchio's regressor stacked over random
    states in flight, and the candidate space (what a log in double support could identify) the rank of the regressor
    projected on the contact Jacobian's null space, computed independently (:func:`_pinocchio_rank`)."""
    model = biped_spec.model()
    bodies = body_list(model.model, biped_spec.urdf_xml)
    space = ParameterSpace.build(bodies, model.joint_names, None)
    both = biped_spec.stance_contacts(["l_foot", "r_foot"], "6d")
    flight = reference_rows(model, [()], False, 40)
    contact = reference_rows(model, [tuple(both)], False, 40)
    structural, hidden, cand = _reference_subspaces(space, flight, contact)
    assert structural.shape[1] == space.n_z - _pinocchio_rank(biped_spec, [], 40, seed=8)
    assert cand.shape[1] == _pinocchio_rank(biped_spec, list(both), 40, seed=9)
    assert hidden.shape[1] == space.n_z - structural.shape[1] - cand.shape[1]
