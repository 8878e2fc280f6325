"""The estimators in a streamed replay: batches with context give what the whole log in one batch gives, and under
seeded velocity noise the filtered estimators meet their stated bound, 10x better than the forward difference."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import MissingChannelError
from pipeline.io.fbid_source import FbidLogSource
from pipeline.replay import ReplayConfig, replay_frames
from pipeline.replay.compare import NoiseLevel, NoisySource, aggregate, compare_estimators
from pipeline.replay.window import ContextSpan, windows

ALL = ("momentum", "eq17-diff", "eq17-smooth", "eq6", "feasible")
ROUNDING_N = 1e-8  # the same sums in another order (times taken relative to another first sample): ~1e-11 N


def _forces(log, batch_frames: int) -> dict[str, np.ndarray]:
    cfg = ReplayConfig(force_estimators=ALL, batch_frames=batch_frames, jumps=False)
    with FbidLogSource(log) as src:
        out = list(replay_frames(src, cfg))
    return {k: np.concatenate([o.result.forces_N[k] for o in out]) for k in out[0].result.forces_N}


@pytest.mark.slow
def test_streamed_replay_equals_the_whole_log_in_one_batch(short_log) -> None:
    """Batches of 7 frames (smaller than the 18-frame windows: context from several batches) and of 97 give every
    estimator's forces of the whole log replayed as one batch, to rounding."""
    log = short_log("biped_squat_slow", "pdff", 0.6)
    whole = _forces(log, 100_000)
    for size in (7, 97):
        part = _forces(log, size)
        for name, f in whole.items():
            np.testing.assert_allclose(part[name], f, rtol=0, atol=ROUNDING_N, err_msg=f"{name}, batches of {size}")


def test_windows_hold_the_context_each_side() -> None:
    """Every window's frames are consecutive, hold its batch, and at least the requested frames and seconds each
    side (fewer only at the log's ends), whatever the batch sizes."""
    from pipeline.io.source import FrameBatch

    t = np.cumsum(np.random.default_rng(0).integers(1_000_000, 3_000_000, 200)).astype(np.int64)  # jittery stamps
    q = np.arange(200, dtype=float)[:, None]
    batches = [FrameBatch(t_ns=t[a:b], q=q[a:b], v=q[a:b]) for a, b in ((0, 5), (5, 6), (6, 80), (80, 81), (81, 200))]
    before, after = ContextSpan(frames=3, seconds=0.02), ContextSpan(frames=1, seconds=0.03)
    seen = []
    for w in windows(iter(batches), before, after):
        idx = w.frames.q[:, 0].astype(int)
        np.testing.assert_array_equal(idx, np.arange(idx[0], idx[-1] + 1))
        b = w.batch.q[:, 0].astype(int)
        np.testing.assert_array_equal(w.frames.q[w.at, 0], b)
        seen += list(b)
        first, last = b[0], b[-1]
        want_lo = min(first - before.frames, int(np.searchsorted(t, t[first] - before.ns, side="left")))
        want_hi = max(last + after.frames, int(np.searchsorted(t, t[last] + after.ns, side="right")) - 1)
        assert idx[0] <= max(want_lo, 0) and idx[-1] >= min(want_hi, 199)
    assert seen == list(range(200))


@pytest.mark.slow
def test_filtered_estimators_meet_their_bound_under_velocity_noise(short_log) -> None:
    """sigma_v = 5e-3 rad/s on every joint velocity (3 seeds): eq17-diff's error is ~35 N here (sqrt(2) sigma_v / dt
    through the legs' inertia), the momentum and eq17-smooth estimates stay under 5 N (the 20 Hz window averages
    ~35 samples: about 1/25 of it, plus their noise-free error) and are at least 10x better."""
    log = short_log("biped_squat_slow", "pdff", 2.0)
    rows = compare_estimators([log], [NoiseLevel(v_radps=5e-3)], seeds=3,
                              config=ReplayConfig(force_estimators=("momentum", "eq17-diff", "eq17-smooth")))
    med = aggregate(rows).set_index("estimator")["rms_N"]
    worst = rows.groupby("estimator")["rms_N"].max()
    for name in ("momentum", "eq17-smooth"):
        assert worst[name] < 5.0, worst.to_dict()
        assert 10 * med[name] <= med["eq17-diff"], med.to_dict()


def test_noise_is_seeded_and_independent_of_the_batch_size(short_log) -> None:
    """The noisy source adds the same noise for the same seed whatever the batch size, other noise for another
    seed, and leaves the truth alone."""
    log = short_log("biped_stand", "pdff", 0.3)
    level = NoiseLevel(q_rad=1e-3, v_radps=1e-2, tau_Nm=0.5)

    def noisy(seed: int, size: int):
        with FbidLogSource(log) as src:
            bs = list(NoisySource(src, level, seed).batches(size))
        return (np.concatenate([b.v for b in bs]), np.concatenate([b.tau for b in bs]),
                np.concatenate([b.truth_force for b in bs]))

    a, b, c = noisy(1, 50), noisy(1, 333), noisy(2, 50)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0], c[0])
    np.testing.assert_array_equal(a[2], c[2])
    with FbidLogSource(log) as src:
        clean = np.concatenate([bb.v for bb in src.batches(500)])
    np.testing.assert_allclose(np.std(a[0][:, 6:] - clean[:, 6:]), 1e-2, rtol=0.05)  # the stated sigma
    np.testing.assert_array_equal(a[0][:, :6], clean[:, :6])  # the base state is left exact


def test_compare_estimators_cli_writes_table_markdown_figure(short_log, tmp_path, capsys) -> None:
    """``fbid compare-estimators`` writes the three outputs, and refuses a bad noise spec or estimator in one line
    (exit 2)."""
    log = short_log("biped_stand", "pdff", 0.3)
    out = tmp_path / "cmp"
    assert main(["compare-estimators", str(log), "--noise", "none", "v=1e-3", "--seeds", "2", "--out", str(out),
                 "--force-estimator", "momentum", "eq6", "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} == {"estimators.md", "estimators.parquet", "estimators.png"}
    import pandas as pd

    rows = pd.read_parquet(out / "estimators.parquet")
    assert set(rows["estimator"]) == {"pred", "momentum", "eq6"} and set(rows["noise"]) == {"none", "v=0.001"}
    assert "| momentum |" in (out / "estimators.md").read_text()
    assert main(["compare-estimators", str(log), "--noise", "w=1", "--out", str(out)]) == 2
    assert main(["compare-estimators", str(log), "--force-estimator", "nope", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("fbid: ") for line in err)


def test_compare_refuses_a_log_without_truth(tmp_path, short_log) -> None:
    """A log without ground truth cannot be compared: one clear error naming the file."""
    import dataclasses

    from pipeline.io.reader import open_log
    from pipeline.io.writer import LogWriter

    src = short_log("biped_stand", "pdff", 0.3)
    dst = tmp_path / "no_truth.mcap"
    with open_log(src) as r:
        header = dataclasses.replace(r.header, truth_point_names=())
        c = r.read_control()
    with LogWriter(dst, header) as w:
        for i in range(len(c.t_ns)):
            w.write_frame(int(c.t_ns[i]), c.q[i], c.v[i], c.qdd_des[i], c.q_des[i], c.v_des[i], c.tau_ff[i],
                          c.tau_fb[i], c.tau[i], c.contact_active[i])
    with pytest.raises(MissingChannelError, match=r"no_truth\.mcap.*ground-truth"):
        compare_estimators([dst])
