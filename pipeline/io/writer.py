"""Writing a log: :class:`LogWriter` on the ``mcap`` library's writer, with the fixed-layout CDR codec.

Chunks are zstd-compressed and about ``chunk_size`` (512 KiB) uncompressed; the output is unbuffered
(:class:`_DirectOutput`), so each finished chunk reaches the OS at once and a run killed halfway leaves a
``.part`` file whose complete chunks are all readable. Metadata (record ``fbid``) and the URDF attachment come
first in the file, so a truncated file still has them.

The MCAP records are written by ``mcap.writer.Writer`` with its default options (chunked, zstd, every index,
repeated schemas and channels, statistics, summary offsets, CRCs). Measured (``make bench``'s log I/O line,
20k biped frames of 6 messages): 13.7k frames/s against 22.6k for the hand-written record writer it replaced,
i.e. about 29 us more per control frame, 4-7 % of a recording (a 2 ms control frame costs 0.4-0.7 ms of
simulation): below the 10 % that would justify keeping our own container code.
"""

from __future__ import annotations

import io
import json
import operator
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from ..errors import InputError, OutputError, OutputExistsError
from ..robot.tf import TransformTree
from ..robot.wrench import wrench_frames
from .cdr import NS_PER_S, Encoder, encode_event, encode_string_message, layouts
from .files import part_path
from .msgdefs import LATCHED_QOS
from .schema import (
    BASE_ANGULAR,
    BASE_LINEAR,
    CHANNELS,
    EVENT_LOG_LEVELS,
    LOG_INFO,
    METADATA_NAME,
    PROFILE,
    SCHEMA_VERSION,
    URDF_ATTACHMENT,
    URDF_MEDIA_TYPE,
    LogHeader,
    Topic,
)
from .standard import ChannelTable, StandardMessages, arrow_geometry

__all__ = ["DEFAULT_CHUNK_SIZE", "LogWriter"]

DEFAULT_CHUNK_SIZE = 512 * 1024  # bytes of uncompressed chunk data; a killed run loses at most one chunk
LIBRARY = f"fbid logio (log schema {SCHEMA_VERSION}); {LIBRARY_IDENTIFIER}"  # in every log's header: keep
_MAX_T_NS = (2**31) * NS_PER_S  # builtin_interfaces/Time.sec is int32
STANDARD_GRAVITY = 9.81  # m/s^2: a robot's weight, for the length of its force arrows


class _DirectOutput:
    """Unbuffered binary output: every write reaches the OS at once (finished chunks survive a kill).

    The mcap writer writes a whole chunk per call, so there are only a few calls per chunk. A failed
    write (disk full, I/O error) is an :class:`OutputError` naming the file and what it already holds.
    """

    def __init__(self, raw: io.FileIO, path: Path | None = None) -> None:
        self._raw = raw
        self._path = path
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data).cast("B")
        total = len(view)
        try:
            while view:
                written = self._raw.write(view)
                if written is None:  # pragma: no cover - blocking files never return None
                    raise OSError("non-blocking write")
                view = view[written:]
        except OSError as err:
            raise OutputError(
                f"{self._path}: cannot write the log: {err.strerror or err} (after {self._pos} bytes; the chunks "
                "completed before this point stay readable in that file)"
            ) from err
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        return None

    def close(self) -> None:
        self._raw.close()



def _time(t_ns: Any, what: str) -> int:
    try:
        t = operator.index(t_ns)
    except TypeError:
        raise InputError(f"{what}: t_ns must be an integer number of nanoseconds, got {t_ns!r}") from None
    if not 0 <= t < _MAX_T_NS:
        raise InputError(f"{what}: t_ns must be in [0, 2**31 s) for builtin_interfaces/Time, got {t}")
    return t


def _vector(what: str, name: str, x: npt.ArrayLike, n: int, meaning: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise InputError(f"{what}: {name} has shape {a.shape}; expected ({n},) ({meaning})")
    return a


def _flags(what: str, name: str, x: npt.ArrayLike, shape: tuple[int, ...], meaning: str) -> np.ndarray:
    a = np.asarray(x)
    if a.shape != shape:
        raise InputError(f"{what}: {name} has shape {a.shape}; expected {shape} ({meaning})")
    if a.dtype != np.bool_ and not np.all((a == 0) | (a == 1)):
        raise InputError(f"{what}: {name} must be booleans (0 or 1), got {a.tolist()}")
    return a



class LogWriter:
    """Write a log: ``with LogWriter(path, header) as w: w.write_frame(...)``.

    The file is written as ``path + ".part"`` and renamed to ``path`` by :meth:`close`. Leaving the
    ``with`` block by an exception also finalizes (summary written) and renames: the frames written
    before the error are valid data (a log closed that way has no ``end`` event unless the recorder
    wrote one). A killed process leaves the ``.part`` file, readable up to its last complete chunk.
    An existing file at ``path`` is refused unless ``overwrite=True``, and so is a leftover ``.part``
    (the readable remains of an interrupted recording); with ``overwrite=True`` the leftover is removed
    and a new ``.part`` created (never written through an existing file or link). A file that cannot be
    created or written (missing or unwritable directory, full disk) is an :class:`OutputError`; after a
    failed write the ``.part`` stays, readable up to its last complete chunk.

    Deterministic: the same header and calls give a byte-identical file (no wall clock: the
    attachment's times are 0, every stamp is the caller's simulated ``t_ns``). Array sizes are
    checked on every write (:class:`InputError` naming the field); values are stored as given.
    Frame and truth stamps must increase strictly, event stamps must not decrease.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        header: LogHeader,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        overwrite: bool = False,
    ) -> None:
        if not isinstance(header, LogHeader):
            raise InputError(f"LogWriter: header must be a LogHeader, got {type(header).__name__}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1024:
            raise InputError(f"LogWriter: chunk_size must be an int >= 1024 bytes, got {chunk_size!r}")
        self.path = Path(path)
        self.part_path = part_path(self.path)
        self.header = header
        self._overwrite = overwrite
        self._check_target()
        if self.part_path.is_dir():
            raise InputError(f"{self.part_path}: is a directory, not a log file name")
        if os.path.lexists(self.part_path):
            if not overwrite:
                raise OutputExistsError(
                    f"{self.part_path}: an unfinished log exists (an interrupted recording? 'fbid replay' reads it "
                    "up to its last complete chunk); move it away, or pass overwrite=True (--force) to replace it"
                )
            try:
                self.part_path.unlink()
            except OSError as err:
                raise OutputError(f"{self.part_path}: cannot remove the unfinished log: {err.strerror or err}") from err
        try:
            raw = open(self.part_path, "xb", buffering=0)  # exclusive create; closed by close()
        except FileExistsError as err:
            raise OutputExistsError(f"{self.part_path}: created by someone else meanwhile; not overwritten") from err
        except OSError as err:
            raise OutputError(f"{self.part_path}: cannot create the log: {err.strerror or err}") from err
        self._out = _DirectOutput(raw, self.part_path)
        self._closed = False
        try:
            self._start(chunk_size)
        except BaseException:
            self._out.close()
            self.part_path.unlink(missing_ok=True)
            raise

    def _check_target(self) -> None:
        if self.path.is_dir():
            raise InputError(f"{self.path}: is a directory, not a log file name")
        if self.path.exists() and not self._overwrite:
            raise OutputExistsError(f"{self.path}: file exists; pass overwrite=True (--force) to replace it")

    def _start(self, chunk_size: int) -> None:
        h = self.header
        w = Writer(self._out, chunk_size=chunk_size, compression=CompressionType.ZSTD)  # type: ignore[arg-type]
        self._mcap = w
        w.start(profile=PROFILE, library=LIBRARY)
        w.add_metadata(METADATA_NAME, h.to_metadata())
        w.add_attachment(0, 0, URDF_ATTACHMENT, URDF_MEDIA_TYPE, h.robot_spec.urdf_xml.encode())
        self._channels = ChannelTable(w)
        for ch in CHANNELS:
            if ch.topic == Topic.CONTACT_TRUTH and h.n_truth_points == 0:
                continue
            self._channels.register(ch.topic, ch.message, {"offered_qos_profiles": LATCHED_QOS} if ch.latched else {})
        self._add = self._channels.add
        lay = layouts(h)
        self._enc = {topic: Encoder(lay[topic]) for topic in lay if topic in self._channels.ids}
        frames = wrench_frames(h.robot_spec)
        tree = TransformTree.from_urdf(h.robot_spec.urdf_xml, {c.name: (c.link, c.offset_m) for c in frames.values()})
        arrows = arrow_geometry(h.robot_spec.nominal_base_height_m, tree.mass_kg * STANDARD_GRAVITY)
        self._std = StandardMessages(self._channels.add_new, tree, list(frames), [c.name for c in frames.values()],
                                     arrows, log_name="fbid.sim")
        self._last_wrench: dict[str, int] = {}
        self._described = False
        self._last_frame = self._last_truth = self._last_event = -1
        self.frames_written = 0

    # ------------------------------------------------------------------ writing

    def _begin(self, t: int, what: str) -> None:
        if self._closed:
            raise InputError(f"{what}: the LogWriter for {self.path} is closed")
        if not self._described:
            self._described = True
            self._add(Topic.ROBOT_DESCRIPTION, t, encode_string_message(self.header.robot_spec.urdf_xml))
            self._std.tf_static(t)

    def write_frame(
        self,
        t_ns: int,
        q: npt.ArrayLike,
        v: npt.ArrayLike,
        qdd_des: npt.ArrayLike,
        q_des: npt.ArrayLike,
        v_des: npt.ArrayLike,
        tau_ff: npt.ArrayLike,
        tau_fb: npt.ArrayLike,
        tau: npt.ArrayLike,
        contact_active: npt.ArrayLike,
    ) -> None:
        """One control frame at simulated time ``t_ns``: /joint_states, /joint_states/desired, /tf (the base and every
        moving joint), /base/twist, /fbid/control.

        ``q (nq,)`` base xyz (world, m), quaternion xyzw, joints (rad); ``v (nv,)`` base linear, angular
        (base frame), joints; ``qdd_des (nv,)``; ``q_des, v_des, tau_ff, tau_fb, tau (n,)`` (N m for
        torques); ``contact_active (n_contacts,)`` booleans in the order of ``header.contact_names``.
        """
        what = "write_frame"
        t = _time(t_ns, what)
        if t <= self._last_frame:
            raise InputError(f"{what}: t_ns={t} is not after the previous frame's t_ns={self._last_frame}")
        h = self.header
        n, nq, nv = h.n_joints, h.nq, h.nv
        q = _vector(what, "q", q, nq, "nq = 7 + n joints")
        v = _vector(what, "v", v, nv, "nv = 6 + n joints")
        qdd_des = _vector(what, "qdd_des", qdd_des, nv, "nv")
        q_des = _vector(what, "q_des", q_des, n, "n joints")
        v_des = _vector(what, "v_des", v_des, n, "n joints")
        tau_ff = _vector(what, "tau_ff", tau_ff, n, "n joints")
        tau_fb = _vector(what, "tau_fb", tau_fb, n, "n joints")
        tau = _vector(what, "tau", tau, n, "n joints")
        active = _flags(what, "contact_active", contact_active, (h.n_contacts,), "one per header.contact_names")
        self._begin(t, what)
        self._last_frame = t
        sec, nsec = divmod(t, NS_PER_S)

        e = self._enc[Topic.JOINT_STATES]
        e.views["position"][:] = q[7:]
        e.views["velocity"][:] = v[6:]
        e.views["effort"][:] = tau
        self._add(Topic.JOINT_STATES, t, e.pack(sec, nsec))

        e = self._enc[Topic.JOINT_STATES_DESIRED]
        e.views["position"][:] = q_des
        e.views["velocity"][:] = v_des
        e.views["effort"][:] = tau_ff
        self._add(Topic.JOINT_STATES_DESIRED, t, e.pack(sec, nsec))

        self._std.tf(t, q)

        e = self._enc[Topic.BASE_TWIST]
        e.views["linear"][:] = v[BASE_LINEAR]
        e.views["angular"][:] = v[BASE_ANGULAR]
        self._add(Topic.BASE_TWIST, t, e.pack(sec, nsec))

        e = self._enc[Topic.CONTROL]
        views = e.views
        views["q"][:] = q
        views["v"][:] = v
        views["qdd_des"][:] = qdd_des
        views["q_des"][:] = q_des
        views["v_des"][:] = v_des
        views["tau_ff"][:] = tau_ff
        views["tau_fb"][:] = tau_fb
        views["tau"][:] = tau
        if h.n_contacts:
            views["contact_active"][:] = active
        self._add(Topic.CONTROL, t, e.pack(sec, nsec))
        self.frames_written += 1

    def write_truth(self, t_ns: int, force: npt.ArrayLike, position: npt.ArrayLike, in_contact: npt.ArrayLike) -> None:
        """Simulator ground truth at ``t_ns``: ``force (P, 3)`` on the robot (world, N), ``position (P, 3)``
        (world, m), ``in_contact (P,)``, in the order of ``header.truth_point_names``."""
        what = "write_truth"
        t = _time(t_ns, what)
        p = self.header.n_truth_points
        if p == 0:
            raise InputError(f"{what}: the log header has no truth_point_names; this log has no ground truth channel")
        if t <= self._last_truth:
            raise InputError(f"{what}: t_ns={t} is not after the previous truth t_ns={self._last_truth}")
        f = np.asarray(force, dtype=np.float64)
        if f.shape != (p, 3):
            raise InputError(f"{what}: force has shape {f.shape}; expected ({p}, 3) (one row per truth point)")
        x = np.asarray(position, dtype=np.float64)
        if x.shape != (p, 3):
            raise InputError(f"{what}: position has shape {x.shape}; expected ({p}, 3) (one row per truth point)")
        touching = _flags(what, "in_contact", in_contact, (p,), "one per header.truth_point_names")
        self._begin(t, what)
        self._last_truth = t
        e = self._enc[Topic.CONTACT_TRUTH]
        e.views["force"][:] = f.reshape(-1)
        e.views["position"][:] = x.reshape(-1)
        e.views["in_contact"][:] = touching
        self._add(Topic.CONTACT_TRUTH, t, e.pack(*divmod(t, NS_PER_S)))

    def write_event(self, t_ns: int, kind: str, detail: Mapping[str, Any] | None = None) -> None:
        """An event at ``t_ns``: ``kind`` (see :class:`~pipeline.io.schema.EventKind`; free-form allowed) and a JSON
        object ``detail``."""
        what = "write_event"
        t = _time(t_ns, what)
        if not isinstance(kind, str) or not kind:
            raise InputError(f"{what}: kind must be a non-empty string, got {kind!r}")
        if t < self._last_event:
            raise InputError(f"{what}: t_ns={t} is before the previous event's t_ns={self._last_event}")
        detail = {} if detail is None else detail
        if not isinstance(detail, Mapping):
            raise InputError(f"{what}: detail must be a mapping (a JSON object), got {type(detail).__name__}")
        try:
            text = json.dumps(dict(detail), allow_nan=False)
        except (TypeError, ValueError) as err:
            raise InputError(f"{what}: detail must be JSON-serializable with finite numbers: {err}") from err
        self._begin(t, what)
        self._last_event = t
        self._add(Topic.EVENTS, t, encode_event(t, kind, text))
        self._std.log(t, EVENT_LOG_LEVELS.get(kind, LOG_INFO), f"{kind} {text}")

    def write_wrenches(self, t_ns: int, source: str, wrench: npt.ArrayLike) -> None:
        """The wrench on each foot at ``t_ns`` by force source ``source`` (``truth``, ``pred``, ...): ``wrench
        (n_feet, 6)`` = force (N), moment about the frame origin (N m), both in the foot's wrench frame
        (:func:`pipeline.robot.wrench.wrench_frames`; :class:`pipeline.robot.wrench.FootWrenches` computes them),
        feet in the robot spec's order. Topics :func:`~.schema.wrench_topic` and :func:`~.schema.wrench_markers_topic`;
        stamps strictly increasing per source."""
        what = f"write_wrenches({source!r})"
        t = _time(t_ns, what)
        if not isinstance(source, str) or not source:
            raise InputError(f"write_wrenches: source must be a non-empty string, got {source!r}")
        if t <= self._last_wrench.get(source, -1):
            raise InputError(f"{what}: t_ns={t} is not after the previous one, t_ns={self._last_wrench[source]}")
        n_feet = len(self._std.feet)
        w = np.asarray(wrench, dtype=np.float64)
        if w.shape != (n_feet, 6):
            raise InputError(f"{what}: wrench has shape {w.shape}; expected ({n_feet}, 6) (feet "
                             f"{list(self._std.feet)})")
        self._begin(t, what)
        self._last_wrench[source] = t
        self._std.wrenches(t, source, w)

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Write the summary, close, and rename ``.part`` to the final name. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._out.close()
        self._check_target()
        try:
            os.replace(self.part_path, self.path)
        except OSError as err:
            raise OutputError(
                f"{self.part_path}: cannot rename the finished log to {self.path.name}: {err.strerror or err} (the "
                "log is complete under its .part name)"
            ) from err

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc is None:
            self.close()
            return
        try:
            self.close()
        except Exception as err:  # keep the original error; say what happened to the file
            exc.add_note(f"LogWriter could not finalize {self.part_path}: {err}")


