"""Live Rerun: a replay streamed to a viewer while it is computed. The receiver is Rerun's own gRPC server (``rerun
--port P --save FILE``, a subprocess on a free port); what it received must equal the ``.rrd`` of the same replay:
entities, row counts and values."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import urllib.request
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import (
    RERUN,
    START_TIMEOUT_S,
    default_sigint,
    entity_rows,
    free_port,
    receiver,
    same_row_counts,
    stop,
    wait_received,
)

import pipeline.viz.live as live
from pipeline.cli import main

FBID = Path(sys.executable).with_name("fbid")


def cell(x: Any) -> Any:
    """A comparable form of a dataframe cell (arrays of arrays, strings, NaN-aware floats)."""
    if isinstance(x, np.ndarray | list):
        return [cell(v) for v in x]
    if isinstance(x, float) and np.isnan(x):
        return "nan"
    return x


def assert_same_recording(received: Path, rrd: Path) -> None:
    """The same entities (static and temporal), the same number of rows each, the same values; ``/__properties``
    (the recording's own id and start time) excepted."""
    ours, theirs = entity_rows(rrd), entity_rows(received)
    ours.pop(("/__properties", True), None)
    theirs.pop(("/__properties", True), None)
    assert set(theirs) == set(ours)
    for key, df in ours.items():
        got = theirs[key]
        assert list(got.columns) == list(df.columns), key
        assert len(got) == len(df), key
        for col in df.columns:
            assert [cell(v) for v in got[col]] == [cell(v) for v in df[col]], (key, col)


@pytest.fixture(scope="module")
def log(short_log: Callable[..., Path]) -> Path:
    return short_log("biped_stand", "pdff", 0.5)


def test_connect_streams_what_the_rrd_holds(log: Path, tmp_path: Path) -> None:
    """``fbid replay LOG --connect URL --rrd OUT.rrd``: the running viewer (Rerun's receiver) gets the same
    recording as the file, and the layout (a blueprint) too."""
    import rerun as rr

    got = tmp_path / "received.rrd"
    with receiver(got) as (url, _):
        assert main(["replay", str(log), "--connect", url, "--rrd", str(tmp_path / "out.rrd"), "--quiet"]) == 0
        wait_received(got, same_row_counts(tmp_path / "out.rrd"))
    assert_same_recording(got, tmp_path / "out.rrd")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert rr.chunk.RrdReader(got).blueprints()


def test_unreachable_viewer_is_one_line_and_the_outputs_complete(log: Path, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A viewer address nobody listens on: one warning line naming it, exit 0, the .rrd and summary written."""
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    rrd, summary = tmp_path / "o.rrd", tmp_path / "o.json"
    assert main(["replay", str(log), "--connect", url, "--rrd", str(rrd), "--summary", str(summary), "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fbid: warning: no Rerun viewer at {url} (")
    assert rrd.stat().st_size > 0 and summary.stat().st_size > 0


def test_spawn_starts_the_viewer_and_streams_into_it(log: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """``--spawn`` (no file needed) starts the viewer on --grpc-port and streams into it: here the viewer is
    Rerun's receiver saving what arrives (a headless stand-in for the window), which then equals a .rrd of the
    same replay."""
    got, pid_file = tmp_path / "spawned.rrd", tmp_path / "viewer.pid"
    script = tmp_path / "viewer.sh"
    script.write_text(f'#!/bin/sh\necho $$ > "{pid_file}"\nexec "{RERUN}" "$@" --save "{got}"\n')
    script.chmod(0o755)
    monkeypatch.setattr(live, "bundled_viewer", lambda: str(script))
    assert main(["replay", str(log), "--spawn", "--grpc-port", str(free_port()), "--quiet"]) == 0
    assert main(["replay", str(log), "--rrd", str(tmp_path / "out.rrd"), "--quiet"]) == 0
    pid = int(pid_file.read_text())  # the viewer runs detached, as a user's would: stop it to finish its file
    os.kill(pid, signal.SIGTERM)  # (SIGINT may be ignored: it is when the test runner runs in the background)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline and Path(f"/proc/{pid}").exists() and "Z" not in _state(pid):
        time.sleep(0.05)
    assert_same_recording(got, tmp_path / "out.rrd")


def _state(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    return "Z"


def test_a_viewer_that_cannot_start_is_one_line(log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A viewer that exits at once (no display): one warning line, exit 0, the other outputs written."""
    monkeypatch.setattr(live, "bundled_viewer", lambda: "/bin/false")
    out = tmp_path / "o.json"
    assert main(["replay", str(log), "--spawn", "--grpc-port", str(free_port()), "--summary", str(out),
                 "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exited at once" in err[0] and out.stat().st_size > 0


@pytest.mark.slow
def test_serve_web_serves_the_page_and_the_recording(log: Path, tmp_path: Path) -> None:
    """``--serve-web``: prints the web viewer's URL before replaying, serves the page, keeps the recording for late
    viewers after the replay (a viewer connecting then gets all of it: equal to the .rrd), Ctrl-C ends it (exit 0)."""
    grpc, web = free_port(), free_port()
    rrd = tmp_path / "out.rrd"
    proc = subprocess.Popen([str(FBID), "replay", str(log), "--serve-web", "--grpc-port", str(grpc), "--web-port",
                             str(web), "--rrd", str(rrd), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None and proc.stderr is not None
        first = proc.stdout.readline().decode()
        assert first.startswith(f"fbid: serving a web viewer at http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F")
        done = proc.stderr.readline().decode()
        assert "the replay is done" in done
        page = urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=30).read()
        assert b"<html" in page.lower()
        got = tmp_path / "late.rrd"
        late = subprocess.Popen([RERUN, "--connect", f"rerun+http://127.0.0.1:{grpc}/proxy", "--save", str(got)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=default_sigint)
        size, deadline = -1, time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:  # until the file stops growing
            time.sleep(1.0)
            now = got.stat().st_size if got.exists() else 0
            if now == size and now > 0:
                break
            size = now
        stop(late)
        assert_same_recording(got, rrd)
    finally:
        stop(proc)
    assert proc.returncode == 0


def test_a_viewer_that_goes_away_ends_the_stream_not_the_replay(log: Path, tmp_path: Path) -> None:
    """The viewer connected, then killed before the first batch: one ViewerWarning naming it when the batch cannot
    be delivered, nothing more is sent, and the replay's outputs are written."""
    from pipeline.errors import ViewerWarning
    from pipeline.replay import run_replay

    got = tmp_path / "gone.rrd"
    with receiver(got) as (url, proc):
        viewer = live.LiveViewer.open(live.LiveTargets(connect=url))
        assert viewer is not None
        stop(proc, signal.SIGKILL)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            summary = run_replay(log, summary=tmp_path / "s.json", live=viewer)
    gone = [w for w in caught if issubclass(w.category, ViewerWarning)]
    assert len(gone) == 1 and f"the Rerun viewer at {url} stopped receiving" in str(gone[0].message)
    assert not viewer.alive and summary["frames"] > 0 and (tmp_path / "s.json").stat().st_size > 0
