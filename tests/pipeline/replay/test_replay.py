"""fbid replay: recomputation from logs against what the simulator logged and measured."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import sims.robots
from pipeline import open_log
from pipeline.cli import main
from pipeline.replay import ReplayConfig, replay_frames, run_replay

G = 9.81
# eq 15 recomputed from the logged float64 state, in the same algorithm: a few ulps of ~50 N m torques
MACHINE_NM = 1e-9


@pytest.fixture(scope="module")
def logs(short_log):
    return {(name, controller): short_log(name, controller, dur) for name, controller, dur in [
        ("biped_stand", "pdff", 1.0),
        ("biped_stand", "pd", 0.5),
        ("biped_knee_sparing", "pdff_weighted", 0.6),
        ("biped_stepping", "pdff", 2.0),
    ]}


def test_replay_reproduces_the_logged_feedforward(logs):
    """Our own PD+FF log: eq 15 recomputed from the log equals the logged feedforward to machine precision."""
    s = run_replay(logs[("biped_stand", "pdff")])
    assert s["frames"] == 501
    assert s["tau_ff_max_error_Nm"] < MACHINE_NM


def test_replay_uses_the_weights_recorded_in_the_log(logs):
    """The knee-sparing log's eq-16 weights come from the log; replaying with W = I instead differs."""
    log = logs[("biped_knee_sparing", "pdff_weighted")]
    assert run_replay(log)["tau_ff_max_error_Nm"] < MACHINE_NM
    assert run_replay(log, ReplayConfig(weights={}))["tau_ff_max_error_Nm"] > 1.0


def test_model_mass_scale_changes_the_recomputed_torque(logs):
    """A replay model with 10% heavier links no longer reproduces the controller's feedforward."""
    s = run_replay(logs[("biped_stand", "pdff")], ReplayConfig(model_mass_scale=1.1))
    assert s["tau_ff_max_error_Nm"] > 1.0


def test_pd_log_has_no_feedforward_to_compare(logs):
    """A PD-only log: no feedforward check, contact forces still estimated (they need no feedforward)."""
    s = run_replay(logs[("biped_stand", "pd")])
    assert s["tau_ff_max_error_Nm"] is None
    assert s["contact_force_error_rms_N"]["est"] is not None


def test_contact_forces_match_ground_truth_when_standing(logs):
    """Standing: per-foot forces of every source (pred, momentum, eq 17 both ways, eq 6, feasible) are within 2% of
    m g of the plant's truth.

    2% of m g (about 11 N): the plant's feet are 2 mm springs, so the rigid-contact model is off by
    the small foot motions; measured errors are well below (see the summary numbers in the README).
    """
    table = pd.concat(b.table for b in replay_frames(open_log(logs[("biped_stand", "pdff")])))
    mg = sims.robots.load("biped").model().total_mass_kg * G
    settled = table.iloc[100:]  # after 0.2 s
    for src in ("pred", "momentum", "eq17_diff", "eq17_smooth", "eq6", "feasible"):
        err = settled[f"f_err_{src}_N"].to_numpy()
        assert np.nanmax(err) < 0.02 * mg, src
    fz = settled["f_truth_l_foot_z_N"] + settled["f_truth_r_foot_z_N"]
    np.testing.assert_allclose(fz, mg, rtol=0.01)


def test_truth_contact_mode_replays_with_the_plant_contacts(logs):
    """--contacts truth: contact sets from the ground-truth forces; standing gives both feet, rank 12."""
    table = pd.concat(
        b.table for b in replay_frames(open_log(logs[("biped_stand", "pdff")]), ReplayConfig(contacts="truth"))
    )
    assert (table["rank_J"].iloc[10:] == 12).all()
    assert (table["n_contacts"].iloc[10:] == 8).all()


def test_batch_size_does_not_change_the_table(logs):
    """Streaming in batches of 37 frames gives the same table as one batch (bounded memory, same numbers)."""
    log = logs[("biped_stepping", "pdff")]
    a = pd.concat(b.table for b in replay_frames(open_log(log), ReplayConfig(batch_frames=37)))
    b = pd.concat(b.table for b in replay_frames(open_log(log), ReplayConfig(batch_frames=4096)))
    assert list(a.columns) == list(b.columns) and len(a) == len(b) == 1001
    num = [c for c in a.columns if c != "jump_class"]
    np.testing.assert_allclose(a[num].to_numpy(float), b[num].to_numpy(float), rtol=1e-12, atol=1e-9)
    assert (a["jump_class"].to_numpy() == b["jump_class"].to_numpy()).all()


def test_table_file_gathers_batches_into_row_groups(logs, tmp_path, monkeypatch):
    """The Parquet table holds batches of 37 frames in row groups of ROW_GROUP_ROWS rows, a batch split where a
    row group fills (the writer's metadata grows by row group, not by frame), and the file reads back as the
    replayed batches' table: the same dtypes and pandas metadata ``from_pandas`` gives, NaN stored as null."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from pipeline.replay import sinks

    log = logs[("biped_stepping", "pdff")]
    monkeypatch.setattr(sinks, "ROW_GROUP_ROWS", 300)
    out = tmp_path / "t.parquet"
    run_replay(log, ReplayConfig(batch_frames=37), table=out)
    meta = pq.ParquetFile(out).metadata
    sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    assert sizes == [300, 300, 300, 101]  # 1001 frames: full row groups, the rest at the close
    expected = pd.concat([b.table for b in replay_frames(open_log(log), ReplayConfig(batch_frames=37))],
                         ignore_index=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out), expected)
    assert pq.ParquetFile(out).schema_arrow.equals(pa.Schema.from_pandas(expected, preserve_index=False),
                                                   check_metadata=True)
    stored = pq.read_table(out)
    nan_columns = [c for c in expected.columns if expected[c].dtype == float and expected[c].isna().any()]
    assert nan_columns  # the stepping log has NaN jumps (dependent rows) and no truth
    for c in nan_columns:
        assert stored.column(c).null_count == int(expected[c].isna().sum()), c
    # dictionaries for the integer and string columns, none for the floats (their values are mostly distinct);
    # Parquet writes booleans bit-packed, never with a dictionary
    chunks = {meta.row_group(0).column(i).path_in_schema: meta.row_group(0).column(i).encodings
              for i in range(meta.num_columns)}
    kinds = {c: expected[c].dtype.kind for c in chunks}
    assert {k for k in kinds.values()} >= {"f", "i", "b"}
    for c, encodings in chunks.items():
        if kinds[c] != "b":
            assert ("RLE_DICTIONARY" in encodings) == (kinds[c] != "f"), (c, encodings)


def test_contact_switches_are_the_only_torque_jumps(logs):
    """Stepping: the lift-off is classified as a contact switch; nothing is unexplained; P and tau are
    continuous between frames with the same contacts."""
    s = run_replay(logs[("biped_stepping", "pdff")])
    assert s["log_events"].get("contact_switch", 0) >= 1
    assert s["jump_events"]["contact_switch"] >= 1
    assert s["jump_events"]["unexplained"] == 0
    assert s["max_jump_same_contacts"]["P"] < 0.05


def test_cli_replay_writes_table_summary_and_rrd(logs, tmp_path, capsys):
    """fbid replay LOG --table --summary --rrd: exit 0, all three files, the summary printed."""
    log = logs[("biped_stand", "pdff")]
    t, s, r = tmp_path / "t.parquet", tmp_path / "s.json", tmp_path / "r.rrd"
    assert main(["replay", str(log), "--table", str(t), "--summary", str(s), "--rrd", str(r), "--quiet"]) == 0
    assert len(pd.read_parquet(t)) == 501
    assert json.loads(s.read_text())["frames"] == 501
    assert r.stat().st_size > 0
    assert main(["replay", str(log)]) == 0
    assert "feedforward reproduced" in capsys.readouterr().out


def test_cli_inspect(logs, capsys):
    """fbid inspect prints robot, joints, channels and rate."""
    assert main(["inspect", str(logs[("biped_stand", "pdff")])]) == 0
    out = capsys.readouterr().out
    assert "robot biped" in out and "/fbid/control" in out and "500.0 Hz" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay", "{tmp}/missing.mcap"], "cannot open the log"),
        (["replay", "{log}", "--table", "{log}"], "would overwrite the input log"),
        (["replay", "{log}", "--weights", "l_kne=0.1"], "unknown joint 'l_kne'"),
        (["replay", "{log}", "--weights", "l_knee_flex=-1"], "must be a positive number"),
        (["replay", "{log}", "--weights", "l_knee_flex"], "JOINT=W"),
        (["replay", "{log}", "--model-mass-scale", "0"], "positive number"),
        (["replay", "{log}", "--connect", "http://127.0.0.1:9876"], "a Rerun viewer URL is rerun+http://HOST:PORT/proxy"),
        (["replay", "{log}", "--spawn", "--serve-web"], "--spawn and --serve-web both host"),
        (["replay", "{log}", "--mcap", "{tmp}/out.parquet"], "the results MCAP file name must end in .mcap"),
        (["replay", "{log}", "--mcap", "{log}"], "the results MCAP output would overwrite the input log"),
        (["inspect", "{tmp}/missing.mcap"], "cannot open the log"),
    ],
)
def test_cli_bad_input_is_one_line_and_nonzero(logs, tmp_path, capsys, args, message):
    """Bad input: one line on stderr naming the problem, a non-zero exit code, no traceback."""
    log = str(logs[("biped_stand", "pd")])
    argv = [a.format(tmp=tmp_path, log=log) for a in args]
    assert main(argv) != 0
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_failed_replay_leaves_earlier_outputs_untouched(logs, tmp_path):
    """A replay that fails keeps the earlier complete outputs as they were and leaves no .part file."""
    log = str(logs[("biped_stand", "pd")])
    t = tmp_path / "t.parquet"
    assert main(["replay", log, "--table", str(t), "--quiet"]) == 0
    before = t.read_bytes()
    assert main(["replay", log, "--table", str(t), "--weights", "nope=1", "--quiet"]) != 0
    assert t.read_bytes() == before
    assert not list(tmp_path.glob("*.part"))


def test_log_metrics_equal_direct_computation(logs):
    """pipeline.replay.metrics: streamed RMS tracking/torque and feedforward share equal numpy on the whole log."""
    from pipeline.replay import log_metrics

    path = logs[("biped_stepping", "pdff")]
    m = log_metrics(path)
    c = open_log(path).read_control()
    rms = np.sqrt(np.mean((c.q[:, 7:] - c.q_des) ** 2, axis=0))
    np.testing.assert_allclose(list(m["rms_tracking_rad"].values()), rms, rtol=1e-12)
    np.testing.assert_allclose(list(m["rms_torque_Nm"].values()), np.sqrt(np.mean(c.tau**2, axis=0)), rtol=1e-12)
    share = np.abs(c.tau_ff).sum() / (np.abs(c.tau_ff).sum() + np.abs(c.tau_fb).sum())
    assert m["ff_share"] == pytest.approx(share, rel=1e-12)
    assert m["events"]["contact_switch"] >= 1 and m["frames"] == len(c.t_ns)


def test_yaw_sweep_flips_householder_q_but_not_the_torque(tmp_path):
    """A synthetic log turning the standing biped (6-D foot contacts) through 180 deg of yaw: LAPACK's Q
    flips sign at 90 deg (J_C[0, 0] = cos yaw crosses zero); the replay classifies those jumps as
    q_only (harmless), finds nothing unexplained, and P and tau stay continuous."""
    import pinocchio as pin

    from pipeline import LogHeader, LogWriter

    spec = sims.robots.load("biped")
    model = spec.model()
    contacts = ("l_foot_frame", "r_foot_frame")
    header = LogHeader(spec, model.joint_names, contacts, (), "yaw_sweep", "pd", 0, 2_000_000, 1_000_000)
    path = tmp_path / "yaw.mcap"
    F = 500
    yaw = np.linspace(0.0, np.pi, F)
    n = model.n_joints
    with LogWriter(path, header) as w:
        for i in range(F):
            q = model.neutral()
            q[2] = spec.nominal_base_height_m
            q[3:7] = pin.Quaternion(pin.utils.rpyToMatrix(0.0, 0.0, yaw[i])).coeffs()
            q[7:] = model.joint_vector(spec.nominal_q)
            z = np.zeros(n)
            w.write_frame(i * 2_000_000, q, np.zeros(model.nv), np.zeros(model.nv), q[7:], z, z, z, z,
                          np.ones(2, dtype=bool))
    table = pd.concat(b.table for b in replay_frames(open_log(path)))
    flips = table["jump_Q_raw"].to_numpy() > 0.5
    assert flips.sum() >= 1, "the raw Householder Q did not flip"
    assert set(table["jump_class"][flips]) == {"q_only"}
    assert (table["jump_class"] != "unexplained").all()
    assert np.nanmax(table["jump_P"]) < 0.02  # P moves by O(yaw step) only
    assert np.nanmax(table["jump_tau_Nm"]) < 0.5
    assert np.nanmax(table["jump_Q_canonical"]) < 0.05  # the canonical (diag R > 0) Q does not flip
