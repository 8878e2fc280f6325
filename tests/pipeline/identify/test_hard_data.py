"""``pipeline.identify`` where the data are hard: a step (the swing foot shown, its standard-topic copy with smoothed
accelerations), a truth no body can have (a negative mass: the consistency constraint), and standing still (what
cannot be identified is reported, not returned as noise)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from calibration import config, identified_error

from pipeline.dynamics.svd import contact_decomposition
from pipeline.identify.accumulate import RowFactor
from pipeline.identify.bodies import body_list, pseudo_inertia
from pipeline.identify.regressor import null_space_rows, projected_rows, reference_rows
from pipeline.identify.report import IDENTIFIED_SHARE, summary
from pipeline.identify.run import identify
from pipeline.identify.solve import (
    CONSISTENCY_MARGIN,
    JACKKNIFE_BLOCKS,
    PRIOR_STD,
    ParameterSpace,
    analyse,
    solve,
)
from sims.ros_export import ExportNoise, export_fbid_log

PROFILE = Path(__file__).parents[3] / "sims" / "robots" / "biped.profile.toml"
#: Every identified combination within this of the truth, in metric units (5 % of a body's mass distribution).
#: Measured: stepping 0.0030 (38 identified), 3 s.
RECOVERY_BOUND = 0.05
#: Held-out constraint-free residual, prior / identified, at least (measured with IDENTIFIED_STD = 0.01: 1.12 -> 0.0138
#: N m RMS, 81x). Half the measured factor.
STEPPING_REDUCTION = 40.0
#: The stepping log's standard-topic copy (accelerations by the smoothing differentiator, detected contacts): their
#: errors are correlated in time, so the block jackknife identifies only a few combinations in 3 s (measured: 6,
#: held-out 1.122 -> 1.060 N m RMS). What is asserted there is that the guard holds: what is identified does not
#: make the held-out prediction worse (the previous solver, without it, went 1.122 -> 1.307).
SOLVER_RTOL = 1e-3  # Clarabel's interior point stops this close to (inside) the boundary
NOISE = ExportNoise(q_rad=2e-4, v_radps=0.02, tau_Nm=0.5, seed=3)  # test_robot_logs' noisy copies


@pytest.mark.slow  # simulates seconds of a log
def test_stepping_identifies_the_swing_leg_and_its_copy_the_same(short_log, prior, biped_spec, tmp_path):
    """One step in 3 s: the swing foot is no longer hidden (only the stance foot is), the identified combinations are
    within RECOVERY_BOUND of the truth, and the held-out residual drops STEPPING_REDUCTION x; from the log's
    standard-topic copy (smoothed accelerations, detected contacts) a few combinations are identified and the held-out
    residual does not grow (the data's time-correlated errors are not taken as parameters)."""
    stepping = short_log("biped_stepping", "pdff", 3.0)
    res = identify([stepping], config(urdf=prior))
    assert res.subspaces.contact.shape[1] == 10
    assert np.abs(identified_error(res, biped_spec)).max() <= RECOVERY_BOUND
    r = res.residuals()["test"]
    assert r["prior"] / r["identified"] >= STEPPING_REDUCTION, r
    assert res.logs[0].frames["contact_switch"] > 0
    copy = export_fbid_log(stepping, tmp_path / "stepping.mcap", "ros2-mcap")
    ros = identify([copy], config(urdf=prior, profile=PROFILE))
    r = ros.residuals()["test"]
    assert ros.directions.identified.sum() >= 1 and r["identified"] < r["prior"], r




def _synthetic_factors(model, spec, space, truth: np.ndarray, seed: int) -> list[RowFactor]:
    """Training blocks of exact constraint-free rows of ``truth`` over random states in single and double support:
    the torque is eq 15's for the truth, so ``A x_truth = b`` holds to rounding (a truth DART cannot simulate)."""
    rng = np.random.default_rng(seed)
    pm = model.model
    stances = [spec.stance_contacts(f, "6d") for f in (["l_foot"], ["r_foot"], ["l_foot", "r_foot"])]
    blocks = [RowFactor(space.T.shape[0] + 1) for _ in range(JACKKNIFE_BLOCKS)]
    for k, block in enumerate(blocks):
        names = stances[k % 3]
        F = 6
        q = np.stack([pm.lowerPositionLimit * 0 for _ in range(F)])
        q[:, 3:7] = rng.normal(size=(F, 4))
        q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
        q[:, 7:] = rng.uniform(-0.5, 0.5, size=(F, pm.nq - 7))
        v, a = rng.normal(size=(F, pm.nv)), rng.normal(size=(F, pm.nv))
        dec = contact_decomposition(model.batch_dynamics(q, v, names).J_c)
        NT = null_space_rows(dec)
        rows = projected_rows(pm, dec, None, q, v, a, np.zeros((F, pm.nv - 6)), False)
        tau = np.stack([np.linalg.lstsq(NT[i][:, 6:], rows.A[i] @ truth, rcond=None)[0] for i in range(F)])
        block.add(projected_rows(pm, dec, None, q, v, a, tau, False).stacked())
    return blocks


def test_a_negative_mass_truth_leaves_every_body_physical(biped_spec):
    """Data from a truth whose thigh has a negative mass (-0.3 x its prior: no mass distribution has it): the
    solution keeps every body physically consistent (positive-definite pseudo-inertia, positive mass), so it cannot
    follow the data there (the identified directions' misfit is far above their deviations), the semidefinite
    program is the one that ran, and the thigh sits on the boundary of the consistent set (the least eigenvalue of
    its pseudo-inertia relative to the prior's is CONSISTENCY_MARGIN), no body below it."""
    model = biped_spec.model()
    bodies = body_list(model.model, biped_spec.urdf_xml)
    space = ParameterSpace.build(bodies, model.joint_names, None)
    k = next(i for i, b in enumerate(bodies) if b.name == "l_thigh")
    truth = space.x0.copy()
    truth[10 * k : 10 * k + 10] = -0.3 * bodies[k].prior
    blocks = _synthetic_factors(model, biped_spec, space, truth, seed=5)
    sets = [tuple(biped_spec.stance_contacts(f, "6d")) for f in (["l_foot"], ["r_foot"], ["l_foot", "r_foot"])]
    _, dirs = analyse(space, blocks, reference_rows(model, [()], False, 30), reference_rows(model, sets, False, 30))
    sol = solve(space, dirs)
    assert sol.constrained and sol.data_misfit > 10.0, (sol.message, sol.data_misfit)
    P = sol.x.reshape(-1, 10)
    for i, b in enumerate(bodies):
        assert np.linalg.eigvalsh(pseudo_inertia(P[i] - b.fixed))[0] > 0, b.name
    assert P[k, 0] > 0
    # the constraint is active exactly at the margin: the thigh sits on the boundary of the consistent set
    rel = []  # least eigenvalue of L0^-1 J L0^-T (J0 = L0 L0^T: the prior's pseudo-inertia)
    for i, b in enumerate(bodies):
        L0inv = np.linalg.inv(np.linalg.cholesky(pseudo_inertia(b.own)))
        rel.append(np.linalg.eigvalsh(L0inv @ pseudo_inertia(P[i] - b.fixed) @ L0inv.T)[0])
    assert min(rel) >= CONSISTENCY_MARGIN * (1 - SOLVER_RTOL), min(rel)
    assert abs(rel[k] - CONSISTENCY_MARGIN) <= SOLVER_RTOL * CONSISTENCY_MARGIN + 1e-9, rel[k]


@pytest.mark.slow  # simulates seconds of a log
def test_standing_still_reports_what_it_cannot_identify(short_log, prior, tmp_path):
    """Standing still (2 s, a noisy standard-topic copy: 2e-4 rad, 0.02 rad/s, 0.5 N m): one posture gives the 10
    gravity equations of double support, so at most a dozen combinations are identified, no body's rotational
    inertia is claimed (each keeps the prior's spread in its deviation), and every parameter is accounted for as
    identified, not excited, hidden by the contacts or structural."""
    copy = export_fbid_log(short_log("biped_stand", "pdff", 2.0), tmp_path / "stand.mcap", "ros2-mcap", noise=NOISE)
    res = identify([copy], config(urdf=prior, profile=PROFILE))
    s = summary(res)
    i = s["identifiability"]
    assert i["identified"] <= 12, i
    accounted = i["identified"] + i["not_excited"] + i["hidden_by_contact"] + i["structural"]
    assert accounted == s["parameters"]["coordinates"]
    assert i["not_excited"] >= 100, i
    for b in s["bodies"]:
        for q in ("I_xx_kgm2", "I_yy_kgm2", "I_zz_kgm2"):
            assert not b[q]["is_identified"] and b[q]["identified_share"] < IDENTIFIED_SHARE, (b["link"], q)
            # the deviation shows the prior's spread, not a precise value
            assert b[q]["std"] > 0.05 * PRIOR_STD * b[q]["prior"], (b["link"], q, b[q])

