"""The compiled model passes (:mod:`pipeline.robot.passes` over ``_model_pass.cpp``) against the per-frame calls of
pin's Python bindings they replaced (bit for bit: the same libpinocchio code on the same model), against physics that
owes nothing to them (``C v + g = h``, ``Mdot = C + C^T`` by a finite difference), and their refusal of bad buffers. On
the biped, the quadruped and Talos (example-robot-data's), at random states."""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin
import pytest
from helpers import random_configuration

from pipeline.robot import _model_pass
from pipeline.robot.passes import (
    ModelPasses,
    frame_placements,
    frame_terms,
    reference_coriolis,
    reference_frame_terms,
    reference_terms,
)
from sims.robots.external import external_spec


@pytest.fixture(scope="module")
def robots(biped_spec, biped, quadruped_spec, quadruped):
    t_spec = external_spec("talos_reduced")
    return [(biped_spec, biped), (quadruped_spec, quadruped), (t_spec, t_spec.model())]


def _states(spec, model, frames, seed):
    rng = np.random.default_rng(seed)
    q = np.array([random_configuration(model, spec, rng) for _ in range(frames)])
    return q, rng.normal(scale=2.0, size=(frames, model.nv))


def _contact_joints(model):
    return sorted({int(model.model.frames[model._frame_ids[n]].parentJoint) for n in model.contacts})


def test_terms_are_the_bits_of_the_per_frame_loop(robots):
    for seed, (spec, model) in enumerate(robots):
        q, v = _states(spec, model, 40, seed)
        passes = ModelPasses(model.model)
        for joints, jac in ((_contact_joints(model), True), ([], False), ([1, model.model.njoints - 1], True)):
            ours = passes.terms(q, v, joints, jacobians=jac)
            ref = reference_terms(model.model, q, v, joints, jacobians=jac)
            for name, a, b in zip("M h J H A".split(), ours, ref, strict=True):
                assert a.shape == b.shape, name
                assert np.array_equal(a, b), f"{spec.name}: {name} differs by {np.abs(a - b).max()}"
            M = ours[0]
            assert np.array_equal(M, np.swapaxes(M, 1, 2))  # both halves
        empty = passes.terms(q[:0], v[:0], _contact_joints(model))
        assert [a.shape[0] for a in empty] == [0] * 5


def test_coriolis_products_agree_with_the_loop_and_with_the_bias_and_the_mass_matrix_derivative(robots):
    for seed, (spec, model) in enumerate(robots):
        q, v = _states(spec, model, 30, 10 + seed)
        passes = ModelPasses(model.model)
        Cv, CTv = passes.coriolis(q, v)
        rCv, rCTv = reference_coriolis(model.model, q, v)
        scale = max(np.abs(rCv).max(), np.abs(rCTv).max())
        # the same C; the products summed in another order (Eigen's, numpy's einsum)
        np.testing.assert_allclose(Cv, rCv, rtol=0, atol=1e-14 * scale * model.nv)
        np.testing.assert_allclose(CTv, rCTv, rtol=0, atol=1e-14 * scale * model.nv)
        data = model.model.createData()
        for i in range(0, q.shape[0], 7):
            g = pin.computeGeneralizedGravity(model.model, data, q[i])
            h = pin.nonLinearEffects(model.model, data, q[i], v[i])
            np.testing.assert_allclose(Cv[i] + g, h, rtol=0, atol=1e-11 * max(1.0, np.abs(h).max()))
            # Mdot v = (C + C^T) v, Mdot by a central difference of M along v
            eps = 1e-6
            Mp = pin.crba(model.model, data, pin.integrate(model.model, q[i], eps * v[i])).copy()
            Mm = pin.crba(model.model, data, pin.integrate(model.model, q[i], -eps * v[i])).copy()
            Mdot_v = (np.triu(Mp) + np.triu(Mp, 1).T - np.triu(Mm) - np.triu(Mm, 1).T) @ v[i] / (2 * eps)
            np.testing.assert_allclose(Cv[i] + CTv[i], Mdot_v, rtol=0, atol=1e-6 * max(1.0, np.abs(Mdot_v).max()))


def test_frame_terms_are_the_bits_of_frame_dynamics_python_calls_and_leave_the_same_data(robots):
    for seed, (spec, model) in enumerate(robots):
        q, v = _states(spec, model, 12, 20 + seed)
        names = list(model.contacts)
        frames = np.array([model._frame_ids[n] for n in names], dtype=np.int64)
        rows = np.array([model.contacts[n].rows for n in names], dtype=np.int64)
        assert {3, 6} <= set(rows.tolist()) or spec.name.startswith("quadruped")
        ours_data, ref_data = model.model.createData(), model.model.createData()
        for i in range(q.shape[0]):
            sel = slice(None) if i % 3 else slice(0, i % 4)  # every contact, or a few, or none
            f, r = frames[sel], rows[sel]
            ours = frame_terms(model.model, ours_data, q[i], v[i], f, r, int(r.sum()))
            ref = reference_frame_terms(model.model, ref_data, q[i], v[i], f, r, int(r.sum()))
            for name, a, b in zip(("M", "h", "J_C", "Jdot_C v"), ours, ref, strict=True):
                assert a.shape == b.shape and np.array_equal(a, b), f"{spec.name} frame {i}: {name}"
            assert np.array_equal(ours_data.M, ref_data.M)  # left symmetric, as pin's Python crba leaves it
            for k in range(model.model.nframes):  # what the controller reads after the call: the same state
                assert np.array_equal(ours_data.oMf[k].homogeneous, ref_data.oMf[k].homogeneous)
            for j in range(model.model.njoints):
                assert np.array_equal(ours_data.v[j].vector, ref_data.v[j].vector)
                assert np.array_equal(ours_data.a[j].vector, ref_data.a[j].vector)
        # the placements from the same Data, bit for bit
        H = frame_placements(model.model, ours_data, frames)
        assert np.array_equal(H, np.array([ref_data.oMf[f].homogeneous for f in frames.tolist()]).reshape(-1, 4, 4))
        # and RobotModel.frame_dynamics is that call
        fd = model.frame_dynamics(q[0], v[0], names)
        ref = reference_frame_terms(model.model, ref_data, q[0], v[0], frames, rows, int(rows.sum()))
        assert all(np.array_equal(a, b) for a, b in zip(fd, ref, strict=True))


def test_a_model_pickles_and_copies_after_a_batched_pass(biped_spec, biped):
    import copy
    import pickle

    q, v = _states(biped_spec, biped, 5, 6)
    model = biped_spec.model()
    before = model.batch_dynamics(q, v, list(model.contacts))
    for twin in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model)):
        after = twin.batch_dynamics(q, v, list(model.contacts))  # its own pass, made again
        assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_two_threads_on_one_pass_give_the_serial_results(biped_spec, biped):
    q, v = _states(biped_spec, biped, 400, 3)
    passes = ModelPasses(biped.model)
    joints = _contact_joints(biped)
    serial = [passes.terms(q, v, joints), passes.coriolis(q, v)]
    out: dict[int, list] = {}

    def work(k: int) -> None:
        out[k] = [passes.terms(q, v, joints), passes.coriolis(q, v)]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(2):
        for got, want in zip(out[k], serial, strict=True):
            assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))


def test_bad_buffers_and_objects_are_refused(biped_spec, biped):
    q, v = _states(biped_spec, biped, 3, 4)
    nv, nq = biped.nv, biped.model.nq
    raw = _model_pass.ModelPass(biped.model)
    assert (raw.nq, raw.nv) == (nq, nv)
    J1 = np.array([1], dtype=np.int64)
    out = [np.empty((3, nv, nv)), np.empty((3, nv)), np.empty((3, 6, nv)), np.empty((3, 1, 4, 4)), np.empty((3, 1, 6))]
    raw.terms(3, q, v, 1, J1, True, *out)  # the right sizes pass
    with pytest.raises(ValueError, match="M: expected"):
        raw.terms(3, q, v, 1, J1, True, np.empty((2, nv, nv)), *out[1:])
    with pytest.raises(ValueError, match=r"q: expected .* format 'd'"):
        raw.terms(3, q.astype(np.float32), v, 1, J1, True, *out)
    with pytest.raises(ValueError, match="joint index"):
        raw.terms(3, q, v, 1, np.array([biped.model.njoints], dtype=np.int64), True, *out)
    with pytest.raises(ValueError, match="read-only"):  # a read-only output (numpy refuses the writable buffer)
        ro = np.empty((3, nv))
        ro.flags.writeable = False
        raw.coriolis(3, q, v, ro, np.empty((3, nv)))
    with pytest.raises(TypeError):
        _model_pass.ModelPass(biped.model.createData())
    huge = 2**61  # sizes whose products overflow are refused, not wrapped around
    with pytest.raises(ValueError, match="sizes out of range"):
        raw.terms(huge, np.empty(0), np.empty(0), 0, np.empty(0, np.int64), False, *[np.empty(0)] * 5)
    with pytest.raises(ValueError, match="sizes out of range"):
        raw.coriolis(huge, np.empty(0), np.empty(0), np.empty(0), np.empty(0))
    with pytest.raises(ValueError, match="sizes out of range"):
        _model_pass.placements(biped.model, biped.model.createData(), huge, np.empty(0, np.int64), np.empty(0))
    with pytest.raises(ValueError, match="needs q"):
        ModelPasses(biped.model).terms(q[:, :-1], v, [])
    data = biped.model.createData()
    with pytest.raises(ValueError, match="3 or 6"):
        frame_terms(biped.model, data, q[0], v[0], np.array([1], dtype=np.int64), np.array([4], dtype=np.int64), 4)
    with pytest.raises(ValueError, match="out of range"):
        frame_terms(biped.model, data, q[0], v[0], np.array([10**6], dtype=np.int64), np.array([3], dtype=np.int64),
                    3)
    with pytest.raises(ValueError, match="placements: a frame index out of range"):
        frame_placements(biped.model, data, np.array([0, 10**6], dtype=np.int64))
    # a Data of another model (here made before a frame was added; the same nv) is refused, not written past its end
    other = biped.model.copy()
    stale = other.createData()
    other.addFrame(pin.Frame("extra", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    for call in (lambda: frame_terms(other, stale, q[0], v[0], np.array([1], dtype=np.int64),
                                     np.array([3], dtype=np.int64), 3),
                 lambda: frame_placements(other, stale, np.array([1], dtype=np.int64))):
        with pytest.raises(ValueError, match="a Data of another model"):
            call()
    grown = ModelPasses(other)
    other.addFrame(pin.Frame("extra2", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ValueError, match="a Data of another model"):  # the model grew after the pass was made
        grown.terms(q, v, [])
    with pytest.raises(ValueError, match="add up"):
        frame_terms(biped.model, data, q[0], v[0], np.array([1], dtype=np.int64), np.array([3], dtype=np.int64), 6)
