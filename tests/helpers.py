"""Helpers the tests share (importable as ``helpers``: pytest puts ``tests/`` on the path): a log-header builder,
seeded random robot states consistent with a stance, and Rerun's gRPC receiver (``rerun --port P --save FILE``) with
a reader of what it saved, for the live-streaming tests. Fixtures live in ``conftest.py``."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin

import sims.robots
from pipeline import LogHeader, RobotModel, RobotSpec

DT_NS = 2_000_000  # 500 Hz control


#: every stance the paper uses: robot, feet, contact mode (biped single and double support, as 6-D foot frames and
#: as sole-corner points; the quadruped with 2, 3 and 4 feet)
STANCES = {
    "biped_single_6d": ("biped", ["l_foot"], "6d"),
    "biped_single_points": ("biped", ["l_foot"], "point"),
    "biped_double_6d": ("biped", ["l_foot", "r_foot"], "6d"),
    "biped_double_points": ("biped", ["l_foot", "r_foot"], "point"),
    "quadruped_2_feet": ("quadruped", ["fl_foot", "hr_foot"], "point"),
    "quadruped_3_feet": ("quadruped", ["fl_foot", "fr_foot", "hl_foot"], "point"),
    "quadruped_4_feet": ("quadruped", ["fl_foot", "fr_foot", "hl_foot", "hr_foot"], "point"),
}


def log_header(spec: RobotSpec | None = None, *, contacts: Sequence[str] | None = None, truth: Sequence[str] = (),
               scenario: str = "synthetic", controller: str = "pdff", seed: int = 0, control_dt_ns: int = DT_NS,
               sim_dt_ns: int = DT_NS // 2, parameters: Mapping[str, Any] | None = None,
               joints: Sequence[str] | None = None) -> LogHeader:
    """A log header for ``spec`` (default the biped): its joints in model order, every contact point as the
    contact names unless ``contacts`` is given, ``truth`` as the ground-truth points."""
    spec = spec or sims.robots.load("biped")
    return LogHeader(
        robot_spec=spec,
        joint_names=tuple(spec.model().joint_names if joints is None else joints),
        contact_names=tuple(c.name for c in spec.contact_points) if contacts is None else tuple(contacts),
        truth_point_names=tuple(truth),
        scenario=scenario,
        controller=controller,
        seed=seed,
        control_dt_ns=control_dt_ns,
        sim_dt_ns=sim_dt_ns,
        parameters=dict(parameters or {}),
    )


def random_configuration(model: RobotModel, spec: RobotSpec, rng: np.random.Generator, spread: float = 0.3):
    """Nominal posture plus uniform joint noise, random base position and a tilted base."""
    q = model.neutral()
    q[:3] = rng.uniform(-0.5, 0.5, 3) + np.array([0.0, 0.0, spec.nominal_base_height_m])
    axis = rng.normal(size=3)
    rot = pin.exp3(axis / np.linalg.norm(axis) * rng.uniform(0, 0.5))
    q[3:7] = pin.Quaternion(rot).coeffs()  # x, y, z, w
    q[7:] = model.joint_vector(spec.nominal_q) + rng.uniform(-spread, spread, model.n_joints)
    return q


def random_state(model: RobotModel, spec: RobotSpec, names: Sequence[str], rng: np.random.Generator):
    """(q, v) with v in the null space of J_C (the contacts are not moving)."""
    q = random_configuration(model, spec, rng)
    J = model.contact_jacobian(q, names)
    v = rng.normal(size=model.nv)
    if J.shape[0]:
        v = v - np.linalg.pinv(J, rcond=1e-10) @ (J @ v)
    return q, v


def achievable_qdd(model: RobotModel, q, v, names, rng, tau_scale: float = 20.0):
    """A qdd consistent with the contacts and achievable: constrained forward dynamics of a random torque."""
    from references import kkt_forward

    fd = model.frame_dynamics(q, v, names)
    tau0 = rng.normal(scale=tau_scale, size=model.n_joints)
    qdd, _, _ = kkt_forward(fd.M, fd.h, fd.J_c, fd.Jdot_v, tau0)
    return fd, qdd, tau0


class ArraySource:
    """A :class:`pipeline.io.source.FrameSource` over frames held in memory (one :class:`FrameBatch`), for
    replays of constructed motions. ``truth`` true: the batch's ``truth_*`` are the ground truth."""

    def __init__(self, spec: RobotSpec, frames, contact_names: Sequence[str], *, truth_points: Sequence[str] = (),
                 friction: float | None = 1.0, has_feedforward: bool = True) -> None:
        from pipeline.io.source import LogContext

        model = spec.model()
        self.context = LogContext(source="constructed", robot=spec, joint_names=model.joint_names,
                                  contact_names=tuple(contact_names), truth_point_names=tuple(truth_points),
                                  control_dt_ns=DT_NS, has_feedforward=has_feedforward,
                                  friction_coefficient=friction)
        self.frames = frames
        self.damage: list[str] = []
        self.has_truth = bool(truth_points)

    @property
    def frame_count(self) -> int:
        return self.frames.n_frames

    def batches(self, batch_frames: int):
        from pipeline.replay.window import slice_batch

        for start in range(0, self.frames.n_frames, batch_frames):
            yield slice_batch(self.frames, slice(start, start + batch_frames))

    def events(self) -> list:
        return []

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def constant_frames(q: np.ndarray, tau: np.ndarray, n_contacts: int, frames: int = 60, *, v=None, tau_ff=None):
    """``frames`` control frames at 500 Hz holding ``q`` still (``v = 0``, ``qdd_des = 0``) under ``tau``."""
    from pipeline.io.source import FrameBatch

    nv = q.size - 1
    return FrameBatch(
        t_ns=np.arange(frames, dtype=np.int64) * DT_NS,
        q=np.tile(q, (frames, 1)),
        v=np.zeros((frames, nv)) if v is None else np.tile(v, (frames, 1)),
        tau=np.tile(tau, (frames, 1)),
        qdd_des=np.zeros((frames, nv)),
        tau_ff=np.tile(tau if tau_ff is None else tau_ff, (frames, 1)),
        contact_active=np.ones((frames, n_contacts), dtype=bool),
    )
# ---------------------------------------------------------------------------------------------
# A Rerun receiver (live streaming tests)
# ---------------------------------------------------------------------------------------------
def _rerun_binary() -> str:
    from pipeline.viz.live import bundled_viewer

    return bundled_viewer()


RERUN = _rerun_binary()  # the binary itself (not the Python wrapper, whose child a signal would not reach)
START_TIMEOUT_S = 30.0  # a Rerun process listening (the machine may be busy)


def default_sigint() -> None:
    """In a child before exec: SIGINT back to its default (a test runner in the background has it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_listening(port: int, proc: subprocess.Popen[bytes] | None = None) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        assert proc is None or proc.poll() is None, "the process exited before listening"
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on port {port}")


def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT) -> None:
    """``sig`` (SIGINT: a receiver finishes its file), then wait; killed if it does not end."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextlib.contextmanager
def receiver(path: Path, *args: str) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """``rerun [args] --save path``: Rerun's gRPC receiver writing what arrives to ``path``; its URL."""
    port = free_port()
    proc = subprocess.Popen([RERUN, "--port", str(port), *args, "--save", str(path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, preexec_fn=default_sigint)
    try:
        wait_listening(port, proc)
        yield f"rerun+http://127.0.0.1:{port}/proxy", proc
    finally:
        stop(proc)


def wait_received(path: Path, complete: Callable[[dict[tuple[str, bool], pd.DataFrame]], bool]) -> None:
    """Before the receiver is stopped: wait until what it wrote to ``path`` satisfies ``complete`` (its
    :func:`entity_rows`). The sender's flush returns when the data left it; the receiver writes what it gets as it
    gets it, and on a busy machine it lags (a stop sent at once cut the recording short). A condition, not a time:
    at most START_TIMEOUT_S, after which the test's own assertions report what is missing."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            if path.exists() and complete(entity_rows(path)):
                return
        except Exception:  # a file the receiver is still writing may end mid-message
            pass
        time.sleep(0.1)


def same_row_counts(expected: Path) -> Callable[[dict[tuple[str, bool], pd.DataFrame]], bool]:
    """A :func:`wait_received` condition: every entity of the recording ``expected`` with as many rows."""
    want = {k: len(v) for k, v in entity_rows(expected).items() if k[0] != "/__properties"}
    return lambda rows: all(len(rows.get(k, ())) >= n for k, n in want.items())


def entity_rows(path: Path) -> dict[tuple[str, bool], pd.DataFrame]:
    """Every row of every entity of the recording (static and temporal apart), in time order, without row ids."""
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a received stream has no footer (a legacy-format warning)
        chunks = rr.chunk.RrdReader(path).stream().to_chunks()
    parts: dict[tuple[str, bool], list[pd.DataFrame]] = {}
    for c in chunks:
        parts.setdefault((c.entity_path, c.is_static), []).append(c.to_record_batch().to_pandas())
    out = {}
    for key, frames in parts.items():
        df = pd.concat(frames, ignore_index=True)
        sort = [c for c in ("message_log_time",) if c in df]
        df = df.sort_values(sort, kind="stable") if sort else df
        out[key] = df.drop(columns=["rerun.controls.RowId"]).reset_index(drop=True)
    return out
