"""The contact-force estimators on constructed motions with known forces: statics (the weight split), a sinusoidal
base motion over fixed feet (Newton-Euler on the whole robot), and the momentum identity they rest on."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import DT_NS, ArraySource, constant_frames

from pipeline.io.source import FrameBatch
from pipeline.replay import ReplayConfig, replay_frames

ALL = ("momentum", "eq17-diff", "eq17-smooth", "eq6", "feasible")
SOURCES = ("pred", *ALL)
G = 9.81
ROUNDING_N = 1e-6  # sums over a filter window and a decomposition of a 60 kg robot: ~1e-10 N, far below this


def _nominal(model, spec, **joints: float) -> np.ndarray:
    q = model.neutral()
    q[2] = spec.nominal_base_height_m
    q[7:] = model.joint_vector({**spec.nominal_q, **joints})
    return q


def _gravity(model, q: np.ndarray) -> np.ndarray:
    return np.array(pin.computeGeneralizedGravity(model.model, model.model.createData(), q))


def _com(model, q: np.ndarray) -> np.ndarray:
    return np.array(pin.centerOfMass(model.model, model.model.createData(), q))


def _replay_forces(source: ArraySource, **config) -> dict[str, np.ndarray]:
    """Each source's per-foot forces over the frames; eq17-diff without the log's last frame (its forward
    difference is undefined there: NaN, checked here)."""
    cfg = ReplayConfig(force_estimators=ALL, jumps=False, **config)
    out = list(replay_frames(source, cfg))
    forces = {src: np.concatenate([o.result.forces_N[src] for o in out]) for src in SOURCES}
    assert np.all(np.isnan(forces["eq17-diff"][-1])) and np.all(np.isfinite(forces["eq17-diff"][:-1]))
    forces["eq17-diff"] = forces["eq17-diff"][:-1]
    return forces


def _biped_statics(model, spec, q):
    """Per-foot wrenches (world axes, at the foot frames) that hold the robot still: the weight split between
    the feet by the lever rule along the line joining them, each foot's moment placing its share's CoP under the
    centre of mass (statics by hand: total mass and CoM from Pinocchio, nothing from the estimators)."""
    names = ["l_foot_frame", "r_foot_frame"]
    p = model.contact_positions(q, names)
    c = _com(model, q)
    mg = model.total_mass_kg * G
    s = float((c - p[0]) @ (p[1] - p[0]) / ((p[1] - p[0]) @ (p[1] - p[0])))
    share = np.array([1.0 - s, s])
    f = np.zeros((2, 3))
    f[:, 2] = share * mg
    moment = sum(np.cross(p[i] - c, f[i]) for i in range(2))  # about the CoM, to be cancelled by the feet
    lam = np.concatenate([np.r_[f[i], -moment * share[i]] for i in range(2)])
    return names, lam, f


def test_static_biped_every_estimator_returns_the_statics_weight_split(biped_spec, biped) -> None:
    """A biped standing still on two flat feet (6-D contacts) under the torque of a known statically admissible
    wrench split: every estimator (and the controller's prediction) returns that split, to rounding."""
    q = _nominal(biped, biped_spec, torso_abd=0.25, torso_flex=0.1)  # the CoM off the feet's midline
    names, lam, f_expected = _biped_statics(biped, biped_spec, q)
    J = biped.contact_jacobian(q, names)
    gen = _gravity(biped, q) - J.T @ lam
    np.testing.assert_allclose(gen[:6], 0.0, atol=1e-9)  # the split balances gravity: statics holds
    assert abs(f_expected[0, 2] - f_expected[1, 2]) > 20.0  # not the symmetric split
    src = ArraySource(biped_spec, constant_frames(q, gen[6:], len(names)), names)
    for name, forces in _replay_forces(src, batch_frames=16).items():
        np.testing.assert_allclose(forces, np.broadcast_to(f_expected, forces.shape), atol=ROUNDING_N, err_msg=name)


def test_static_quadruped_on_four_point_feet_returns_the_statics_weight_split(quadruped_spec, quadruped) -> None:
    """Four point feet (statically indeterminate by one): under the torque of the minimum-norm vertical split
    (sum = m g, moments about the CoM zero), every estimator returns that split."""
    model, spec = quadruped, quadruped_spec
    q = _nominal(model, spec)
    q[7:] += np.random.default_rng(3).uniform(-0.05, 0.05, model.n_joints)  # feet no longer symmetric about the CoM
    names = [p for pts in spec.feet.values() for p in pts]
    p = model.contact_positions(q, names)
    c = _com(model, q)
    A = np.vstack([np.ones(4), p[:, 0], p[:, 1]])
    share = np.linalg.pinv(A) @ np.array([1.0, c[0], c[1]])
    f = np.zeros((4, 3))
    f[:, 2] = share * model.total_mass_kg * G
    gen = _gravity(model, q) - model.contact_jacobian(q, names).T @ f.reshape(-1)
    np.testing.assert_allclose(gen[:6], 0.0, atol=1e-9)
    src = ArraySource(spec, constant_frames(q, gen[6:], len(names)), names)
    for name, forces in _replay_forces(src, batch_frames=25).items():
        np.testing.assert_allclose(forces, np.broadcast_to(f, forces.shape), atol=ROUNDING_N, err_msg=name)


# ---------------------------------------------------------------------------- a sinusoidal base motion
AMP_M = np.array([0.012, 0.0, 0.008])  # base x and z amplitudes
FREQ_HZ = 1.5
DURATION_S = 1.2


def _base(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = 2 * np.pi * FREQ_HZ
    return AMP_M * np.sin(w * t), AMP_M * w * np.cos(w * t), -AMP_M * w * w * np.sin(w * t)


def _joint_rate(model, names, q_base0, qj, t):
    dp, vp, _ = _base(t)
    q = q_base0.copy()
    q[:3] += dp
    q[7:] = qj
    J = model.contact_jacobian(q, names)
    vb = np.r_[vp, 0.0, 0.0, 0.0]  # base frame = world (no rotation)
    return -np.linalg.solve(J[:, 6:], J[:, :6] @ vb)


def _sinusoid(model, spec):
    """Base translating sinusoidally (orientation fixed) over four fixed point feet: joints from ``J_C v = 0``
    (RK4, 0.5 ms steps), accelerations from ``J_C qdd + Jdot_C v = 0``, torques by eq 15 (any torque realising the
    motion would do: Newton-Euler fixes only the total wrench)."""
    from pipeline.dynamics import inverse_dynamics

    names = [p for pts in spec.feet.values() for p in pts]
    q0 = _nominal(model, spec)
    frames = int(DURATION_S * 1e9 / DT_NS)
    sub, h = 4, DT_NS * 1e-9 / 4
    qj = q0[7:].copy()
    Q, V, A, TAU = [], [], [], []
    for k in range(frames):
        t = k * DT_NS * 1e-9
        dp, vp, ap = _base(t)
        q = q0.copy()
        q[:3] += dp
        q[7:] = qj
        v = np.r_[vp, 0.0, 0.0, 0.0, _joint_rate(model, names, q0, qj, t)]
        fd = model.frame_dynamics(q, v, names)
        a = np.r_[ap, 0.0, 0.0, 0.0, np.zeros(model.n_joints)]
        a[6:] = -np.linalg.solve(fd.J_c[:, 6:], fd.J_c[:, :6] @ a[:6] + fd.Jdot_v)
        Q.append(q), V.append(v), A.append(a), TAU.append(inverse_dynamics(fd.M, fd.h, fd.J_c, a).tau)
        for i in range(sub):  # RK4 of the joint angles to the next frame
            s = t + i * h
            k1 = _joint_rate(model, names, q0, qj, s)
            k2 = _joint_rate(model, names, q0, qj + h / 2 * k1, s + h / 2)
            k3 = _joint_rate(model, names, q0, qj + h / 2 * k2, s + h / 2)
            k4 = _joint_rate(model, names, q0, qj + h * k3, s + h)
            qj = qj + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    Q, V, A, TAU = map(np.array, (Q, V, A, TAU))
    batch = FrameBatch(t_ns=np.arange(frames, dtype=np.int64) * DT_NS, q=Q, v=V, tau=TAU, qdd_des=A, tau_ff=TAU,
                       contact_active=np.ones((frames, len(names)), dtype=bool))
    return names, batch


def _newton_euler(model, q, v, a) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total contact force ``m (a_com - g)`` and moment about the CoM ``d/dt k_G`` (Pinocchio's centroidal
    dynamics), and the CoM."""
    data = model.model.createData()
    dh = pin.computeCentroidalMomentumTimeVariation(model.model, data, q, v, a)
    c = np.array(data.com[0])
    return np.array(dh.linear) + np.array([0.0, 0.0, model.total_mass_kg * G]), np.array(dh.angular), c


@pytest.mark.slow
def test_sinusoidal_base_motion_forces_match_newton_euler(quadruped_spec, quadruped) -> None:
    """A base swaying and bobbing at 1.5 Hz over fixed point feet: every estimator's total force and moment about
    the CoM match Newton-Euler on the whole robot (Pinocchio's centroidal momentum rate), within the estimator's
    own discretisation error: the forward difference's ``O(dt)`` lag for eq17-diff, the window's bias (``O(h^4)``
    in the interior, frames within one window of the ends excluded) for the filtered ones."""
    model, spec = quadruped, quadruped_spec
    names, batch = _sinusoid(model, spec)
    src = ArraySource(spec, batch, names)
    forces = _replay_forces(src, batch_frames=128)
    feet_pos = np.array([model.contact_positions(batch.q[k], names) for k in range(batch.n_frames)])
    w = 2 * np.pi * FREQ_HZ
    mass = model.total_mass_kg
    amplitude_N = mass * float(np.linalg.norm(AMP_M)) * w * w  # of the total force's oscillation
    # forward difference: (v_{k+1} - v_k) / dt is the acceleration half a step late: jerk * dt / 2, with the
    # legs' motion up to the base's (a factor 2)
    tol = {"pred": ROUNDING_N, "eq6": 1e-6 * amplitude_N + ROUNDING_N,
           "eq17-diff": 2 * mass * float(np.linalg.norm(AMP_M)) * w**3 * DT_NS * 1e-9 / 2,
           # the window's bias at 1.5 Hz of a 20 Hz filter, and for momentum the torque's impulse taken as held over
           # each 2 ms period while the constructed torque varies within it (O(dt dtau/dt)): 0.2 % of the amplitude
           **dict.fromkeys(("eq17-smooth", "momentum", "feasible"), 2e-3 * amplitude_N)}
    edge = 25  # frames within one 20 Hz window (35 ms) of the ends: one-sided windows
    ne = [_newton_euler(model, batch.q[k], batch.v[k], batch.qdd_des[k]) for k in range(batch.n_frames)]
    F_ne = np.array([x[0] for x in ne])
    K_ne = np.array([x[1] for x in ne])
    com = np.array([x[2] for x in ne])
    for name, f in forces.items():
        n = len(f)
        total = f.sum(axis=1)
        moment = np.cross(feet_pos[:n] - com[:n, None, :], f).sum(axis=1)
        sl = slice(None) if name in ("pred", "eq6") else slice(edge, -edge)
        err = np.max(np.abs(np.c_[total - F_ne[:n], (moment - K_ne[:n]) / 0.1][sl]))  # moments as forces at 10 cm
        assert err <= tol[name], f"{name}: {err:.3g} N > {tol[name]:.3g} N"


def test_momentum_rate_identity_holds_for_the_coriolis_matrix(biped) -> None:
    """The momentum estimator rests on ``d/dt (M v) = M qdd + (C + C^T) v``: Pinocchio's Coriolis matrix (through
    :meth:`RobotModel.coriolis_products`) satisfies ``Mdot = C + C^T`` (central differences along ``q (+) v t``)
    and ``C v + g = h`` on random states."""
    rng = np.random.default_rng(7)
    pm = biped.model
    data = pm.createData()
    for _ in range(3):
        q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
        q[3:7] /= np.linalg.norm(q[3:7])
        v = rng.normal(size=biped.nv)
        Cv, CTv = biped.coriolis_products(q[None], v[None])
        eps = 1e-6
        Mp, Mm = biped.mass_matrix(pin.integrate(pm, q, v * eps)), biped.mass_matrix(pin.integrate(pm, q, -v * eps))
        Mdot_v = (Mp - Mm) @ v / (2 * eps)
        scale = np.abs(Mdot_v).max()
        np.testing.assert_allclose(Cv[0] + CTv[0], Mdot_v, atol=1e-7 * scale)  # central-difference truncation
        h = np.array(pin.nonLinearEffects(pm, data, q, v))
        np.testing.assert_allclose(Cv[0] + _gravity(biped, q), h, atol=1e-9 * np.abs(h).max())
