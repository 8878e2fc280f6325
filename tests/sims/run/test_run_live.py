"""``fbid-sim run --connect``: a simulation streamed to a Rerun viewer as it runs, batch by batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from helpers import entity_rows, free_port, receiver, wait_received

from pipeline import open_log
from sims.cli import main


def test_run_streams_robot_forces_and_torques_as_it_runs(tmp_path: Path) -> None:
    """A 0.3 s biped run with ``--connect``: the viewer (Rerun's receiver) gets every frame of the robot's joint
    transforms and base, the ground-truth arrows, the torques (tau_ff, tau: the log's values) and the per-foot
    forces (truth: the sum of the log's truth points; pred), and the log is written as without it."""
    got, log = tmp_path / "received.rrd", tmp_path / "run.mcap"
    with receiver(got) as (url, _):
        assert main(["run", "biped_stepping", "--controller", "pdff", "--duration", "0.3", "--out", str(log),
                     "--quiet", "--connect", url]) == 0
        with open_log(log) as r:
            frames = len(r.read_control().t_ns)
        wait_received(got, lambda rows: len(rows.get(("/torques/l_knee_flex", False), ())) >= frames)
    rows = entity_rows(got)
    with open_log(log) as r:
        c, t = r.read_control(), r.read_truth()
    n = len(c.t_ns)
    temporal = {e: df for (e, static), df in rows.items() if not static and e != "/events"}
    assert {"/tf", "/contacts/truth", "/forces/l_foot/z", "/torques/l_knee_flex"} <= set(temporal)
    assert {len(df) for df in temporal.values()} == {n}
    knee = c.tau[:, list(r.header.joint_names).index("l_knee_flex")]
    np.testing.assert_array_equal(np.stack(temporal["/torques/l_knee_flex"]["Scalars:scalars"])[:, -1], knee)
    left = [i for i, p in enumerate(r.header.truth_point_names) if p.startswith("l_foot")]
    fz = np.stack(temporal["/forces/l_foot/z"]["Scalars:scalars"])
    np.testing.assert_allclose(fz[:, 0], t.force[:, left, 2].sum(axis=1), rtol=1e-12)
    assert fz.shape[1] == 2  # truth, pred


def test_unreachable_viewer_records_the_log_anyway(tmp_path: Path, capsys) -> None:
    """No viewer at the address: one warning line naming it, the run recorded, exit 0."""
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    log = tmp_path / "run.mcap"
    assert main(["run", "biped_stand", "--controller", "pd", "--duration", "0.05", "--out", str(log), "--quiet",
                 "--connect", url]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and url in err[0] and log.stat().st_size > 0
