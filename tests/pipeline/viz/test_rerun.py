"""The Rerun sink (pipeline.viz.rerun) against references that share no code with it.

References: Rerun's own reader (``rerun.chunk.RrdReader`` and its DataFusion queries), the ``rerun`` CLI
(``rrd verify``, ``mcap convert --timeline-type duration``, ``rrd merge``) and Pinocchio's joint
placements for the animated URDF. The log is a real 0.5 s ``biped_stand`` / ``pdff`` simulation; the
table is built from its logged torques and ground-truth forces plus seeded noise.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
import rerun as rr

import pipeline.viz.rerun as sink
from pipeline import open_log
from pipeline.errors import FbidError, InputError, ModelError
from pipeline.viz.rerun import TIMELINE, series_from_table, write_rrd

RERUN = Path(sys.executable).parent / "rerun"
FLOAT32_ATOL = 2e-6  # Rerun stores translations, quaternions and arrows as float32 (values of order 1)
FORCE_SCALE = 1e-3  # m per N, the sink's default


# ---------------------------------------------------------------------------------------------
# Fixtures: one real log, one table, one written recording
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def log_path(short_log: Any) -> Path:
    return short_log("biped_stand", "pdff", 0.5)


@pytest.fixture(scope="session")
def replay(log_path: Path) -> dict[str, Any]:
    """What the pipeline would hand to write_rrd: header, t_ns, q, a table, events, ground truth."""
    with open_log(log_path) as reader:
        header = reader.header
        control = reader.read_control()
        truth = reader.read_truth()
        events = reader.events()
    rng = np.random.default_rng(0)
    frames = len(control.t_ns)
    cols: dict[str, Any] = {}
    for i, joint in enumerate(header.joint_names):
        cols[f"tau_id_{joint}_Nm"] = control.tau_ff[:, i] + rng.normal(scale=0.1, size=frames)
        cols[f"tau_ff_{joint}_Nm"] = control.tau_ff[:, i]
        cols[f"tau_{joint}_Nm"] = control.tau[:, i]
    for foot, points in header.robot_spec.feet.items():
        idx = [header.truth_point_names.index(p) for p in points]
        for k, axis in enumerate("xyz"):
            f_truth = truth.force[:, idx, k].sum(axis=1)
            cols[f"f_truth_{foot}_{axis}_N"] = f_truth
            cols[f"f_momentum_{foot}_{axis}_N"] = f_truth + rng.normal(scale=1.0, size=frames)
    cols["f_err_momentum_N"] = rng.random(frames)
    cols["rank_J"] = np.full(frames, 12.0)
    cond = 1.0 + rng.random(frames)
    cond[::10] = np.inf  # singular A every 10th frame
    cols["cond_A"] = cond
    cols["underactuated"] = np.arange(frames) % 3 == 0  # bool
    cols["jump_P"] = rng.random(frames)
    cols["not_a_series"] = rng.random(frames)  # unknown: ignored
    cols["tau_unknown_joint_Nm"] = rng.random(frames)  # no such joint: ignored
    return {
        "header": header,
        "t_ns": control.t_ns,
        "q": control.q,
        "table": pd.DataFrame(cols),
        "events": events,
        "truth_positions": truth.position,
        "truth_forces": truth.force,
    }


def _write(path: Path, replay: dict[str, Any], **kw: Any) -> Path:
    args = {**replay, **kw}
    write_rrd(
        path,
        args["header"],
        args["t_ns"],
        args["q"],
        args["table"],
        args["events"],
        truth_positions=args["truth_positions"],
        truth_forces=args["truth_forces"],
        **{k: v for k, v in kw.items() if k not in replay},
    )
    return path


@pytest.fixture(scope="session")
def rrd(tmp_path_factory: pytest.TempPathFactory, replay: dict[str, Any]) -> Path:
    return _write(tmp_path_factory.mktemp("rerun_out") / "replay.rrd", replay)


@pytest.fixture(scope="session")
def store(rrd: Path) -> Any:
    return rr.chunk.RrdReader(rrd).stream().collect()


def _frame(store: Any, entity: str) -> pd.DataFrame:
    return store.reader(index=TIMELINE, contents=entity).to_pandas()


def _t_ns(df: pd.DataFrame) -> np.ndarray:
    return df[TIMELINE].to_numpy().astype("timedelta64[ns]").astype(np.int64)


def _stack(df: pd.DataFrame, column: str) -> np.ndarray:
    """(rows, k) from a column whose cells hold one k-vector each (Scalars with k series)."""
    return np.stack([np.asarray(cell, dtype=np.float64) for cell in df[column]])


def _stack_instances(df: pd.DataFrame, column: str) -> np.ndarray:
    """(rows, instances, d) from a column whose cells hold a list of d-vectors (Transform3D, Arrows3D)."""
    return np.stack([np.stack([np.asarray(v, dtype=np.float64) for v in cell]) for cell in df[column]])


def _convert(log: Path, out: Path, *extra: str) -> Path:
    done = subprocess.run(
        [RERUN, "mcap", "convert", "--timeline-type", "duration", *extra, log, "-o", out],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return out


# ---------------------------------------------------------------------------------------------
# The file as a whole
# ---------------------------------------------------------------------------------------------
def test_rrd_verifies(rrd: Path) -> None:
    """``rerun rrd verify`` loads and interprets every chunk of the written file (exit code 0)."""
    assert RERUN.exists(), f"the rerun CLI (rerun-sdk) is missing from {RERUN.parent}"
    done = subprocess.run([RERUN, "rrd", "verify", rrd], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_one_recording_and_a_stored_blueprint(rrd: Path) -> None:
    """The file holds one recording with the requested application id, and the default blueprint."""
    reader = rr.chunk.RrdReader(rrd)
    recordings = reader.recordings()
    assert [r.application_id for r in recordings] == ["fbid"]
    assert len(reader.blueprints()) == 1
    assert not rrd.with_name(rrd.name + ".part").exists()


def test_blueprint_has_the_3d_view_text_log_and_one_plot_per_series(rrd: Path, replay: dict[str, Any]) -> None:
    """The stored blueprint has a 3D view in the "world" frame, a text log of /events, and a time-series view
    at each series entity (one per joint, foot axis, numeric, jump) plus one for /force_error."""
    reader = rr.chunk.RrdReader(rrd)
    blueprint = reader.stream(store=reader.blueprints()[0]).collect()
    df = blueprint.reader(index="blueprint", fill_latest_at=True).to_pandas()
    last = df.iloc[-1]
    origins: dict[str, list[str]] = {}
    for col in df.columns:
        if col.endswith(":ViewBlueprint:class_identifier"):
            view = col.removesuffix(":ViewBlueprint:class_identifier")
            origins.setdefault(last[col][0], []).append(last[f"{view}:ViewBlueprint:space_origin"][0])
    assert origins["3D"] == ["/"] and origins["TextLog"] == ["/events"]
    series = [s.entity for s in series_from_table(replay["header"], replay["table"])]
    expected = [e for e in series if not e.startswith("/force_error/")] + ["/force_error"]
    assert sorted(origins["TimeSeries"]) == sorted(expected)
    targets = [last[c][0] for c in df.columns if c.endswith("SpatialInformation:target_frame")]
    assert targets == ["world"]


def test_only_the_duration_timeline(store: Any) -> None:
    """Every temporal chunk is on the one timeline TIMELINE, of Arrow type duration[ns] (no log_time/log_tick)."""
    schema = store.schema()
    assert [ix.name for ix in schema.index_columns()] == [TIMELINE]
    assert str(schema.to_arrow().field(TIMELINE).type) == "duration[ns]"


@pytest.mark.slow
def test_timeline_matches_rerun_mcap_convert(tmp_path: Path, log_path: Path, store: Any) -> None:
    """``rerun mcap convert --timeline-type duration`` of the same log has a timeline of our name and type,
    on which the log's control channel sits at the same stamps as our series."""
    converted = rr.chunk.RrdReader(_convert(log_path, tmp_path / "converted.rrd")).stream().collect()
    schema = converted.schema()
    assert TIMELINE in [ix.name for ix in schema.index_columns()]
    assert schema.to_arrow().field(TIMELINE).type == store.schema().to_arrow().field(TIMELINE).type
    theirs = _t_ns(converted.reader(index=TIMELINE, contents="/fbid/control").to_pandas())
    ours = _t_ns(_frame(store, "/numerics/rank_J"))
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.slow
def test_merge_with_the_converted_log_gives_one_recording(tmp_path: Path, log_path: Path, replay: dict) -> None:
    """Converted with our application and recording ids, the source log and our file merge (``rerun rrd merge``)
    into one recording with no timeline of ours added; the converter's /tf and ours agree frame by frame."""
    ours = _write(tmp_path / "ours.rrd", replay, recording_id="fbid-test-merge")
    converted = _convert(
        log_path, tmp_path / "converted.rrd", "--application-id", "fbid", "--recording-id", "fbid-test-merge"
    )
    merged = tmp_path / "merged.rrd"
    done = subprocess.run([RERUN, "rrd", "merge", converted, ours, "-o", merged], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    reader = rr.chunk.RrdReader(merged)
    assert [(r.application_id, r.recording_id) for r in reader.recordings()] == [("fbid", "fbid-test-merge")]
    merged_store = reader.stream().collect()
    converted_store = rr.chunk.RrdReader(converted).stream().collect()
    names = {ix.name for ix in merged_store.schema().index_columns()}
    assert names == {ix.name for ix in converted_store.schema().index_columns()}

    ours_tf = _frame(rr.chunk.RrdReader(ours).stream().collect(), "/tf")
    theirs_tf = converted_store.reader(index=TIMELINE, contents="/tf").to_pandas()
    np.testing.assert_array_equal(_t_ns(ours_tf), _t_ns(theirs_tf))
    for comp in ("Transform3D:translation", "Transform3D:quaternion"):
        np.testing.assert_array_equal(
            _stack_instances(ours_tf, f"/tf:{comp}"), _stack_instances(theirs_tf, f"/tf:{comp}")
        )


# ---------------------------------------------------------------------------------------------
# Time series read back
# ---------------------------------------------------------------------------------------------
def test_torque_series_read_back_exactly(store: Any, replay: dict[str, Any]) -> None:
    """/torques/<joint> holds tau_id, tau_ff, tau (float64, bit-exact) at the log's t_ns, named by SeriesLines."""
    joint = replay["header"].joint_names[3]
    entity = f"/torques/{joint}"
    df = _frame(store, entity)
    np.testing.assert_array_equal(_t_ns(df), replay["t_ns"])
    table = replay["table"]
    expected = table[[f"tau_id_{joint}_Nm", f"tau_ff_{joint}_Nm", f"tau_{joint}_Nm"]].to_numpy()
    np.testing.assert_array_equal(_stack(df, f"{entity}:Scalars:scalars"), expected)
    static = store.reader(index=None, contents=entity).to_pandas()
    assert list(static[f"{entity}:SeriesLines:names"].iloc[0]) == ["tau_id", "tau_ff", "tau"]


def test_force_series_read_back_exactly(store: Any, replay: dict[str, Any]) -> None:
    """/forces/<foot>/<axis> holds one series per source present (truth, momentum here), bit-exact, at t_ns."""
    foot = next(iter(replay["header"].robot_spec.feet))
    entity = f"/forces/{foot}/z"
    df = _frame(store, entity)
    np.testing.assert_array_equal(_t_ns(df), replay["t_ns"])
    expected = replay["table"][[f"f_truth_{foot}_z_N", f"f_momentum_{foot}_z_N"]].to_numpy()
    np.testing.assert_array_equal(_stack(df, f"{entity}:Scalars:scalars"), expected)
    static = store.reader(index=None, contents=entity).to_pandas()
    assert list(static[f"{entity}:SeriesLines:names"].iloc[0]) == ["truth", "momentum"]


def test_cond_a_inf_is_written_as_nan_and_bools_as_0_1(store: Any, replay: dict[str, Any]) -> None:
    """cond_A = +inf (singular A) reads back as NaN, finite values unchanged; underactuated (bool) as 0/1."""
    cond = replay["table"]["cond_A"].to_numpy()
    got = _stack(_frame(store, "/numerics/cond_A"), "/numerics/cond_A:Scalars:scalars")[:, 0]
    np.testing.assert_array_equal(np.isnan(got), np.isinf(cond))
    np.testing.assert_array_equal(got[np.isfinite(cond)], cond[np.isfinite(cond)])
    flags = _stack(_frame(store, "/numerics/underactuated"), "/numerics/underactuated:Scalars:scalars")[:, 0]
    np.testing.assert_array_equal(flags, replay["table"]["underactuated"].to_numpy().astype(float))


def test_unknown_columns_are_ignored(store: Any, replay: dict[str, Any]) -> None:
    """Only recognised columns become entities: the table's unknown columns leave no trace in the file."""
    entities = set(store.schema().entity_paths())
    planned = {s.entity for s in series_from_table(replay["header"], replay["table"])}
    assert {
        e for e in entities if e.split("/")[1] in {"torques", "forces", "force_error", "numerics", "jumps"}
    } == planned
    used = {c for s in series_from_table(replay["header"], replay["table"]) for c in s.columns}
    assert set(replay["table"].columns) - used == {"not_a_series", "tau_unknown_joint_Nm"}


def test_events_are_text_log_entries_at_their_times(store: Any, replay: dict[str, Any]) -> None:
    """Each event is one TextLog entry at its t_ns whose text starts with its kind."""
    df = _frame(store, "/events")
    events = replay["events"]
    assert len(events) > 0
    np.testing.assert_array_equal(_t_ns(df), [e.t_ns for e in events])
    for text, event in zip(df["/events:TextLog:text"], events, strict=True):
        assert text[0].startswith(event.kind)


# ---------------------------------------------------------------------------------------------
# Robot and contact forces
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def random_q(replay: dict[str, Any]) -> np.ndarray:
    """The log's q with every joint at a seeded uniform angle in [-1, 1] rad (biped_stand leaves many at 0)."""
    q = replay["q"].copy()
    q[:, 7:] = np.random.default_rng(1).uniform(-1.0, 1.0, size=q[:, 7:].shape)
    return q


def test_joint_transforms_every_frame_match_pinocchio(
    tmp_path: Path, replay: dict[str, Any], random_q: np.ndarray
) -> None:
    """/joint_transforms/<joint> has one Transform3D per frame equal to Pinocchio's joint placement liMi (URDF
    origin times the joint motion at q_j), for every joint and frame of a random configuration."""
    header = replay["header"]
    store = rr.chunk.RrdReader(_write(tmp_path / "random_q.rrd", replay, q=random_q)).stream().collect()
    model = pin.buildModelFromXML(header.robot_spec.urdf_xml)
    data = model.createData()
    q_log = random_q
    frames = len(replay["t_ns"])
    placements: dict[str, list[pin.SE3]] = {j: [] for j in header.joint_names}
    for f in range(frames):
        qp = pin.neutral(model)
        for i, joint in enumerate(header.joint_names):
            qp[model.joints[model.getJointId(joint)].idx_q] = q_log[f, 7 + i]
        pin.forwardKinematics(model, data, qp)
        for joint in header.joint_names:
            placements[joint].append(data.liMi[model.getJointId(joint)].copy())

    for joint in header.joint_names:
        entity = f"/joint_transforms/{joint}"
        df = _frame(store, entity)
        np.testing.assert_array_equal(_t_ns(df), replay["t_ns"])
        translation = _stack_instances(df, f"{entity}:Transform3D:translation")[:, 0]
        quat_xyzw = _stack_instances(df, f"{entity}:Transform3D:quaternion")[:, 0]
        for f in range(frames):
            expected = placements[joint][f]
            rotation = pin.Quaternion(quat_xyzw[f]).normalized().toRotationMatrix()
            np.testing.assert_allclose(rotation, expected.rotation, atol=FLOAT32_ATOL, err_msg=f"{joint} frame {f}")
            np.testing.assert_allclose(translation[f], expected.translation, atol=FLOAT32_ATOL)


def test_joint_transform_parents_are_urdf_links(store: Any, replay: dict[str, Any]) -> None:
    """Every joint transform's parent_frame/child_frame are the URDF's parent and child link of that joint."""
    root = ET.fromstring(replay["header"].robot_spec.urdf_xml)
    links = {j.get("name"): (j.find("parent").get("link"), j.find("child").get("link")) for j in root.iter("joint")}
    for joint in replay["header"].joint_names:
        entity = f"/joint_transforms/{joint}"
        df = _frame(store, entity)
        parents = {c[0] for c in df[f"{entity}:Transform3D:parent_frame"]}
        children = {c[0] for c in df[f"{entity}:Transform3D:child_frame"]}
        assert (parents, children) == ({links[joint][0]}, {links[joint][1]})


def test_base_transform_every_frame(store: Any, replay: dict[str, Any]) -> None:
    """/tf has one world -> base_link Transform3D per frame equal to q[:, 0:3] and q[:, 3:7] (x y z w)."""
    df = _frame(store, "/tf")
    q = replay["q"]
    np.testing.assert_array_equal(_t_ns(df), replay["t_ns"])
    assert {c[0] for c in df["/tf:Transform3D:parent_frame"]} == {"world"}
    assert {c[0] for c in df["/tf:Transform3D:child_frame"]} == {replay["header"].base_link}
    np.testing.assert_allclose(_stack_instances(df, "/tf:Transform3D:translation")[:, 0], q[:, :3], atol=FLOAT32_ATOL)
    np.testing.assert_allclose(_stack_instances(df, "/tf:Transform3D:quaternion")[:, 0], q[:, 3:7], atol=FLOAT32_ATOL)


def test_urdf_geometry_and_static_joints_are_static(store: Any, replay: dict[str, Any]) -> None:
    """The URDF importer's geometry (under /<robot name>) and /tf_static are static, one static origin per joint."""
    static = store.reader(index=None, contents="/**").to_pandas()
    robot = ET.fromstring(replay["header"].robot_spec.urdf_xml).get("name")
    assert any(c.startswith(f"/{robot}/visual_geometries/") for c in static.columns)
    assert "/tf_static:Transform3D:child_frame" in static.columns
    chunks = [line for line in store.summary().splitlines() if line.startswith("/tf_static ")]
    assert chunks and all("static=True" in line for line in chunks)
    assert sum(int(line.split("rows=")[1].split()[0]) for line in chunks) == len(replay["header"].joint_names)


def test_contact_arrows_at_truth_points(store: Any, replay: dict[str, Any]) -> None:
    """/contacts/truth holds one arrow per truth point and frame: origin = position, vector = 1 mm/N * force."""
    df = _frame(store, "/contacts/truth")
    np.testing.assert_array_equal(_t_ns(df), replay["t_ns"])
    origins = _stack_instances(df, "/contacts/truth:Arrows3D:origins")
    vectors = _stack_instances(df, "/contacts/truth:Arrows3D:vectors")
    np.testing.assert_allclose(origins, replay["truth_positions"], atol=FLOAT32_ATOL)
    np.testing.assert_allclose(vectors, FORCE_SCALE * replay["truth_forces"], rtol=1e-6, atol=FLOAT32_ATOL)


# ---------------------------------------------------------------------------------------------
# The pure part: table columns -> series
# ---------------------------------------------------------------------------------------------
def test_series_from_table_orders_and_names(replay: dict[str, Any]) -> None:
    """series_from_table keeps plot order (torques, forces, force_error, numerics, jumps) and source order."""
    series = series_from_table(replay["header"], replay["table"])
    groups = [s.entity.split("/")[1] for s in series]
    order = ["torques", "forces", "force_error", "numerics", "jumps"]
    assert groups == sorted(groups, key=order.index)
    assert all(s.values.shape == (len(replay["t_ns"]), len(s.names)) for s in series)


# ---------------------------------------------------------------------------------------------
# Errors: each its own message; never a .part, never a clobbered input or previous output
# ---------------------------------------------------------------------------------------------
def _no_part(path: Path) -> None:
    assert not path.with_name(path.name + ".part").exists()
    assert [p.name for p in path.parent.iterdir() if p.name.endswith(".part")] == []


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: {"table": r["table"].iloc[:-1]}, "table has"),
        (lambda r: {"q": r["q"][:-1]}, "q has shape"),
        (lambda r: {"q": r["q"][:, :-1]}, "q has shape"),
        (lambda r: {"t_ns": r["t_ns"].astype(float)}, "integer nanoseconds"),
        (lambda r: {"t_ns": r["t_ns"][::-1].copy()}, "strictly increasing"),
        (lambda r: {"truth_forces": r["truth_forces"][:, :-1]}, "truth_forces has shape"),
        (lambda r: {"truth_forces": None}, "give both or neither"),
        (lambda r: {"table": r["table"].assign(rank_J="twelve")}, "'rank_J' is not numeric"),
        (lambda r: {"events": [(0.5, "push_start", {})]}, "integer ns"),
    ],
)
def test_bad_inputs_raise_input_error(tmp_path: Path, replay: dict[str, Any], change: Any, message: str) -> None:
    """Mismatched lengths and shapes, float or unordered stamps, half the truth, a text column or a float event
    stamp: InputError with its own message, and neither the .rrd nor a .part is written."""
    out = tmp_path / "bad.rrd"
    with pytest.raises(InputError, match=message):
        _write(out, replay, **change(replay))
    assert not out.exists()
    _no_part(out)


def test_mcap_output_path_is_refused_and_the_log_untouched(log_path: Path, replay: dict[str, Any]) -> None:
    """Asking to write to the input log (a .mcap) raises InputError and leaves the log byte for byte as it was."""
    before = log_path.read_bytes()
    with pytest.raises(InputError, match=r"\.mcap is the log format"):
        _write(log_path, replay)
    assert log_path.read_bytes() == before
    _no_part(log_path)


def test_non_rrd_suffix_is_refused(tmp_path: Path, replay: dict[str, Any]) -> None:
    """The output must be a .rrd (what the viewer opens): another suffix is an InputError."""
    with pytest.raises(InputError, match=r"must be a \.rrd file"):
        _write(tmp_path / "replay.txt", replay)


def test_rerun_error_mid_write_is_wrapped_and_leaves_no_part(
    tmp_path: Path, replay: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """An exception inside Rerun after the .part was opened becomes an InputError chained to it (``from err``);
    the .part is removed and a previous file at the output path is left intact."""
    out = tmp_path / "replay.rrd"
    out.write_bytes(b"previous")

    def broken(*args: Any, **kwargs: Any) -> None:
        raise ValueError("simulated Rerun failure")

    monkeypatch.setattr(sink.rr.Scalars, "columns", broken)
    with pytest.raises(InputError, match="simulated Rerun failure") as info:
        _write(out, replay)
    assert isinstance(info.value.__cause__, ValueError)
    assert out.read_bytes() == b"previous"
    _no_part(out)


def test_urdf_rerun_cannot_load_is_a_model_error(
    tmp_path: Path, replay: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A URDF Rerun's parser rejects (its RuntimeError) is a ModelError chained to it, with no .part left."""

    def broken(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("Failed to load URDF file: simulated")

    monkeypatch.setattr(sink.rr.urdf.UrdfTree, "from_file_path", broken)
    out = tmp_path / "replay.rrd"
    with pytest.raises(ModelError, match="simulated") as info:
        _write(out, replay)
    assert isinstance(info.value, FbidError) and isinstance(info.value.__cause__, RuntimeError)
    assert not out.exists()
    _no_part(out)


def test_rerun_disabled_by_environment_is_an_error(
    tmp_path: Path, replay: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With Rerun switched off (RERUN=off) nothing would be written: FbidError instead of a silent no-op."""
    monkeypatch.setenv("RERUN", "off")
    out = tmp_path / "replay.rrd"
    with pytest.raises(FbidError, match="disabled"):
        _write(out, replay)
    assert not out.exists()
    _no_part(out)


def test_existing_output_is_replaced_when_complete(tmp_path: Path, replay: dict[str, Any]) -> None:
    """An existing file at the output path is replaced by the complete recording (the caller decides on --force)."""
    out = tmp_path / "replay.rrd"
    out.write_bytes(b"previous")
    _write(out, replay, events=[(int(replay["t_ns"][0]), "push_start", {"force_N": [0, 40, 0]})])
    assert rr.chunk.RrdReader(out).recordings()
    df = _frame(rr.chunk.RrdReader(out).stream().collect(), "/events")
    assert df["/events:TextLog:text"].iloc[0][0] == 'push_start {"force_N": [0, 40, 0]}'
    _no_part(out)


def test_public_names_exist_and_timeline_is_documented() -> None:
    """Every name in pipeline.viz.rerun.__all__ exists, and the module docstring states the timeline name."""
    assert all(hasattr(sink, name) for name in sink.__all__)
    assert sink.__doc__ is not None and f'``"{TIMELINE}"``' in sink.__doc__


def test_batchwise_writer_equals_one_shot(tmp_path: Path, replay: dict[str, Any]) -> None:
    """RrdWriter fed in three batches gives the same series values and timestamps as write_rrd at once."""
    from pipeline.viz.rerun import RrdWriter

    one, many = _write(tmp_path / "one.rrd", replay), tmp_path / "many.rrd"
    t_ns, q, table = replay["t_ns"], replay["q"], replay["table"]
    with RrdWriter(many, replay["header"]) as w:
        for idx in np.array_split(np.arange(len(t_ns)), 3):
            w.add(t_ns[idx], q[idx], table.iloc[idx].reset_index(drop=True),
                  replay["truth_positions"][idx], replay["truth_forces"][idx])
        w.close(replay["events"])
    joint = replay["header"].joint_names[3]
    for entity in (f"/torques/{joint}", "/contacts/truth", f"/joint_transforms/{joint}"):
        a = _frame(rr.chunk.RrdReader(one).stream().collect(), entity)
        b = _frame(rr.chunk.RrdReader(many).stream().collect(), entity)
        assert len(a) == len(b) > 0
        np.testing.assert_array_equal(_t_ns(a), _t_ns(b))
        compared = 0
        for col in a.columns:
            if col == TIMELINE:
                continue
            try:
                fa, fb = _flat_numbers(a[col]), _flat_numbers(b[col])
            except (TypeError, ValueError):
                continue  # not numeric (frame names)
            np.testing.assert_array_equal(fa, fb)
            compared += 1
        assert compared > 0, entity


def _flat_numbers(cells: pd.Series) -> np.ndarray:
    out = []
    for x in cells:
        arr = np.asarray(x)
        if arr.dtype == object:
            arr = np.stack([np.asarray(e, dtype=np.float64) for e in arr])
        out.append(arr.astype(np.float64).ravel())
    return np.concatenate(out)


def test_series_from_arrays_equal_series_from_the_table(log_path: Path) -> None:
    """The replay's Rerun sink takes arrays: its series of a replayed batch (series_from_result) are exactly those
    of that batch's table (series_from_table): the same entities, names, columns and bit-identical values."""
    from pipeline.replay import replay_frames
    from pipeline.viz.series import series_from_result

    batches = 0
    for out in replay_frames(open_log(log_path)):
        ours = series_from_result(out.ctx.log, out.batch, out.result)
        theirs = series_from_table(out.ctx.log, out.table)
        assert [(s.entity, s.names, s.columns, s.colors) for s in ours] == [
            (s.entity, s.names, s.columns, s.colors) for s in theirs]
        for a, b in zip(ours, theirs, strict=True):
            np.testing.assert_array_equal(a.values, b.values)
        batches += 1
    assert batches > 0
