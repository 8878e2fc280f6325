"""Write a replayed log as a Rerun recording (``.rrd``): robot, contact forces, time series, events, layout.

The only module of ``pipeline`` that imports ``rerun`` (rerun-sdk 0.41). :func:`write_rrd` takes arrays
and a per-frame table, never a log file, so it serves any source.

Timeline
    One *duration* timeline named :data:`TIMELINE` = ``"message_log_time"``: simulated time, integer ns
    from the log's ``t_ns``. It is the name and type ``rerun mcap convert --timeline-type duration``
    gives every channel of one of our logs (MCAP ``log_time`` = the stamp; the converter also writes
    ``message_publish_time`` and, for header-stamped messages, ``ros2_timestamp``, both the same instant).
    Converting the source log with ``--application-id`` / ``--recording-id`` equal to ours and running
    ``rerun rrd merge`` therefore gives one recording with one shared timeline.

Entity paths (``<robot>`` is the URDF ``<robot name>``)::

    /<robot>/visual_geometries/..., /<robot>/collision_geometries/...   static, Rerun's URDF importer
    /tf_static                      static URDF joint origins (parent link -> child link), same importer
    /joint_transforms/<joint>       Transform3D per frame: the joint's parent link -> child link at q_j
    /tf                             Transform3D per frame: "world" -> header.base_link (q[0:3], q[3:7]),
                                    the entity and frames the MCAP converter writes for the log's /tf
    /contacts/truth                 Arrows3D per frame at the ground-truth points, frame "world",
                                    length force_scale_m_per_N * f (default 1 mm per N)
    /events                         TextLog at each event's t_ns
    /torques/<joint>                Scalars, series tau_id (recomputed ID), tau_ff (logged), tau (applied)
    /forces/<foot>/<axis>           Scalars, one series per source in truth, pred, est, eq6
    /moments/<foot>/<axis>          Scalars, the same sources, at 6-D foot frames (feet whose contact is their frame)
    /force_error/<source>           Scalars
    /numerics/<name>                Scalars (rank_J, rank_A, cond_A, residual_eq15, underactuated, ...)
    /jumps/<name>                   Scalars (jump_Q_raw, jump_Q_canonical, jump_P, jump_tau_Nm, jump_lambda_N)
    /feasibility/margin_<check>_<unit>  Scalars, one series per checked source (unilateral N, cone N, cop m)
    /feasibility/tau_limit_ratio, /feasibility/v_limit_ratio   Scalars, worst |x| / limit over the joints
    /feasibility/violations         SeriesPoints (red markers at 1) where a check fails, one series per check

Every time series is sent in bulk with ``send_columns`` (one call per entity) and named by a static
``SeriesLines``. ``cond_A`` is +inf when A is singular: it is written as NaN (a gap in the plot; ``rank_A``
shows the drop). The default blueprint (3D view in the "world" frame, text log, tabs of time-series views)
is stored in the file. The file is written to ``<path>.part`` and renamed when complete.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from ..errors import FbidError, InputError, LogDamageWarning, ModelError
from ..io.files import part_path, publish
from ..io.schema import BASE_POSITION, BASE_QUATERNION_XYZW, WORLD_FRAME, EventKind, LogHeader
from ..io.source import FrameBatch, LogContext
from ..replay.result import FrameResult
from ..robot.urdf import strip_mesh_files
from .series import (
    FORCE_AXES,
    FORCE_SOURCES,
    JUMP_COLUMNS,
    NUMERIC_COLUMNS,
    TORQUE_SOURCES,
    Series,
    as_context,
    series_from_result,
    series_from_table,
)

__all__ = [
    "BASE_TRANSFORM_ENTITY",
    "DEFAULT_FORCE_SCALE_M_PER_N",
    "FORCE_AXES",
    "FORCE_SOURCES",
    "JUMP_COLUMNS",
    "NUMERIC_COLUMNS",
    "TIMELINE",
    "TORQUE_SOURCES",
    "RerunSink",
    "RrdWriter",
    "Series",
    "series_from_result",
    "series_from_table",
    "spawn_viewer",
    "write_rrd",
]

TIMELINE = "message_log_time"  # what `rerun mcap convert --timeline-type duration` names MCAP log_time
BASE_TRANSFORM_ENTITY = "/tf"
JOINT_TRANSFORMS = "/joint_transforms"
CONTACT_ARROWS_ENTITY = "/contacts/truth"
EVENTS_ENTITY = "/events"
DEFAULT_FORCE_SCALE_M_PER_N = 1e-3  # arrow length: 1 mm per N

_EVENT_LEVELS = {
    EventKind.FALL.value: "ERROR",
    EventKind.SLIP.value: "WARN",
    EventKind.STUMBLE.value: "WARN",
}


# ---------------------------------------------------------------------------------------------
# Input checks
# ---------------------------------------------------------------------------------------------
def urdf_without_files(urdf_xml: str) -> tuple[str, list[str]]:
    """The URDF with every element that names a file removed (``<visual>``/``<collision>`` with a ``<mesh>``,
    ``<texture>``), and the file names removed (:func:`pipeline.robot.urdf.strip_mesh_files`).

    A log's URDF is untrusted: Rerun's URDF loader reads mesh files by their path (absolute, ``../``,
    ``package://``), which would let a log make the replay read any file and copy it into the recording.
    Boxes, cylinders and spheres (all the bundled robots use) are kept.
    """
    return strip_mesh_files(urdf_xml)


def _output_path(path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    if out.suffix.lower() == ".mcap":
        raise InputError(
            f"refusing to write a Rerun recording to {str(out)!r}: .mcap is the log format; use a .rrd path"
        )
    if out.suffix != ".rrd":
        raise InputError(f"the output of write_rrd must be a .rrd file, got {str(out)!r}")
    if not out.parent.is_dir():
        raise InputError(f"output directory {str(out.parent)!r} does not exist")
    return out


def _times(t_ns: Any) -> np.ndarray:
    t = np.asarray(t_ns)
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"t_ns must be a non-empty 1-D array of integer ns, got shape {t.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"t_ns must hold integer nanoseconds, got dtype {t.dtype}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise InputError(f"t_ns must be strictly increasing; t_ns[{i}]={t[i]} >= t_ns[{i + 1}]={t[i + 1]}")
    return t.astype(np.int64)


def _array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a numeric array of shape {shape}: {err}") from err
    if a.shape != shape:
        raise InputError(f"{name} has shape {a.shape}, expected {shape}")
    return a


def _events(events: Iterable[Any]) -> tuple[np.ndarray, list[str], list[str]]:
    """(t_ns, text, level) of events given as (t_ns, kind, detail) tuples or objects with those attributes."""
    stamps: list[int] = []
    texts: list[str] = []
    levels: list[str] = []
    for i, ev in enumerate(events):
        if all(hasattr(ev, a) for a in ("t_ns", "kind", "detail")):
            t, kind, detail = ev.t_ns, ev.kind, ev.detail
        else:
            try:
                t, kind, detail = ev
            except (TypeError, ValueError) as err:
                raise InputError(
                    f"event {i} must be (t_ns, kind, detail) or have those attributes, got {ev!r}"
                ) from err
        if isinstance(t, bool) or not isinstance(t, int | np.integer):
            raise InputError(f"event {i} ({kind!r}): t_ns must be an integer ns, got {t!r}")
        kind = str(kind)
        text = kind
        if detail:
            detail_text = json.dumps(dict(detail), default=str) if isinstance(detail, Mapping) else str(detail)
            text = f"{kind} {detail_text}"
        stamps.append(int(t))
        texts.append(text)
        levels.append(_EVENT_LEVELS.get(kind, "INFO"))
    return np.asarray(stamps, dtype=np.int64), texts, levels


# ---------------------------------------------------------------------------------------------
# Rerun part
# ---------------------------------------------------------------------------------------------
@contextmanager
def _rerun(what: str, error: type[FbidError] = InputError) -> Iterator[None]:
    """Re-raise what Rerun raises (ValueError, TypeError, RuntimeError, OSError) as one of ours."""
    try:
        yield
    except FbidError:
        raise
    except (ValueError, TypeError, RuntimeError, OSError) as err:
        raise error(f"rerun could not {what}: {err}") from err


def _time_index(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    # timedelta64[ns] keeps integer ns: plain ints would be read as seconds.
    return [rr.TimeColumn(TIMELINE, duration=t_ns.astype("timedelta64[ns]"))]


def _blueprint(robot: str, series: Sequence[Series], arrows: bool) -> rrb.Blueprint:
    spatial_contents = [f"+ /{robot}/**", f"+ {BASE_TRANSFORM_ENTITY}", f"+ {JOINT_TRANSFORMS}/**", "+ /tf_static"]
    if arrows:
        spatial_contents.append(f"+ {CONTACT_ARROWS_ENTITY}")
    left = rrb.Vertical(
        rrb.Spatial3DView(
            name="robot",
            origin="/",
            contents=spatial_contents,
            spatial_information=rrb.SpatialInformation(
                target_frame=WORLD_FRAME, axes=rr.components.ViewCoordinates.FLU
            ),
            overrides={f"/{robot}/collision_geometries": rrb.EntityBehavior(visible=False)},
        ),
        rrb.TextLogView(name="events", origin=EVENTS_ENTITY),
        row_shares=[3, 1],
    )
    tabs: list[rrb.Container | rrb.View] = []
    for group, title in (
        ("torques", "torques (N m)"),
        ("forces", "contact forces (N)"),
        ("moments", "contact moments at the foot frames (N m)"),
        ("numerics", "numerics"),
        ("jumps", "jumps"),
        ("feasibility", "feasibility"),
    ):
        views = [
            rrb.TimeSeriesView(name=s.entity.removeprefix(f"/{group}/"), origin=s.entity)
            for s in series
            if s.entity.startswith(f"/{group}/")
        ]
        if views:
            tabs.append(rrb.Grid(*views, name=title))
    if any(s.entity.startswith("/force_error/") for s in series):
        tabs.append(rrb.TimeSeriesView(name="force error (N)", origin="/force_error"))
    if not tabs:
        return rrb.Blueprint(left, collapse_panels=False)
    return rrb.Blueprint(rrb.Horizontal(left, rrb.Tabs(*tabs), column_shares=[2, 3]), collapse_panels=False)


def _send_static(rec: rr.RecordingStream, tree: rr.urdf.UrdfTree, header: LogContext, series: Sequence[Series],
                 arrows: bool) -> None:
    with _rerun("send the recording name"):
        rec.send_recording_name(f"{header.scenario} / {header.controller} (seed {header.seed})")
    with _rerun("log the URDF", ModelError):
        tree.log_urdf_to_recording(rec)
    for joint in header.joint_names:
        if tree.get_joint_by_name(joint) is None:
            raise ModelError(f"Rerun's URDF parser has no joint {joint!r}; it has {[j.name for j in tree.joints()]}")
    if arrows:
        with _rerun(f"send {CONTACT_ARROWS_ENTITY}"):
            rec.log(CONTACT_ARROWS_ENTITY, rr.CoordinateFrame(WORLD_FRAME), static=True, strict=True)
    for s in series:
        with _rerun(f"send {s.entity}"):
            style = rr.SeriesPoints if s.points else rr.SeriesLines
            if s.colors is None:
                lines = style(names=list(s.names))
            else:
                lines = style(names=list(s.names), colors=list(s.colors))
            rec.log(s.entity, lines, static=True, strict=True)


def _send_frames(
    rec: rr.RecordingStream,
    tree: rr.urdf.UrdfTree,
    header: LogContext,
    t_ns: np.ndarray,
    q: np.ndarray,
    series: Sequence[Series],
    arrows: tuple[np.ndarray, np.ndarray] | None,
) -> None:
    """One batch of frames: joint and base transforms, contact arrows, every series (send_columns)."""
    index = _time_index(t_ns)
    frames = len(t_ns)
    for i, joint in enumerate(header.joint_names):
        urdf_joint = tree.get_joint_by_name(joint)
        assert urdf_joint is not None  # checked by _send_static
        entity = f"{JOINT_TRANSFORMS}/{joint}"
        with _rerun(f"send {entity}"):
            columns = urdf_joint.compute_transform_columns(q[:, 7 + i].tolist(), clamp=False)  # show q as logged
            rec.send_columns(entity, indexes=index, columns=columns, strict=True)
    with _rerun(f"send {BASE_TRANSFORM_ENTITY}"):
        rec.send_columns(
            BASE_TRANSFORM_ENTITY,
            indexes=index,
            columns=rr.Transform3D.columns(
                translation=q[:, BASE_POSITION],
                quaternion=q[:, BASE_QUATERNION_XYZW],  # x y z w, Rerun's order too
                parent_frame=[WORLD_FRAME] * frames,
                child_frame=[header.base_link] * frames,
            ),
            strict=True,
        )
    if arrows is not None:
        positions, vectors = arrows  # (F, P, 3) each
        points = positions.shape[1]
        with _rerun(f"send {CONTACT_ARROWS_ENTITY}"):
            rec.send_columns(
                CONTACT_ARROWS_ENTITY,
                indexes=index,
                columns=rr.Arrows3D.columns(origins=positions.reshape(-1, 3), vectors=vectors.reshape(-1, 3)).partition(
                    [points] * frames
                ),
                strict=True,
            )
    for s in series:
        with _rerun(f"send {s.entity}"):
            rec.send_columns(s.entity, indexes=index, columns=rr.Scalars.columns(scalars=s.values), strict=True)


class RrdWriter:
    """A Rerun recording written batch by batch (memory bounded by one batch, not by the log).

    ``add`` sends one batch of frames (the first batch also fixes the layout: which series exist);
    ``close(events)`` sends the events, finishes the file and renames ``<path>.part`` to ``path``;
    ``abort`` removes the ``.part``. Also a context manager (``abort`` on an exception).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        header: LogHeader | LogContext,
        *,
        application_id: str = "fbid",
        recording_id: str | None = None,
        force_scale_m_per_N: float = DEFAULT_FORCE_SCALE_M_PER_N,
    ) -> None:
        self.out = _output_path(path)
        header = as_context(header)
        if not isinstance(application_id, str) or not application_id:
            raise InputError(f"application_id must be a non-empty string, got {application_id!r}")
        if not (np.isfinite(force_scale_m_per_N) and force_scale_m_per_N > 0):
            raise InputError(f"force_scale_m_per_N must be finite and > 0, got {force_scale_m_per_N}")
        self.header = header
        self.application_id = application_id
        self.recording_id = recording_id
        self.force_scale = force_scale_m_per_N
        self.part = part_path(self.out)
        self._tmp = tempfile.TemporaryDirectory(prefix="fbid_rrd_")
        self._rec: rr.RecordingStream | None = None
        self._tree: rr.urdf.UrdfTree | None = None
        self._columns: tuple[str, ...] | None = None
        self._last_t: int | None = None
        self.frames = 0
        try:
            urdf_path = Path(self._tmp.name) / "robot.urdf"  # never a name from the log (it could hold ../)
            urdf_xml, removed = urdf_without_files(header.robot.urdf_xml)
            if removed:
                warnings.warn(f"robot {header.robot_name!r}: the URDF names {len(removed)} mesh or texture file(s) "
                              f"(first {removed[0]!r}); not read (a log cannot make fbid read files), the robot is "
                              "drawn without them", LogDamageWarning, stacklevel=2)
            urdf_path.write_text(urdf_xml, encoding="utf-8")
            with _rerun(f"load the URDF of robot {header.robot_name!r}", ModelError):
                self._tree = rr.urdf.UrdfTree.from_file_path(urdf_path)
        except BaseException:
            self._tmp.cleanup()
            raise

    def add(self, t_ns: Any, q: Any, table: pd.DataFrame, truth_positions: Any = None,
            truth_forces: Any = None) -> None:
        """One batch from a table (its columns: :func:`series_from_table`)."""
        if not isinstance(table, pd.DataFrame):
            raise InputError(f"table must be a pandas DataFrame, got {type(table).__name__}")
        if len(table) != len(np.asarray(t_ns).reshape(-1)):
            raise InputError(f"table has {len(table)} rows but t_ns has {len(np.asarray(t_ns).reshape(-1))} frames")
        self.add_series(t_ns, q, series_from_table(self.header, table), truth_positions, truth_forces)

    def add_series(self, t_ns: Any, q: Any, series: list[Series], truth_positions: Any = None,
                   truth_forces: Any = None) -> None:
        """One batch of frames: ``q (F, nq)``, the series (``values (F, k)`` each), the truth arrows."""
        header = self.header
        times = _times(t_ns)
        if self._last_t is not None and times[0] <= self._last_t:
            raise InputError(f"t_ns must keep increasing across batches: {times[0]} follows {self._last_t}")
        frames = len(times)
        q_arr = _array("q", q, (frames, header.nq))
        if not np.all(np.isfinite(q_arr)):
            bad = int(np.argmax(~np.all(np.isfinite(q_arr), axis=1)))
            raise InputError(f"q has non-finite values (first at frame {bad}, t_ns={times[bad]})")
        arrows: tuple[np.ndarray, np.ndarray] | None = None
        if (truth_positions is None) != (truth_forces is None):
            raise InputError("truth_positions and truth_forces go together: give both or neither")
        if truth_positions is not None:
            shape = (frames, header.n_truth_points, 3)
            positions = _array("truth_positions", truth_positions, shape)
            arrows = (positions, self.force_scale * _array("truth_forces", truth_forces, shape))
        columns = tuple(c for s in series for c in s.columns) + (("arrows",) if arrows is not None else ())
        assert self._tree is not None
        if self._rec is None:
            blueprint = _blueprint(self._tree.name, series, arrows is not None)
            with _rerun("create the recording"):
                rec = rr.RecordingStream(self.application_id, recording_id=self.recording_id, send_properties=False)
            if not rr.is_enabled(recording=rec):  # Rerun would silently drop everything and write no file
                raise FbidError("Rerun logging is disabled in this process (environment RERUN=off?); no .rrd written")
            self._rec = rec
            with _rerun(f"open {str(self.part)!r}"):
                rec.save(self.part, default_blueprint=blueprint)
            _send_static(rec, self._tree, header, series, arrows is not None)
            self._columns = columns
        elif columns != self._columns:
            raise InputError("every batch must have the same table columns (and truth arrays) as the first")
        _send_frames(self._rec, self._tree, header, times, q_arr, series, arrows)
        self._last_t = int(times[-1])
        self.frames += frames

    def close(self, events: Iterable[Any] = ()) -> Path:
        if self._rec is None:
            self.abort()
            raise InputError("no frames were given: nothing to write to a Rerun recording")
        try:
            ev_t, ev_text, ev_level = _events(events)
            if len(ev_t):
                order = np.argsort(ev_t, kind="stable")
                with _rerun(f"send {EVENTS_ENTITY}"):
                    self._rec.send_columns(
                        EVENTS_ENTITY,
                        indexes=_time_index(ev_t[order]),
                        columns=rr.TextLog.columns(text=[ev_text[i] for i in order],
                                                   level=[ev_level[i] for i in order]),
                        strict=True,
                    )
            with _rerun(f"write {str(self.part)!r}"):
                self._rec.flush()
            self._rec.disconnect()  # closes the file sink
            self._rec = None
            if not self.part.is_file():
                raise FbidError(f"Rerun wrote no file at {str(self.part)!r}")
            publish(self.part, self.out)
        except BaseException:
            self.abort()
            raise
        finally:
            self._tmp.cleanup()
        return self.out

    def abort(self) -> None:
        if self._rec is not None:
            self._rec.disconnect()
            self._rec = None
        self.part.unlink(missing_ok=True)
        self._tmp.cleanup()

    def __enter__(self) -> RrdWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self.abort()


class RerunSink:
    """The replay's Rerun recording (a :class:`pipeline.replay.sinks.Sink`): arrays in, ``.rrd`` out."""

    def __init__(self, ctx: Any, path: Path) -> None:
        self.log: LogContext = ctx.log
        self.writer = RrdWriter(path, self.log)

    def add(self, batch: FrameBatch, result: FrameResult) -> None:
        truth = batch.truth_position is not None and batch.truth_force is not None
        self.writer.add_series(batch.t_ns, batch.q, series_from_result(self.log, batch, result),
                               batch.truth_position if truth else None, batch.truth_force if truth else None)

    def close(self, end: Any, summary: Any) -> None:
        self.writer.close(end.all_events())

    def abort(self) -> None:
        self.writer.abort()


def write_rrd(
    path: str | os.PathLike[str],
    header: LogHeader | LogContext,
    t_ns: Any,
    q: Any,
    table: pd.DataFrame,
    events: Iterable[Any],
    *,
    truth_positions: Any = None,
    truth_forces: Any = None,
    spawn: bool = False,
    application_id: str = "fbid",
    recording_id: str | None = None,
    force_scale_m_per_N: float = DEFAULT_FORCE_SCALE_M_PER_N,
) -> None:
    """Write one replayed log as a Rerun recording at ``path`` (a ``.rrd``; see the module docstring).

    Shapes (F control frames, P = ``len(header.truth_point_names)``)::

        t_ns: (F,) int ns, strictly increasing     q: (F, 7 + n) = [xyz (world, m), quat x y z w, joints (rad)]
        table: F rows (columns: series_from_table)  truth_positions, truth_forces: (F, P, 3) world, m and N
        events: (t_ns, kind, detail) tuples or objects with those attributes

    All at once; :class:`RrdWriter` does the same batch by batch. ``recording_id`` (default: random) lets a
    ``rerun mcap convert --recording-id`` of the source log merge into the same recording. The data goes to
    ``<path>.part``, renamed to ``path`` once complete (an existing ``path`` is replaced: the caller decides
    about overwriting); on any error no ``.part`` remains. ``spawn`` opens a Rerun viewer on the finished
    file. Errors: :class:`InputError` (shapes, names, values, what Rerun rejects), :class:`ModelError` (a URDF
    Rerun cannot load).
    """
    events = list(events)
    _events(events)  # validate before writing anything
    with RrdWriter(path, header, application_id=application_id, recording_id=recording_id,
                   force_scale_m_per_N=force_scale_m_per_N) as writer:
        writer.add(t_ns, q, table, truth_positions, truth_forces)
        out = writer.close(events)
    if spawn:
        spawn_viewer(out)


def spawn_viewer(path: Path) -> None:
    """Open the Rerun viewer bundled with rerun-sdk on a finished file, detached from this process."""
    try:
        subprocess.Popen(
            [sys.executable, "-m", "rerun_cli", str(path)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    except OSError as err:
        raise FbidError(f"could not start the Rerun viewer on {str(path)!r} (the file is written): {err}") from err
