"""What ``make evaluate`` runs and how it counts: run durations, the model-error runs, push survival, and
the sources that decide whether a log is current (no simulation here)."""

from __future__ import annotations

from sims.evaluation import MASS_SCALES, PUSH_SURVIVAL_S, plan_runs, pushes_survived, run_duration_s, scheduled_pushes
from sims.evaluation.cache import RECORDING_SOURCES, code_hash, fingerprint, recording_files
from sims.evaluation.plan import FULL, PROFILES, PUSH_FIRST_S, PUSH_ONSET_WINDOW_S, STEPPING, Run
from sims.scenarios import SCENARIOS

DURATION_SCALE = 0.1


def test_run_durations_keep_what_the_claims_need():
    """Shortened runs: the fast squat keeps its full length, a scenario with pushes reaches its first
    push plus the survival window, none is shorter than 2 s or longer than its scenario; scale 1 is
    the scenario's own duration; the model-error runs are the slow squat at the four mass scales."""
    for sc in SCENARIOS.values():
        d = run_duration_s(sc, DURATION_SCALE)
        assert min(2.0, sc.duration_s) <= d <= sc.duration_s
        assert run_duration_s(sc, 1.0) == sc.duration_s
        if sc.pushes is not None:
            assert d >= sc.pushes.first_s + sc.pushes.duration_s + PUSH_SURVIVAL_S
    assert run_duration_s(SCENARIOS["biped_squat_fast"], DURATION_SCALE) == SCENARIOS["biped_squat_fast"].duration_s
    extra = [r for r in plan_runs(DURATION_SCALE) if r.mass_scale != 1.0]
    assert sorted(r.mass_scale for r in extra) == sorted(MASS_SCALES)
    assert {r.stem for r in extra} == {f"biped_squat_slow_pdff_mass{s:g}" for s in MASS_SCALES}


def test_push_survival_is_counted_from_the_events():
    """A push is survived when no fall follows within 1 s of its end: a fall 0.5 s after the second
    push's end leaves one of two survived; a push the run cut short (no end event) is not survived;
    the stepping scenario schedules its pushes every 5 s from 4 s (15 s run: at 4, 9, 14 s)."""
    ev = [(4.0, "push_start", {}), (4.15, "push_end", {}), (9.0, "push_start", {}), (9.15, "push_end", {}),
          (9.65, "fall", {})]
    assert pushes_survived(ev) == (2, 1)
    assert pushes_survived(ev[:2]) == (1, 1)
    assert pushes_survived([(4.0, "push_start", {})]) == (1, 0)
    sc = SCENARIOS["biped_stepping"]
    assert (scheduled_pushes(sc, 15.0), scheduled_pushes(sc, 5.5), scheduled_pushes(sc, 3.0)) == (3, 1, 0)


def test_recording_sources_exist_and_cover_the_recording():
    """Every module the recording depends on (:data:`RECORDING_SOURCES`) exists (a renamed one is an
    error, not silently skipped), and its files include the plant, control, scenario and run packages,
    the robot descriptions and the pipeline's model, math (its compiled kernels' C included) and log writer."""
    names = {f.resolve().as_posix() for f in recording_files()}
    assert len(RECORDING_SOURCES) == 8
    for part in ("sims/plant/plant.py", "sims/plant/ground.py", "sims/control/controller.py", "sims/run/runner.py",
                 "sims/scenarios/biped.py", "sims/scenarios/quadruped.py", "sims/robots/biped.urdf",
                 "sims/robots/quadruped.json", "pipeline/dynamics/decomposition.py", "pipeline/io/writer.py",
                 "pipeline/robot/model.py", "pipeline/dynamics/_kernels.c"):
        assert any(n.endswith(part) for n in names), part
    assert not any("/evaluation/" in n or "__pycache__" in n for n in names)


def test_the_plan_covers_both_profiles_the_seeds_and_the_push_sweep():
    """``make evaluate``'s plan: unique log names; every scenario and controller under each profile with the
    matrix's number of seeds, its headline log (realistic, seed 0) under the plain name; the stepping sweep with
    every magnitude in both directions and the 0 N control per seed and controller, each run lasting until the
    survival window after its push has passed; and the cache telling runs apart by profile and seed."""
    runs = plan_runs(1.0, matrix=FULL)
    stems = [r.stem for r in runs]
    assert len(stems) == len(set(stems))
    for name, sc in SCENARIOS.items():
        for c in sc.controllers:
            assert f"{name}_{c}" in stems, (name, c)
            for profile in PROFILES:
                seeds = {r.seed for r in runs if (r.scenario, r.controller, r.profile, r.mass_scale) ==
                         (name, c, profile, 1.0)}
                assert seeds == set(range(FULL.n_seeds(name, profile))), (name, c, profile)
    sweep = [r for r in runs if r.scenario == STEPPING]
    for profile in PROFILES:
        for seed in range(FULL.n_seeds(STEPPING, profile)):
            for c in SCENARIOS[STEPPING].controllers:
                points = {(r.push_N, r.push_dir) for r in sweep
                          if (r.profile, r.seed, r.controller) == (profile, seed, c)}
                assert points == {(0.0, 0)} | {(m, d) for m in FULL.push_magnitudes_N if m for d in (-1, 1)}
    for r in sweep:
        sc = r.scenario_value()
        if r.push_N:
            end = sc.pushes.first_s + sc.variation.push_delay_s(r.seed) + sc.pushes.duration_s
            assert r.duration_s >= end + PUSH_SURVIVAL_S
            assert PUSH_FIRST_S <= end - sc.pushes.duration_s < PUSH_FIRST_S + PUSH_ONSET_WINDOW_S
        else:
            assert sc.pushes is None
    code = code_hash()
    a, b = (Run("biped_squat_slow", "pdff", 15.0, profile=p, seed=0) for p in PROFILES)
    assert len({fingerprint(a, code), fingerprint(b, code), fingerprint(Run("biped_squat_slow", "pdff", 15.0, seed=1),
                                                                          code)}) == 3
