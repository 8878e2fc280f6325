"""``pipeline.identify`` and ``fbid identify`` on the fast squat (3 s, both feet down) with a known truth (the plant's
URDF) and a prior with seeded per-body errors (mass +-20 %, CoM +-2 cm, inertia +-20 %): recovery of what the data
identify, the held-out residual, the command's outputs and its one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from calibration import config, identified_error

from pipeline.identify.bodies import pseudo_inertia
from pipeline.identify.report import summary
from pipeline.identify.run import identify
from pipeline.identify.solve import IDENTIFIED_STD

#: Every identified combination within this of the truth, in metric units (5 % of a body's mass distribution).
#: Measured: fast squat 0.026 (33 identified), 3 s.
RECOVERY_BOUND = 0.05
#: Held-out constraint-free residual, prior / identified, at least (measured with IDENTIFIED_STD = 0.01: 1.29 -> 0.0208
#: N m RMS, 62x). Half the measured factor: what the identified directions alone explain (the rest keep the prior's
#: error), not a tuned number.
SQUAT_REDUCTION = 30.0


@pytest.fixture(scope="module")
def squat(short_log, prior):
    """The fast squat (3 s, 2 Hz, ideal plant, both feet down) identified from the seeded-error prior."""
    return identify([short_log("biped_squat_fast", "pdff", 3.0)], config(urdf=prior))


@pytest.mark.slow  # simulates seconds of a log
def test_squat_recovers_the_identified_combinations_and_keeps_the_prior_elsewhere(squat, biped_spec):
    """Every identified combination (base parameter) is within RECOVERY_BOUND of the truth; off the identified
    directions the solution is the prior (no consistency constraint binds); the four subspaces span the parameters;
    both feet, always down in 6-D contact, are hidden by the contacts; the held-out residual drops SQUAT_REDUCTION x."""
    d, sub, sol = squat.directions, squat.subspaces, squat.solution
    err = identified_error(squat, biped_spec)
    assert d.identified.sum() >= 30 and np.abs(err).max() <= RECOVERY_BOUND, (d.identified.sum(), np.abs(err).max())
    assert np.all(d.std[d.identified] < IDENTIFIED_STD)
    P_perp = np.eye(squat.space.n_z) - d.D[:, d.identified] @ d.D[:, d.identified].T
    np.testing.assert_allclose(P_perp @ sol.z, 0.0, atol=1e-9)
    dims = [sub.structural, sub.contact, sub.unexcited, sub.identified]
    assert sum(b.shape[1] for b in dims) == squat.space.n_z and sub.contact.shape[1] == 20
    for i, body in enumerate(squat.space.bodies):
        if body.name in ("l_foot", "r_foot"):
            assert sub.dims(squat.space.body_coords(i))["identified"] < 1e-9
    r = squat.residuals()["test"]
    assert r["prior"] / r["identified"] >= SQUAT_REDUCTION, r
    for i, b in enumerate(squat.space.bodies):
        own = squat.params(sol.x)[i] - b.fixed
        assert np.linalg.eigvalsh(pseudo_inertia(own))[0] > 0, b.name


@pytest.mark.slow  # simulates seconds of a log
def test_fbid_identify_writes_the_calibrated_urdf_and_refuses_bad_input(short_log, prior, squat, tmp_path, capsys):
    """``fbid identify`` on the fast squat with the seeded-error prior: exit 0; the calibrated URDF (no ``.part``
    left) loads in Pinocchio with exactly the library's identified parameters; the report and summary say the same
    held-out reduction. Bad input (a missing log, an output over the prior, a wrong suffix, a prior that is not a
    URDF): exit non-zero, one line ``fbid: ...`` naming the file each, and no output written."""
    import json

    from pipeline.cli import main
    from pipeline.robot.model import RobotModel

    log = short_log("biped_squat_fast", "pdff", 3.0)
    out, rep, js = tmp_path / "calibrated.urdf", tmp_path / "report.md", tmp_path / "summary.json"
    assert main(["identify", str(log), "--urdf", str(prior), "--out", str(out), "--report", str(rep),
                 "--summary", str(js), "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibrated.urdf", "report.md", "summary.json"]
    pm = RobotModel.from_urdf(out.read_text()).model
    got = np.stack([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)])
    np.testing.assert_allclose(got, squat.params(squat.solution.x), rtol=0, atol=1e-12 * np.abs(got).max())
    s = json.loads(js.read_text())
    assert s["held_out_reduction"] == pytest.approx(summary(squat)["held_out_reduction"], rel=1e-9)
    assert f"{s['held_out_reduction']:.3g}" in rep.read_text()
    capsys.readouterr()
    bad = tmp_path / "bad"
    bad.mkdir()
    cases = [([str(bad / "missing.mcap")], str(bad / "a.urdf"), "missing.mcap"),
             ([str(log), "--urdf", str(prior)], str(prior), str(prior.name)),
             ([str(log)], str(bad / "a.txt"), "a.txt"),
             ([str(log), "--urdf", str(bad.parent / "summary.json")], str(bad / "a.urdf"), "summary.json")]
    for args, target, named in cases:
        assert main(["identify", *args, "--out", target, "--quiet"]) != 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("fbid: ") and named in err[0], err
    assert list(bad.iterdir()) == []


#: The fast squat (3 s) with white noise of this standard deviation on the logged joint velocities (the realistic
#: biped's encoders-and-differencing class, sims.plant.realism); nothing else differs from the ideal plant.
VELOCITY_NOISE_RADPS = 0.01
#: The smoothed acceleration's held-out residual (identified) at most this fraction of the forward difference's.
#: Measured: 0.567 vs 4.25 N m RMS (9 vs 3 combinations identified).
SMOOTH_OVER_FORWARD = 0.25
#: Its prior's held-out residual at most this multiple of the noise-free log's (measured 1.34 vs 1.29 N m: the
#: smoothing leaves the model error, not the noise; the forward difference gives 10.9 N m).
SMOOTH_PRIOR_OVER_NOISE_FREE = 1.5


@pytest.mark.slow  # simulates seconds of a log
def test_noisy_velocities_are_identified_from_the_smoothed_acceleration(squat, prior, tmp_path):
    """An fbid log whose velocities carry sensor noise: the forward difference turns the noise into accelerations
    (the prior's held-out residual grows 8x over the noise-free log's, and what it identifies predicts badly);
    ``acceleration="smooth"`` (zero-phase smoothing derivative, v and tau smoothed alike) brings the prior's residual
    back to the noise-free log's and identifies combinations that predict the held-out frames far better."""
    from dataclasses import replace

    from pipeline import LogWriter
    from sims.plant.realism import realism_profile
    from sims.run import McapSink, prepare, simulate
    from sims.scenarios import get_scenario

    scenario = get_scenario("biped_squat_fast").with_overrides(
        plant=realism_profile("biped", "ideal", {"sensors.v_noise_radps": VELOCITY_NOISE_RADPS}))
    setup = prepare(scenario, "pdff", duration_s=3.0)
    noisy = tmp_path / "noisy.mcap"
    with LogWriter(noisy, setup.header) as w:
        simulate(setup, McapSink(w))
    clean = squat.residuals()["test"]  # the same squat, noise-free
    forward = identify([noisy], config(urdf=prior)).residuals()["test"]
    smooth_res = identify([noisy], replace(config(urdf=prior), acceleration="smooth"))
    smooth = smooth_res.residuals()["test"]
    assert forward["prior"] > 5 * clean["prior"], (forward, clean)
    assert smooth["prior"] <= SMOOTH_PRIOR_OVER_NOISE_FREE * clean["prior"], (smooth, clean)
    assert smooth["identified"] <= SMOOTH_OVER_FORWARD * forward["identified"], (smooth, forward)
    assert smooth["identified"] < smooth["prior"] and smooth_res.directions.identified.sum() >= 5
