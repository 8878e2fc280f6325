"""Joints in stiction (``--stiction-radps``): their torque is removed from the constraint-free equations like a contact
force, and the options' one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.dynamics.decomposition import inverse_dynamics
from pipeline.errors import InputError
from pipeline.identify.collect import locked_joint_rows
from pipeline.identify.regressor import projected_rows
from pipeline.identify.run import IdentifyConfig

FRAMES = 8
STICK_RADPS = 0.03
#: the rows' dependence on a locked joint's torque: zero up to the decomposition's rounding (N m per N m)
ROUNDING = 1e-10


def test_locked_joints_torque_enters_no_row_and_the_others_still_do(biped_spec):
    """Both feet down, random states (seeded) with some joints slower than STICK_RADPS: the constraint-free rows of
    ``[J_C; e_j^T]`` do not change when a locked joint's torque changes (nor do its friction columns enter), they do
    for a moving joint's, and they still annihilate the contact forces; a frame with no slow joint keeps eq 15's rows
    exactly (the lock rows are zero and dropped)."""
    model = biped_spec.model()
    pm = model.model
    rng = np.random.default_rng(0)
    feet = biped_spec.stance_contacts(["l_foot", "r_foot"])
    q = np.tile(model.neutral(), (FRAMES, 1))
    q[:, 7:] = np.array([biped_spec.nominal_q.get(j, 0.0) for j in model.joint_names]) + rng.normal(0, 0.05, (
        FRAMES, model.n_joints))
    v = rng.normal(0, 0.5, (FRAMES, model.nv))
    v[:, 6 + 3] = 0.01  # l_knee_flex slow in every frame ...
    v[: FRAMES // 2, 6 + 1] = -0.02  # ... l_hip_abd in half of them
    v[-1, 6:] = 1.0  # the last frame: nothing slow
    a = rng.normal(0, 1.0, (FRAMES, model.nv))
    tau = rng.normal(0, 10.0, (FRAMES, model.n_joints))
    fd = model.batch_dynamics(q, v, [tuple(feet)] * FRAMES)
    J = locked_joint_rows(fd.J_c, v[:, 6:], STICK_RADPS)
    locked = np.abs(v[:, 6:]) < STICK_RADPS

    def rows(torque: np.ndarray, jac: np.ndarray):
        dec = inverse_dynamics(fd.M, fd.h, jac, a).decomposition
        return projected_rows(pm, dec, None, q, v, a, torque, True)

    base = rows(tau, J)
    for j in (3, 1, 5):
        dtau = np.zeros_like(tau)
        dtau[:, j] = 1.0
        change = np.abs(rows(tau + dtau, J).b - base.b).max(axis=1)  # per frame
        assert np.all(change[locked[:, j]] < ROUNDING) and np.all(change[~locked[:, j]] > 1e-3), (j, change)
        n = model.n_joints
        for col in (10 * (pm.njoints - 1) + j, 10 * (pm.njoints - 1) + n + j):  # its Coulomb and viscous columns
            assert np.all(np.abs(base.A[locked[:, j], :, col]) < ROUNDING)
    lam = rng.normal(0, 100.0, fd.J_c.shape[:2])
    f_contact = np.einsum("fmv,fm->fv", fd.J_c, lam)
    dec = inverse_dynamics(fd.M, fd.h, J, a).decomposition
    from pipeline.identify.regressor import null_space_rows

    assert np.abs(np.einsum("fkv,fv->fk", null_space_rows(dec), f_contact)).max() < 1e-8
    plain = rows(tau, fd.J_c)
    k = -1  # nothing slow: the same rows as without locks (the same subspace: compare the projectors)
    P_locked = base.A[k].T @ np.linalg.pinv(base.A[k].T)
    P_plain = plain.A[k].T @ np.linalg.pinv(plain.A[k].T)
    np.testing.assert_allclose(P_locked, P_plain, atol=1e-8)


@pytest.mark.parametrize(("field", "value", "flag"), [("stick_radps", -0.1, "--stiction-radps"),
                                                       ("stick_radps", float("nan"), "--stiction-radps"),
                                                       ("identified_std", 0.0, "--identified-std"),
                                                       ("identified_std", 0.5, "--identified-std")])
def test_bad_stiction_and_criterion_options_are_one_line_errors(field, value, flag):
    """A negative or non-finite stiction speed and a criterion outside (0, the prior's deviation) are refused with
    one line naming the option."""
    with pytest.raises(InputError, match=flag) as info:
        IdentifyConfig(**{field: value})
    assert "\n" not in str(info.value)
