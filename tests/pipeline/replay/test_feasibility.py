"""Feasibility checks on constructed frames (a pulling force, a force outside the friction cone, a centre of pressure
outside the sole, a torque and a velocity over their limits: each caught, each feasible counterpart passing), the
``feasible`` projection, the geometry against analytic cases, and the simulator's own forces passing."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import DT_NS, ArraySource, constant_frames

from pipeline.dynamics.feasibility import cop_margin, friction_margin, limit_ratio
from pipeline.dynamics.projection import project_wrenches
from pipeline.io.fbid_source import FbidLogSource
from pipeline.replay import ReplayConfig, replay, replay_frames
from pipeline.replay.window import concat_batches

G = 9.81
SOLE = np.array([[0.12, 0.08], [-0.12, 0.08], [-0.12, -0.08], [0.12, -0.08]])  # the biped's, in its foot frame
FRAMES = 10  # per constructed segment


def test_margins_match_analytic_cases() -> None:
    """Cone margin ``mu f_n - |f_t|``, CoP distance to the nearest edge, worst limit ratio, on hand-made numbers."""
    n = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(friction_margin(np.array([3.0, 4.0, 10.0]), n, 0.8), 8.0 - 5.0)
    w = np.array([0.0, 0.0, 100.0, 2.0, -5.0, 0.0])  # cop = (-m_y, m_x) / f_z = (0.05, 0.02)
    np.testing.assert_allclose(cop_margin(w, SOLE, 5.0), min(0.12 - 0.05, 0.08 - 0.02))
    w_out = np.array([0.0, 0.0, 100.0, 0.0, -20.0, 0.0])  # cop x = 0.2: 8 cm beyond the toe
    np.testing.assert_allclose(cop_margin(w_out, SOLE, 5.0), -0.08)
    ratio, joint = limit_ratio(np.array([[1.0, -30.0, 5.0]]), np.array([10.0, 20.0, np.inf]))
    assert joint[0] == 1 and ratio[0] == pytest.approx(1.5)


def test_projection_gives_the_closest_feasible_wrench() -> None:
    """A pulling foot goes to zero force; a force outside the cone to the nearest cone edge (``(30, 0, 20)`` with
    ``mu = 1``: ``(25, 0, 25)``); a CoP 8 cm outside to the toe edge, at the least-squares point of force and moment
    over ``L^2`` (``L``: the sole's RMS radius); a feasible one is unchanged and not solved."""
    w0 = np.zeros((4, 1, 6))
    w0[0, 0, 2] = -10.0
    w0[1, 0, :3] = [30.0, 0.0, 20.0]
    w0[2, 0, 2], w0[2, 0, 4] = 100.0, -20.0
    w0[3, 0, :3] = [1.0, 2.0, 50.0]
    n = np.tile([0.0, 0.0, 1.0], (4, 1, 1))
    r = project_wrenches(w0, np.ones((4, 1), dtype=bool), n, [SOLE], 1.0)
    np.testing.assert_allclose(r.w[0, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(r.w[1, 0, :3], [25.0, 0.0, 25.0], atol=1e-6)
    L2 = np.mean(np.sum(SOLE**2, axis=1))
    # minimise (fz - 100)^2 + (my + 20)^2 / L2 on -my = 0.12 fz: fz = (100 + 0.12 * 20 / L2) / (1 + 0.12^2 / L2)
    fz = (100.0 + 0.12 * 20.0 / L2) / (1.0 + 0.12**2 / L2)
    np.testing.assert_allclose(r.w[2, 0, [2, 4]], [fz, -0.12 * fz], atol=1e-6)
    np.testing.assert_array_equal(r.w[3], w0[3])
    np.testing.assert_array_equal(r.solved, [True, True, True, False])


def _statics(model, q):
    """Per-foot wrenches (world axes at the foot frames) holding the biped still (lever rule), and the feet."""
    names = ["l_foot_frame", "r_foot_frame"]
    p = model.contact_positions(q, names)
    c = np.array(pin.centerOfMass(model.model, model.model.createData(), q))
    mg = model.total_mass_kg * G
    s = float((c - p[0]) @ (p[1] - p[0]) / ((p[1] - p[0]) @ (p[1] - p[0])))
    f = np.array([[0.0, 0.0, (1 - s) * mg], [0.0, 0.0, s * mg]])
    moment = sum(np.cross(p[i] - c, f[i]) for i in range(2))
    lam = np.stack([np.r_[f[0], -moment * (1 - s)], np.r_[f[1], -moment * s]])
    return names, p, lam


def _internal(p: np.ndarray, df_l: np.ndarray, dm_l: np.ndarray) -> np.ndarray:
    """A wrench change on the left foot and the right foot's opposite, so the total (about any point) is unchanged:
    statics still holds, only the split between the feet changes."""
    return np.stack([np.r_[df_l, dm_l], np.r_[-df_l, -dm_l - np.cross(p[0] - p[1], df_l)]])


@pytest.fixture(scope="module")
def constructed(biped_spec, biped):
    """Segments of 10 still frames: feasible; left foot pulling (-50 N); a lateral squeeze (|f_t| = 2 f_n, mu = 1);
    left CoP 8 cm beyond the toe; feasible again with one torque 1.5x its limit and one velocity 1.2x its limit."""
    model = biped
    q = model.neutral()
    q[2] = biped_spec.nominal_base_height_m
    q[7:] = model.joint_vector(biped_spec.nominal_q)
    names, p, lam0 = _statics(model, q)
    J = model.contact_jacobian(q, names)
    g = np.array(pin.computeGeneralizedGravity(model.model, model.model.createData(), q))
    f_l = lam0[0, 2]
    cop_shift = np.array([0.0, -(0.20 - 0.0) * f_l, 0.0]) - np.array([0.0, lam0[0, 4], 0.0])  # left m_y -> -0.2 f_l
    cases = [np.zeros((2, 6)), _internal(p, np.array([0.0, 0.0, -f_l - 50.0]), np.zeros(3)),
             _internal(p, np.array([0.0, 2 * f_l, 0.0]), np.zeros(3)), _internal(p, np.zeros(3), cop_shift),
             np.zeros((2, 6))]
    parts = []
    for k, d in enumerate(cases):
        lam = (lam0 + d).reshape(-1)
        gen = g - J.T @ lam
        assert np.max(np.abs(gen[:6])) < 1e-8  # still statics
        b = constant_frames(q, gen[6:], 2, FRAMES)
        parts.append(b.__class__(**{**b.__dict__, "t_ns": b.t_ns + k * FRAMES * DT_NS}))
    frames = concat_batches(parts)
    prof_effort = model.model.effortLimit[6:]
    j = model.joint_index("l_knee_flex")
    frames.tau[4 * FRAMES + 3, j] = 1.5 * prof_effort[j]  # the applied torque over its limit (tau_ff unchanged)
    frames.v[4 * FRAMES + 5, 6 + j] = 1.2 * model.model.velocityLimit[6 + j]
    frames.tau_ff[:] = np.where(np.arange(len(frames.t_ns))[:, None] == 4 * FRAMES + 3, frames.tau_ff, frames.tau)
    lam_cop = lam0 + cases[3]
    cop = np.stack([-lam_cop[:, 4], lam_cop[:, 3]], axis=1) / lam_cop[:, 2:3]  # the feet are level: local = world
    cop_margin_m = float(np.min(np.array([0.12, 0.08]) - np.abs(cop)))  # a rectangle's edge distance, both feet
    return ArraySource(biped_spec, frames, names), f_l, cop_margin_m


def _expected(segment: int) -> np.ndarray:
    out = np.zeros(5 * FRAMES, dtype=bool)
    out[segment * FRAMES:(segment + 1) * FRAMES] = True
    return out


def test_each_violation_is_caught_and_each_feasible_frame_passes(constructed) -> None:
    """Per frame, ``pred`` and ``eq6`` (the estimate here: per-frame exact on still frames) flag exactly the
    pulling, cone and CoP segments, with margins -50 N, -f_n N and the CoP's distance past the edge; the torque
    and velocity flags exactly their frame; the summary counts them and one event per episode (in time order)
    is written."""
    src, f_l, cop_m = constructed
    assert cop_m < -0.08  # the left CoP is 8 cm beyond its toe, the right one's (opposite moment) further out
    cfg = ReplayConfig(force_estimators=("eq6",), jumps=False)
    out = list(replay_frames(src, cfg))
    tab = {k: np.concatenate([o.table[k].to_numpy() for o in out]) for k in out[0].table.columns}
    # the frames with the torque or the velocity over its limit change eq6's (and the velocity pred's) forces too:
    # the force checks are compared on the others
    keep = np.ones(5 * FRAMES, dtype=bool)
    keep[[4 * FRAMES + 3, 4 * FRAMES + 5]] = False
    tab = {k: (v if k in ("feas_torque", "feas_velocity", "tau_limit_ratio") else v[keep]) for k, v in tab.items()}
    seg = [_expected(k)[keep] for k in range(5)]
    for tok in ("pred", "eq6"):
        np.testing.assert_array_equal(~tab[f"feas_unilateral_{tok}"], seg[1])
        np.testing.assert_array_equal(~tab[f"feas_cone_{tok}"], seg[1] | seg[2])  # pulling: outside too
        # the pulling pair's moment moves the right foot's CoP 2.8 cm past its side edge: caught too
        np.testing.assert_array_equal(~tab[f"feas_cop_{tok}"], seg[1] | seg[3])
        np.testing.assert_allclose(tab[f"margin_unilateral_{tok}_N"][seg[1]], -50.0, atol=1e-6)
        np.testing.assert_allclose(tab[f"margin_cone_{tok}_N"][seg[2]], -f_l, rtol=1e-9)
        np.testing.assert_allclose(tab[f"margin_cop_{tok}_m"][seg[3]], cop_m, atol=1e-9)
        assert np.all(tab[f"margin_cop_{tok}_m"][seg[0] | seg[4]] > 0.0)
    torque = np.zeros(5 * FRAMES, dtype=bool)
    torque[4 * FRAMES + 3] = True
    velocity = np.zeros(5 * FRAMES, dtype=bool)
    velocity[4 * FRAMES + 5] = True
    calm = _expected(0) | _expected(4)  # the squeezes of segments 1-3 need joint torques over the limits too
    np.testing.assert_array_equal(~tab["feas_torque"][calm], torque[calm])
    np.testing.assert_array_equal(~tab["feas_velocity"], velocity)
    np.testing.assert_allclose(tab["tau_limit_ratio"][torque], 1.5)
    s = replay(src, cfg)
    checks = s["feasibility"]["checks"]
    assert checks["unilateral:pred"]["frames_violated"] == FRAMES and checks["unilateral:pred"]["foot"] == "l_foot"
    assert checks["torque"]["worst_ratio"] >= 1.5
    assert checks["velocity"]["episodes"] == 1
    assert checks["unilateral:pred"]["episodes"] == 1
    events = s["feasibility_event_list"]
    for key, c in checks.items():
        mine = [e for e in events if e["kind"].removeprefix("infeasible:") + (f":{e['source']}" if "source" in e
                                                                              else "") == key]
        assert len(mine) == c["episodes"] and sum(e["frames"] for e in mine) == c["frames_violated"], key
    assert [e["t_ns"] for e in events] == sorted(e["t_ns"] for e in events)


def test_feasible_projects_onto_the_constraints_and_leaves_feasible_frames(constructed) -> None:
    """``feasible`` (of eq6) as the replay's estimate: its forces pass every check where eq6's fail, it moves them
    (``feasible_shift_N > 0``) only there and leaves feasible frames bit for bit."""
    src, _, _ = constructed
    cfg = ReplayConfig(force_estimators=("feasible", "eq6"), jumps=False)
    out = list(replay_frames(src, cfg))
    tab = {k: np.concatenate([o.table[k].to_numpy() for o in out]) for k in out[0].table.columns}
    bad = _expected(1) | _expected(2) | _expected(3)
    bad[[4 * FRAMES + 3, 4 * FRAMES + 5]] = True  # the torque and velocity outliers make eq6's forces infeasible
    for check in ("unilateral", "cone", "cop"):
        assert np.all(tab[f"feas_{check}_feasible"]), check
    assert np.all(tab["feasible_shift_N"][bad] > 1.0)
    np.testing.assert_array_equal(tab["feasible_shift_N"][~bad], 0.0)
    for axis in "xyz":
        np.testing.assert_array_equal(tab[f"f_feasible_l_foot_{axis}_N"][~bad], tab[f"f_eq6_l_foot_{axis}_N"][~bad])


@pytest.mark.slow
def test_the_simulators_own_forces_are_feasible(short_log) -> None:
    """The plant's ground-truth forces act at the sole corners with Coulomb friction (mu = 1): per foot their
    resultant's CoP lies in the sole and the force in the cone, through the same geometry as the checks."""
    log = short_log("biped_squat_slow", "pdff", 0.6)
    with FbidLogSource(log) as src:
        from pipeline.replay.context import ReplayContext

        ctx = ReplayContext.build(src.context, ReplayConfig(), True)
        batch = next(src.batches(4096))
    pm = ctx.model.model
    data = pm.createData()
    names = list(ctx.log.truth_point_names)
    for foot in ctx.foot_profiles:
        pts = [names.index(p) for p in foot.points]
        fid = pm.getFrameId(foot.frame)
        for k in range(0, batch.n_frames, 5):
            pin.framesForwardKinematics(pm, data, batch.q[k])
            o = data.oMf[fid]
            f = batch.truth_force[k, pts]
            m = np.cross(batch.truth_position[k, pts] - o.translation, f).sum(axis=0)
            w = np.r_[o.rotation.T @ f.sum(axis=0), o.rotation.T @ m]
            if w[2] > ctx.tolerances.min_load_N:
                assert cop_margin(w, foot.sole_polygon_m, ctx.tolerances.min_load_N) > -1e-9
                n = o.rotation.T @ np.array([0.0, 0.0, 1.0])
                assert friction_margin(w[:3], n, ctx.mu) > -ctx.tolerances.force_N
