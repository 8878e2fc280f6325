"""fbid batch: many logs in parallel give the same numbers as replaying each alone, and survive bad logs.

The reference for every good log is :func:`pipeline.replay.run_replay` on that log alone, in this
process. The batch runs the same function in other processes (the pool's workers, Ray's workers),
so equality here checks the plumbing: jobs, rows, the combined summary, skipping and failures.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.batch import FORKSERVER_PRELOAD, SUMMARY_COLUMNS, WORKER_THREAD_ENV, BatchConfig, find_logs, run_batch
from pipeline.cli import main
from pipeline.errors import InputError
from pipeline.replay import ReplayConfig, run_replay
from pipeline.replay.columns import source_token

GOOD = ("stand_pdff", "stand_pd")
BROKEN = ("not_mcap", "truncated")
# the same float64 computation in another process: equal up to BLAS rounding (workers run 1 BLAS thread)
SAME_PROCESS_FREE_RTOL = 1e-9
NUMERIC = ["duration_s", "tau_ff_max_error_Nm", "f_err_pred_rms_N", "f_err_est_rms_N", "f_err_eq6_rms_N"]
COUNTS = ["frames", "jumps_contact_switch", "jumps_rank_change", "jumps_q_only", "jumps_unexplained", "log_events"]


@pytest.fixture(scope="module")
def logdir(tmp_path_factory, short_log) -> Path:
    """Two short good logs (PD+FF and PD), a text file named .mcap and a truncated copy of a good log."""
    d = tmp_path_factory.mktemp("logs")
    for name, controller in (("stand_pdff", "pdff"), ("stand_pd", "pd")):
        shutil.copy2(short_log("biped_stand", controller, 0.3), d / f"{name}.mcap")
    (d / "not_mcap.mcap").write_text("this is not an MCAP file\n")
    data = (d / "stand_pdff.mcap").read_bytes()
    (d / "truncated.mcap").write_bytes(data[: len(data) // 2])
    return d


@pytest.fixture(scope="module")
def alone(logdir) -> dict[str, dict]:
    """run_replay on each good log by itself: the reference."""
    return {name: run_replay(logdir / f"{name}.mcap") for name in GOOD}


def _run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def process_batch(logdir, tmp_path_factory):
    """fbid batch DIR --out OUT with the process engine, 2 workers: (exit code, stdout, stderr, OUT)."""
    out = tmp_path_factory.mktemp("out_process")
    rc, stdout, stderr = _run_cli(["batch", str(logdir), "--out", str(out), "--workers", "2"])
    return rc, stdout, stderr, out


def _rows(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "summary.parquet").set_index("log")


def _assert_matches_alone(rows: pd.DataFrame, alone: dict[str, dict]) -> None:
    for name, s in alone.items():
        r = rows.loc[name]
        assert r["status"] == "ok", r["error"]
        assert r["frames"] == s["frames"]
        expected = {
            "duration_s": s["duration_s"],
            "tau_ff_max_error_Nm": s["tau_ff_max_error_Nm"],
            **{f"f_err_{source_token(k)}_rms_N": v for k, v in s["contact_force_error_rms_N"].items()},
        }
        for col, val in expected.items():
            if val is None:
                assert np.isnan(r[col]), (name, col)
            else:
                # max |tau_id - tau_ff| is rounding noise itself (~1e-13 N m): compare it in absolute terms
                atol = 1e-9 if col == "tau_ff_max_error_Nm" else 0.0
                np.testing.assert_allclose(r[col], val, rtol=SAME_PROCESS_FREE_RTOL, atol=atol, err_msg=f"{name} {col}")
        for cls, n in s["jump_events"].items():
            assert r[f"jumps_{cls}"] == n, (name, cls)


def test_process_batch_matches_each_log_alone_and_reports_broken_logs(process_batch, alone, logdir):
    """A directory with good and broken logs: good rows equal run_replay alone; broken rows are errors naming
    their file; the exit code is non-zero and says how many failed; combined and per-log outputs exist."""
    rc, stdout, stderr, out = process_batch
    assert rc == 1
    assert "2 of 4 logs failed" in stderr
    assert "2 replayed, 0 up to date, 2 failed" in stdout
    rows = _rows(out)
    assert sorted(rows.index) == sorted(GOOD + BROKEN)
    assert list(pd.read_parquet(out / "summary.parquet").columns) == list(SUMMARY_COLUMNS)
    _assert_matches_alone(rows, alone)
    for name in BROKEN:
        r = rows.loc[name]
        assert r["status"] == "error"
        assert str(logdir / f"{name}.mcap") in r["error"]
        assert r["error_type"] in ("LogFormatError", "MissingChannelError")
        assert str(logdir / f"{name}.mcap") in stderr
        assert (out / name / "error.txt").read_text().startswith(r["error"])
    assert "not an MCAP file" in rows.loc["not_mcap", "error"]
    for name in GOOD:
        assert len(pd.read_parquet(out / name / f"{name}.parquet")) == alone[name]["frames"]
        assert json.loads((out / name / f"{name}.json").read_text())["frames"] == alone[name]["frames"]
    md = (out / "summary.md").read_text()
    assert md.startswith("# fbid batch: 4 logs, 2 replayed, 0 up to date, 2 failed")
    assert all(f"| {name} | " in md for name in GOOD + BROKEN)
    assert not list(out.rglob("*.part"))


@pytest.mark.slow
def test_ray_batch_gives_the_process_engines_values(process_batch, logdir, alone, tmp_path):
    """--engine ray on a local Ray (started and stopped by the command): the same rows as the process pool."""
    pytest.importorskip("ray", reason="Ray is not installed (the 'ray' extra); CI installs it")
    rc, _, stderr = _run_cli(["batch", str(logdir), "--out", str(tmp_path), "--engine", "ray",
                              "--workers", "2", "--quiet"])
    assert rc == 1, stderr
    ray_rows, proc_rows = _rows(tmp_path), _rows(process_batch[3])
    _assert_matches_alone(ray_rows, alone)
    proc_rows = proc_rows.loc[ray_rows.index]
    pd.testing.assert_frame_equal(ray_rows[[*COUNTS, "status"]], proc_rows[[*COUNTS, "status"]])
    np.testing.assert_allclose(ray_rows[NUMERIC].to_numpy(float), proc_rows[NUMERIC].to_numpy(float),
                               rtol=SAME_PROCESS_FREE_RTOL, atol=1e-9)
    assert (ray_rows["error"].fillna("") == proc_rows["error"].fillna("")).all()


@pytest.mark.slow
def test_rerun_skips_up_to_date_logs_and_force_redoes_them(logdir, tmp_path):
    """A second run skips logs whose outputs are newer than the log (rows read back from their summary JSON,
    outputs untouched) but retries failed ones; a newer log, other replay options or force redo a log."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in GOOD + BROKEN:
        shutil.copy2(logdir / f"{name}.mcap", logs / f"{name}.mcap")
    out = tmp_path / "out"
    config = BatchConfig(out_dir=out, workers=2)
    first = run_batch([logs], config)
    jsons = {n: out / n / f"{n}.json" for n in GOOD}
    mtimes = {n: p.stat().st_mtime_ns for n, p in jsons.items()}

    second = run_batch([logs], config)
    rows = second.rows.set_index("log")
    assert second.n_skipped == 2 and second.n_failed == 2
    assert rows.loc[list(GOOD), "skipped"].all() and not rows.loc[list(BROKEN), "skipped"].any()
    assert {n: p.stat().st_mtime_ns for n, p in jsons.items()} == mtimes
    pd.testing.assert_frame_equal(first.rows.drop(columns="skipped"), second.rows.drop(columns="skipped"))

    later = time.time() + 5  # the log changed after its outputs were written
    os.utime(logs / "stand_pd.mcap", (later, later))
    third = run_batch([logs], config).rows.set_index("log")
    assert not third.loc["stand_pd", "skipped"] and third.loc["stand_pdff", "skipped"]

    other = run_batch([logs], BatchConfig(out_dir=out, workers=2, replay=ReplayConfig(weights={})))
    assert other.n_skipped == 0  # W = I is not what the outputs were made with

    forced = run_batch([logs], BatchConfig(out_dir=out, workers=2, replay=ReplayConfig(weights={}), force=True))
    assert forced.n_skipped == 0 and forced.n_replayed == 2
    assert all(p.stat().st_mtime_ns > mtimes[n] for n, p in jsons.items())


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_a_rerun_continues(logdir, tmp_path):
    """Ctrl-C (SIGINT to the process group) during a batch: exit 130, no .part file, no combined summary,
    every per-log output that exists is complete; a re-run skips exactly the logs that had finished."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for i in range(40):
        shutil.copy2(logdir / "stand_pdff.mcap", logs / f"copy_{i:02d}.mcap")
    out = tmp_path / "out"
    # Ctrl-C in a terminal reaches a foreground job whose SIGINT is Python's KeyboardInterrupt. A test runner
    # started in the background by a non-interactive shell (CI scripts, `make test &`) has SIGINT ignored, and a
    # child inherits SIG_IGN across exec (Python then keeps it): the batch would never see the SIGINT and finish
    # with exit 0. The cause of the failure seen under load; so the child restores the terminal's disposition.
    foreground = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
                  "from pipeline.cli import main; sys.exit(main(sys.argv[1:]))")
    cmd = [sys.executable, "-c", foreground, "batch", str(logs), "--out", str(out), "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("*/*.json")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the batch finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not list(out.rglob("*.part"))
    assert not (out / "summary.parquet").exists() and not (out / "summary.md").exists()
    finished = sorted(p.parent.name for p in out.glob("*/*.json"))
    assert 0 < len(finished) < 40
    for name in finished:
        assert len(pd.read_parquet(out / name / f"{name}.parquet")) == 151

    rerun = run_batch([logs], BatchConfig(out_dir=out, workers=2)).rows
    assert sorted(rerun.loc[rerun["skipped"], "log"]) == finished
    assert (rerun["status"] == "ok").all() and len(rerun) == 40


def test_ray_engine_without_ray_is_one_line_error(logdir, tmp_path, monkeypatch):
    """--engine ray with Ray not importable: one line saying how to get it, exit code 2, nothing written."""
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    rc, _, err = _run_cli(["batch", str(logdir), "--out", str(tmp_path / "out"), "--engine", "ray"])
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "needs Ray" in err and "fbid[ray]" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{tmp}/missing.mcap"], "no such file or directory"),
        (["{tmp}/nothing/*.mcap"], "no file matches"),
        (["{empty}"], "has no .mcap files"),
        (["{logs}", "{dup}"], "logs share the name 'stand_pd'"),
        (["{logs}", "--ray-address", "auto"], "--ray-address needs --engine ray"),
        (["{logs}", "--engine", "ray", "--ray-address", "auto", "--workers", "2"], "--workers does not apply"),
        (["{logs}", "--workers", "0"], "workers must be a positive int"),
        (["{logs}", "--weights", "l_knee_flex"], "JOINT=W"),
    ],
)
def test_bad_batch_input_is_one_line_and_exit_2(logdir, tmp_path, args, message):
    """Inputs that name nothing, clashing log names and contradictory options fail up front: one line, exit 2."""
    (tmp_path / "empty").mkdir()
    (tmp_path / "dup").mkdir()
    shutil.copy2(logdir / "stand_pd.mcap", tmp_path / "dup" / "stand_pd.mcap")
    argv = ["batch", *(a.format(tmp=tmp_path, empty=tmp_path / "empty", logs=logdir,
                                dup=tmp_path / "dup" / "stand_pd.mcap") for a in args),
            "--out", str(tmp_path / "out")]
    rc, _, err = _run_cli(argv)
    assert rc == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads through Linux /proc")
def test_fork_server_preload_starts_no_thread():
    """The fork server forks the workers after importing FORKSERVER_PRELOAD: those imports start no thread
    (a fork copies only the forking thread; a lock another thread holds would stay locked in the child)."""
    code = f"import os, {', '.join(FORKSERVER_PRELOAD)}; print(len(os.listdir('/proc/self/task')))"
    env = {**os.environ, **WORKER_THREAD_ENV}
    threads = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert threads.stdout.strip() == "1"


def test_find_logs_takes_files_directories_and_globs_in_order(logdir):
    """Files as given, directories as their sorted *.mcap, globs sorted; the same file named twice counts once."""
    pdff = logdir / "stand_pdff.mcap"
    found = find_logs([pdff, logdir, str(logdir / "stand_*.mcap")])
    assert found[0] == pdff
    assert [p.name for p in found] == ["stand_pdff.mcap", "not_mcap.mcap", "stand_pd.mcap", "truncated.mcap"]
    with pytest.raises(InputError, match="no logs given"):
        find_logs([])
