"""Contact rows by lever arm (:mod:`pipeline.robot.levers`, behind ``batch_dynamics``) against Pinocchio's own
per-contact getters (``getFrameJacobian``, ``getFrameClassicalAcceleration``, ``getFrameAcceleration``, behind
``frame_dynamics``) and against a finite difference; the foot rotations reused from a ``batch_dynamics`` pass against
``framesForwardKinematics``. On the biped (point and 6-D feet), the quadruped (point feet) and Talos
(example-robot-data's, 6-D soles on frames of their own), at random states whose velocities move the contacts (every
drift term nonzero), with per-frame contact sets (zero-row padding)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import random_configuration

from sims.robots.external import external_spec

# the getters and the lever arms differ in the order of operations only: rounding at |p| eps, p ~ 1 m from the origin
TOL = 1e-12


@pytest.fixture(scope="module")
def talos():
    spec = external_spec("talos_reduced")
    return spec, spec.model()


def _cases(biped_spec, biped, quadruped_spec, quadruped, talos):
    t_spec, t_model = talos
    feet_b, feet_q, feet_t = list(biped_spec.feet), list(quadruped_spec.feet), list(t_spec.feet)
    return [
        (biped_spec, biped, [biped_spec.stance_contacts(feet_b, "point"), biped_spec.stance_contacts(feet_b[:1], "6d"),
                             biped_spec.stance_contacts(feet_b[1:], "point")
                             + biped_spec.stance_contacts(feet_b[:1], "6d"), []]),
        (quadruped_spec, quadruped, [quadruped_spec.stance_contacts(feet_q, "point"),
                                     quadruped_spec.stance_contacts(feet_q[:3], "point")]),
        (t_spec, t_model, [t_spec.stance_contacts(feet_t, "6d"), t_spec.stance_contacts(feet_t[:1], "point")]),
    ]


def test_batch_contact_rows_equal_pinocchios_getters(biped_spec, biped, quadruped_spec, quadruped, talos):
    rng = np.random.default_rng(31)
    for spec, model, sets in _cases(biped_spec, biped, quadruped_spec, quadruped, talos):
        for per_frame in ([sets[i % len(sets)] for i in range(12)], [sets[0]] * 5):  # mixed sets; one set
            q = np.array([random_configuration(model, spec, rng) for _ in per_frame])
            v = rng.normal(scale=2.0, size=(len(per_frame), model.nv))
            fd = model.batch_dynamics(q, v, per_frame)
            for i, names in enumerate(per_frame):
                ref = model.frame_dynamics(q[i], v[i], names)
                m = ref.J_c.shape[0]
                assert m == model.contact_rows(names)
                np.testing.assert_allclose(fd.J_c[i, :m], ref.J_c, rtol=0,
                                           atol=TOL * max(1.0, np.abs(ref.J_c).max(initial=0.0)))
                np.testing.assert_allclose(fd.Jdot_v[i, :m], ref.Jdot_v, rtol=0,
                                           atol=TOL * max(1.0, np.abs(ref.Jdot_v).max(initial=0.0)))
                assert not fd.J_c[i, m:].any() and not fd.Jdot_v[i, m:].any()  # the padding rows stay zero
                np.testing.assert_allclose(fd.M[i], ref.M, rtol=0, atol=TOL * np.abs(ref.M).max())
                np.testing.assert_allclose(fd.h[i], ref.h, rtol=0, atol=TOL * np.abs(ref.h).max())


def test_the_lever_drift_is_the_derivative_of_the_contact_velocity(biped_spec, biped):
    """Independent of Pinocchio's getters: ``Jdot v = d/dt (J v)`` at zero ``qdd`` by a central difference along
    the motion ``q(t) = q (+) v t`` (``v`` constant in the base frame, so ``qdd = 0`` along it)."""
    rng = np.random.default_rng(32)
    names = biped_spec.stance_contacts(["l_foot"], "6d") + biped_spec.stance_contacts(["r_foot"], "point")
    q0 = random_configuration(biped, biped_spec, rng)
    v = rng.normal(size=biped.nv)
    dt = 1e-6
    qs = np.array([biped.integrate(q0, -dt * v), q0, biped.integrate(q0, dt * v)])
    fd = biped.batch_dynamics(qs, np.tile(v, (3, 1)), names)
    numeric = (fd.J_c[2] @ v - fd.J_c[0] @ v) / (2 * dt)
    np.testing.assert_allclose(fd.Jdot_v[1], numeric, rtol=0, atol=1e-6 * max(1.0, np.abs(numeric).max()))


def test_foot_rotations_from_the_batch_pass_equal_forward_kinematics(biped_spec, biped, talos):
    t_spec, t_model = talos
    rng = np.random.default_rng(33)
    for spec, model in [(biped_spec, biped), (t_spec, t_model)]:
        frames = [*(c.name for c in spec.foot_frames.values()), next(iter(spec.feet.values()))[0]]  # soles, a point
        q = np.array([random_configuration(model, spec, rng) for _ in range(6)])
        v = rng.normal(size=(6, model.nv))
        data = model.model.createData()
        ref = np.empty((6, len(frames), 3, 3))
        for i in range(6):
            pin.framesForwardKinematics(model.model, data, q[i])
            ref[i] = [data.oMf[model.model.getFrameId(f)].rotation for f in frames]
        cold = model.frame_rotations(q + 0.0, frames)  # nothing cached for these q: one pass a frame
        np.testing.assert_allclose(cold, ref, rtol=0, atol=1e-15)
        model.batch_dynamics(q, v, spec.stance_contacts(list(spec.feet), "point"))
        warm = model.frame_rotations(q, frames)  # from the batch pass's joint placements
        np.testing.assert_allclose(warm, ref, rtol=0, atol=TOL)
        other = q.copy()
        other[:, 7:] += 0.1
        moved = model.frame_rotations(other, frames)  # other q of the same shape: not the cached pass
        assert np.abs(moved - ref).max() > 1e-3
