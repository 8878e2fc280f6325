"""``make bench``: speed ratios measured in one run (never asserted in unit tests).

1. :func:`pipeline.inverse_dynamics` on the biped (double support, 8 point contacts, 24 x 22 ``J_C`` of
   rank 12), batched over frames vs a Python loop of single-frame calls, and the Pinocchio model
   evaluation that precedes it;
2. replay end to end on a log (default ``logs/biped_stepping_pdff.mcap``): frames/s of
   :func:`pipeline.replay.replay_frames` (all checks), without the jump checks, and of a straightforward
   per-frame loop (per-message CDR decode with ``mcap_ros2``, per-frame Pinocchio calls from Python, per-frame numpy
   QR eq 15 and eq 17 only);
3. peak memory (max RSS of a fresh process) replaying a 1-minute and a 10-minute log made by tiling
   that log's frames: it must not grow with the log length; and ``fbid batch`` on copies of the log with 2
   workers vs 1 (:func:`benchmark_workers`);
4. the per-frame time of each contact-force estimator inside the replay (:func:`benchmark_estimators`), and of
   each named step of the replay (:func:`benchmark_steps`);
5. log I/O: writing and reading a synthetic biped-sized log (:func:`benchmark_logio`), and gathering one
   channel's payloads from a decompressed chunk by scanning record heads vs the ``mcap`` library's
   ``breakup_chunk`` (:func:`benchmark_gather`): the measured reasons behind the hand-written parts of
   :mod:`pipeline.io`;
6. threads (:func:`benchmark_threads`): the same work in two threads vs twice in turn, for the Pinocchio pass a
   frame needs, numpy's batched LAPACK and a compiled kernel: whether a thread per core could share one replay's work;
7. the compiled kernels (:func:`benchmark_kernels`) against the numpy code they replaced, and the compiled model
   passes (:mod:`pipeline.robot.passes`) against the per-frame Python calls of pin's bindings they replaced.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .dynamics import DEFAULT_RANK_RTOL, inverse_dynamics, kernels
from .dynamics.grouped import _pivot_columns
from .errors import LogFormatError
from .io.cdr import NS_PER_S
from .io.reader import open_log
from .io.schema import LogHeader
from .io.writer import LogWriter
from .robot.passes import ModelPasses, frame_terms, reference_coriolis, reference_frame_terms, reference_terms
from .robot.spec import RobotSpec

ROBOT_JSON = Path(__file__).resolve().parent.parent / "sims" / "robots" / "biped.json"


def _best_of(fn: Callable[[], object], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def _double_support_states(spec: RobotSpec, frames: int, seed: int) -> tuple[Any, list[str], np.ndarray, np.ndarray,
                                                                         np.random.Generator]:
    """The biped on its 8 sole points: ``(model, contact names, q (F, nq), v (F, nv), rng)``, joints spread about
    the nominal pose."""
    model = spec.model()
    names = spec.stance_contacts(list(spec.feet), "point")
    rng = np.random.default_rng(seed)
    q = np.tile(model.neutral(), (frames, 1))
    q[:, 2] = spec.nominal_base_height_m
    q[:, 7:] = model.joint_vector(spec.nominal_q) + rng.uniform(-0.2, 0.2, (frames, model.n_joints))
    v = rng.normal(size=(frames, model.nv))
    return model, names, q, v, rng


def benchmark_inverse_dynamics(spec: RobotSpec, frames: int = 2000, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Frames/s of eq 15-17: batched, per-frame loop, and Pinocchio model evaluation."""
    model, names, q, v, rng = _double_support_states(spec, frames, seed)
    fd = model.batch_dynamics(q, v, names)
    qdd = rng.normal(size=(frames, model.nv))

    t_model = _best_of(lambda: model.batch_dynamics(q, v, names), repeats)
    t_batch = _best_of(lambda: inverse_dynamics(fd.M, fd.h, fd.J_c, qdd), repeats)

    def loop() -> None:
        for i in range(frames):
            inverse_dynamics(fd.M[i], fd.h[i], fd.J_c[i], qdd[i])

    t_loop = _best_of(loop, repeats)
    batched = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd).tau
    single = np.array([inverse_dynamics(fd.M[i], fd.h[i], fd.J_c[i], qdd[i]).tau for i in range(frames)])
    return {
        "robot": spec.name,
        "frames": frames,
        "contact_rows": int(fd.J_c.shape[1]),
        "id_batched_fps": frames / t_batch,
        "id_loop_fps": frames / t_loop,
        "id_speedup": t_loop / t_batch,
        "id_batched_us_per_frame": 1e6 * t_batch / frames,
        "id_loop_us_per_frame": 1e6 * t_loop / frames,
        "model_eval_fps": frames / t_model,
        "max_abs_diff_batched_vs_loop_Nm": float(np.max(np.abs(batched - single))),
    }


def benchmark_kernels(spec: RobotSpec, frames: int = 2000, repeats: int = 3,
                      seed: int = 0) -> dict[str, dict[str, float]]:
    """Each compiled kernel (:mod:`pipeline.dynamics.kernels`) against the numpy code it replaced, us per frame (best of
    ``repeats``), on the biped's double-support ``J_C`` (24 x 22, rank 12): a group's factorization and its projector
    over a batch (the replay), and one frame's pivoted QR against the SVD it replaced (the controller's calls)."""

    model, names, q, v, _ = _double_support_states(spec, frames, seed)
    J = model.batch_dynamics(q, v, names).J_c
    k = 12
    sel = _pivot_columns(J[0].T, k)
    N = np.ascontiguousarray(kernels.group_qr(J, sel)[0][:, :, k:])
    one = J[: min(frames, 500)]
    out: dict[str, dict[str, float]] = {}

    def pair(name: str, ours: Callable[[], object], ref: Callable[[], object], count: int) -> None:
        t_ours, t_ref = _best_of(ours, repeats), _best_of(ref, repeats)
        out[name] = {"kernel_us": 1e6 * t_ours / count, "numpy_us": 1e6 * t_ref / count, "ratio": t_ref / t_ours}

    pair("group factorization", lambda: kernels.group_qr(J, sel), lambda: kernels.reference_group_qr(J, sel), frames)
    pair("group projector", lambda: kernels.null_projector(N), lambda: kernels.reference_null_projector(N), frames)
    pair("one frame: pivoted QR / SVD", lambda: [kernels.contact_qr(one[i : i + 1], DEFAULT_RANK_RTOL)
                                                 for i in range(one.shape[0])],
         lambda: [np.linalg.svd(one[i]) for i in range(one.shape[0])], one.shape[0])
    # the compiled model passes (pipeline.robot.passes) against the Python calls of pin's bindings they replaced
    passes, pm = ModelPasses(model.model), model.model
    joints = sorted({int(pm.frames[pm.getFrameId(c)].parentJoint) for c in names})
    pair("model pass (computeAllTerms)", lambda: passes.terms(q, v, joints),
         lambda: reference_terms(pm, q, v, joints), frames)
    pair("Coriolis products", lambda: passes.coriolis(q, v), lambda: reference_coriolis(pm, q, v), frames)
    ids = np.array([pm.getFrameId(c) for c in names], dtype=np.int64)
    rows = np.array([model.contacts[c].rows for c in names], dtype=np.int64)
    m, data = int(rows.sum()), pm.createData()
    pair("one frame: frame_dynamics", lambda: [frame_terms(pm, data, q[i], v[i], ids, rows, m) for i in range(500)],
         lambda: [reference_frame_terms(pm, data, q[i], v[i], ids, rows, m) for i in range(500)], 500)
    return out


def _naive_replay(path: Path, max_frames: int) -> tuple[int, float]:
    """The straightforward loop: decode each message, evaluate the model, eq 15 + eq 17 by QR, per frame."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open_log(path) as log:
        header = log.header
    model = header.robot_spec.model()
    names = list(header.contact_names)
    data = model.model.createData()
    frame_ids = {c: model.model.getFrameId(c) for c in names}
    n = model.n_joints
    frames = 0
    t0 = time.perf_counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/fbid/control"]):
            q, v, qdd = np.array(msg.q), np.array(msg.v), np.array(msg.qdd_des)
            active = [c for c, a in zip(names, msg.contact_active, strict=True) if a]
            rows = np.array([model.contacts[c].rows for c in active], dtype=np.int64)
            # pin's own calls from Python (crba, nonLinearEffects, the kinematics, a frame Jacobian per contact)
            M, h, J, _ = reference_frame_terms(model.model, data, q, v, np.array([frame_ids[c] for c in active]),
                                               rows, int(rows.sum()))
            if J.shape[0]:
                _, sv, Vt = np.linalg.svd(J, full_matrices=False)  # rank-revealing reduction, then the paper's QR
                k = int(np.count_nonzero(sv > DEFAULT_RANK_RTOL * sv[0])) if sv[0] > 0 else 0
                Jr = sv[:k, None] * Vt[:k]
            else:
                k, Jr = 0, np.zeros((0, model.nv))
            Q, R = np.linalg.qr(Jr.T, mode="complete")
            Su = Q[:, k:].T
            b = M @ qdd + h
            tau = np.linalg.pinv(Su[:, 6:]) @ (Su @ b)  # eq 15
            r = b.copy()
            r[6:] -= tau
            if k:
                np.linalg.solve(R[:k, :k], Q[:, :k].T @ r)  # eq 17
            assert tau.shape == (n,)
            frames += 1
            if frames >= max_frames:
                break
    return frames, time.perf_counter() - t0


def benchmark_replay(path: Path, max_naive_frames: int = 3000, repeats: int = 3) -> dict[str, Any]:
    """Frames/s of the replay (with and without the jump checks) and of the naive loop, each the best
    of ``repeats`` runs taken in turn (a shared machine's load then affects all three alike)."""
    from .replay import ReplayConfig, replay_frames

    out: dict[str, Any] = {"log": str(path)}
    best: dict[str, float] = {}

    def replay(cfg: ReplayConfig) -> tuple[int, float]:
        t0 = time.perf_counter()
        frames = 0
        with open_log(path) as log:
            for b in replay_frames(log, cfg):
                frames += len(b.table)
        return frames, time.perf_counter() - t0

    for _ in range(repeats):
        for key, run in (("replay_fps", lambda: replay(ReplayConfig())),
                         ("replay_no_jumps_fps", lambda: replay(ReplayConfig(jumps=False))),
                         ("naive_loop_fps", lambda: _naive_replay(path, max_naive_frames))):
            frames, dt = run()
            best[key] = max(best.get(key, 0.0), frames / dt)
            if key == "replay_fps":
                out["frames"] = frames
    out.update(best)
    out["speedup_vs_naive"] = out["replay_fps"] / out["naive_loop_fps"]
    return out


def benchmark_estimators(path: Path, repeats: int = 2) -> dict[str, Any]:
    """Microseconds per frame of each contact-force source in the replay of ``path`` (best of ``repeats``), and
    of the whole replay with only ``pred`` and with every estimator."""
    from .replay import ReplayConfig, replay_frames
    from .replay.estimators import ESTIMATORS, PREDICTED

    names = tuple(n for n in ESTIMATORS if n != PREDICTED)
    best: dict[str, float] = {}
    totals: dict[str, float] = {}
    for _ in range(repeats):
        for label, est in (("pred only", ()), ("all estimators", names)):
            t0 = time.perf_counter()
            seconds: dict[str, float] = {}
            frames = 0
            with open_log(path) as log:
                for b in replay_frames(log, ReplayConfig(force_estimators=est)):
                    frames += b.batch.n_frames
                    for k, v in b.result.estimator_s.items():
                        seconds[k] = seconds.get(k, 0.0) + v
            totals[label] = min(totals.get(label, np.inf), 1e6 * (time.perf_counter() - t0) / frames)
            for k, v in seconds.items():
                best[k] = min(best.get(k, np.inf), 1e6 * v / frames)
    return {"log": str(path), "us_per_frame": best, "replay_us_per_frame": totals}


#: The named steps of a replayed frame: label, module (path suffix), function. Nested steps are indented.
REPLAY_STEPS = (
    ("decode (chunks, record heads, CDR)", "io/fbid_source.py", "batches"),
    ("Pinocchio: M, h, J_C, Jdot_C v", "robot/model.py", "batch_dynamics"),
    ("  contact rows by lever arm", "robot/levers.py", "lever_rows"),
    ("Pinocchio: C v, C^T v (momentum)", "robot/model.py", "coriolis_products"),
    ("Pinocchio: foot rotations", "robot/model.py", "frame_rotations"),
    ("eq 15-17 (decomposition)", "dynamics/decomposition.py", "inverse_dynamics"),
    ("force sources, every estimator", "replay/steps.py", "_per_foot"),
    ("  momentum", "replay/estimators.py", "momentum"),
    ("  feasible (cone projection QP)", "replay/estimators.py", "feasible"),
    ("  eq17-smooth", "replay/estimators.py", "eq17_smooth"),
    ("  eq6", "replay/estimators.py", "eq6"),
    ("  smoothing derivatives", "state/differentiate.py", "_derivatives"),
    ("feasibility checks", "replay/feasibility.py", "check_batch"),
    ("continuity (canonical Q, jumps)", "replay/continuity.py", "step"),
    ("cond_J", "replay/steps.py", "_cond_J"),
    ("constraint consistency", "dynamics/checks.py", "constraint_consistency"),
)


def benchmark_steps(path: Path) -> dict[str, float]:
    """Microseconds per frame of each named step (:data:`REPLAY_STEPS`) of the replay of ``path`` with every check
    on, and the total: cumulative times under ``cProfile``, which inflates Python-heavy steps alike, so compare the
    steps of one run with each other, not with the un-profiled frames/s."""
    import cProfile
    import pstats

    from .replay import ReplayConfig, replay_frames

    def run() -> int:
        with open_log(path) as log:
            return sum(b.batch.n_frames for b in replay_frames(log, ReplayConfig()))

    run()  # caches warm
    prof = cProfile.Profile()
    prof.enable()
    frames = run()
    prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    out = {label: 1e6 * sum(v[3] for k, v in stats.items() if k[0].endswith(f"/{file}") and k[2] == fn) / frames
           for label, file, fn in REPLAY_STEPS}
    out["total (replay_frames)"] = 1e6 * sum(v[3] for k, v in stats.items()
                                             if k[0].endswith("/replay/run.py") and k[2] == "replay_frames") / frames
    return out


def benchmark_workers(path: Path, copies: int = 4, repeats: int = 2) -> dict[str, Any]:
    """``fbid batch`` (process pool) over ``copies`` copies of ``path`` with 1 and 2 workers, in turns in one run
    (:func:`pipeline.batch.bench.benchmark_batch`): the ratio of 2 workers to 1 on this machine."""
    import shutil

    from .batch.bench import benchmark_batch

    with tempfile.TemporaryDirectory() as tmp:
        for i in range(copies):
            shutil.copy(path, Path(tmp) / f"copy{i}.mcap")
        return benchmark_batch([tmp], (1, 2), engine="process", repeats=repeats)


def _tiled_log(src: Path, dst: Path, minutes: float) -> int:
    """A log of ``minutes`` made by repeating ``src``'s control frames with continuing stamps."""
    with open_log(src) as log:
        header = log.header
        c = log.read_control()
    period = int(c.t_ns[-1] - c.t_ns[0]) + header.control_dt_ns
    total = int(minutes * 60e9)
    frames = 0
    with LogWriter(dst, header, overwrite=True) as w:
        offset = 0
        while offset < total:
            for i in range(len(c.t_ns)):
                t = int(c.t_ns[i] - c.t_ns[0]) + offset
                if t >= total:
                    break
                w.write_frame(t, c.q[i], c.v[i], c.qdd_des[i], c.q_des[i], c.v_des[i], c.tau_ff[i], c.tau_fb[i],
                              c.tau[i], c.contact_active[i])
                frames += 1
            offset += period
    return frames


def peak_memory_mb(path: Path) -> float:
    """Max RSS (MB) of a fresh Python process that replays ``path`` (table streamed to a Parquet file)."""
    import subprocess
    code = (
        "import resource, sys\n"
        "from pipeline.replay import run_replay\n"
        "run_replay(sys.argv[1], table=sys.argv[2])\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", code, str(path), str(Path(tmp) / "t.parquet")],
                             capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def synthetic_header(n_joints: int = 16, n_contacts: int = 8, n_truth_points: int = 8) -> LogHeader:
    """A biped-sized header without the bundled robots (``pipeline`` does not import ``sims``)."""
    links = "".join(f'<link name="l{i}"/>' for i in range(n_joints))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="{"base" if i == 0 else f"l{i - 1}"}"/>'
        f'<child link="l{i}"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint>'
        for i in range(n_joints)
    )
    urdf = f'<robot name="bench"><link name="base"/>{links}{joints}</robot>'
    points = {f"c{i}": {"link": f"l{n_joints - 1}", "offset_m": [0.01 * i, 0.0, 0.0]} for i in range(n_contacts)}
    names = list(points)
    feet = {"f0": names[: n_contacts // 2], "f1": names[n_contacts // 2 :]} if n_contacts >= 2 else {}
    spec = RobotSpec.from_dict({"name": "bench", "urdf_xml": urdf, "contact_points": points, "feet": feet})
    return LogHeader(
        robot_spec=spec,
        joint_names=tuple(f"j{i}" for i in range(n_joints)),
        contact_names=tuple(points),
        truth_point_names=tuple(f"truth{i}" for i in range(n_truth_points)),
        scenario="benchmark",
        controller="none",
        seed=0,
        control_dt_ns=2_000_000,
        sim_dt_ns=1_000_000,
        parameters={},
    )


def benchmark_logio(n_frames: int = 20_000, *, header: LogHeader | None = None) -> dict[str, float]:
    """Measured write and read speed of a log with every channel (a biped-sized frame by default).

    Writes ``n_frames`` frames as the recorder does: 5 messages (the full ``/tf`` included), the ground truth and,
    for two force sources (truth, pred), a WrenchStamped per foot and the MarkerArray (12 messages per frame with
    two feet), then reads ``/fbid/control`` and ``/fbid/contact_truth`` back to arrays. Data are smooth seeded
    signals with full-precision noise, like simulator output. Wall-clock time is used only to time the benchmark.
    """
    h = synthetic_header() if header is None else header
    rng = np.random.default_rng(0)
    n, nq, nv, nc, p = h.n_joints, h.nq, h.nv, h.n_contacts, h.n_truth_points
    t_s = np.arange(n_frames) * (h.control_dt_ns / NS_PER_S)
    phase = rng.uniform(0, 2 * np.pi, size=nq + nv + nv + 5 * n)
    sig = np.sin(2 * np.pi * 1.3 * t_s[:, None] + phase) + 1e-6 * rng.standard_normal((n_frames, phase.size))
    q, v, qdd, js = np.split(sig, [nq, nq + nv, nq + 2 * nv], axis=1)
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    q_des, v_des, tau_ff, tau_fb, tau = np.split(js, 5, axis=1)
    active = (np.arange(nc)[None, :] + np.arange(n_frames)[:, None] // 250) % 2 == 0
    force = rng.standard_normal((n_frames, p, 3))
    position = rng.standard_normal((n_frames, p, 3))
    touching = force[:, :, 2] > 0
    wrench = rng.standard_normal((n_frames, 2, len(h.robot_spec.feet), 6))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        t0 = time.perf_counter()
        with LogWriter(path, h) as w:
            for k in range(n_frames):
                t = k * h.control_dt_ns
                w.write_frame(t, q[k], v[k], qdd[k], q_des[k], v_des[k], tau_ff[k], tau_fb[k], tau[k], active[k])
                if p:
                    w.write_truth(t, force[k], position[k], touching[k])
                if h.robot_spec.feet:
                    w.write_wrenches(t, "truth", wrench[k, 0])
                    w.write_wrenches(t, "pred", wrench[k, 1])
            w.write_event(n_frames * h.control_dt_ns, "end", {"frames": n_frames})
        t_write = time.perf_counter() - t0
        size = path.stat().st_size
        t0 = time.perf_counter()
        with open_log(path) as r:
            frames = sum(b.n_frames for b in r.iter_control())
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        truth_frames = 0
        if p:
            with open_log(path) as r:
                truth_frames = sum(b.n_frames for b in r.iter_truth())
        t_truth = time.perf_counter() - t0
    if frames != n_frames:
        raise LogFormatError(f"benchmark: read {frames} control frames back, wrote {n_frames}")
    return {
        "n_frames": float(n_frames),
        "messages_per_frame": 6.0 + (2 * (len(h.robot_spec.feet) + 1) if h.robot_spec.feet else 0),
        "write_frames_per_s": n_frames / t_write,
        "read_control_frames_per_s": frames / t_read,
        "read_truth_frames_per_s": truth_frames / t_truth if p else float("nan"),
        "file_bytes": float(size),
        "bytes_per_frame": size / n_frames,
        "bytes_per_sim_s": size / (n_frames * h.control_dt_ns / NS_PER_S),
    }


def benchmark_gather(path: Path, repeats: int = 3) -> dict[str, float]:
    """Microseconds per message to collect ``/fbid/control``'s payloads from a log's decompressed chunks: our scan
    of record heads (:func:`pipeline.io.container.gather`) vs the ``mcap`` library's ``breakup_chunk`` (a Python
    object per message of every channel), decompression excluded from both."""
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    from .io.container import gather, reference_gather

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        (cid,) = [c.id for c in summary.channels.values() if c.topic == "/fbid/control"]
        raw = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            from mcap.data_stream import ReadDataStream

            chunk = Chunk.read(ReadDataStream(f))
            import zstandard

            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
            raw.append(Chunk("", data, chunk.message_end_time, chunk.message_start_time, 0, len(data)))
    n = sum(len(gather(c.data, {cid}, str(path), lambda op, rec: None)[cid][1]) for c in raw)

    def ours() -> None:
        for c in raw:
            gather(c.data, {cid}, str(path), lambda op, rec: None)

    def python_loop() -> None:
        for c in raw:
            reference_gather(c.data, {cid}, str(path), lambda op, rec: None)

    def library() -> None:
        for c in raw:
            [m.data for m in breakup_chunk(c) if isinstance(m, Message) and m.channel_id == cid]

    t_ours, t_py, t_lib = _best_of(ours, repeats), _best_of(python_loop, repeats), _best_of(library, repeats)
    return {"messages": float(n), "ours_us_per_message": 1e6 * t_ours / n, "python_us_per_message": 1e6 * t_py / n,
            "library_us_per_message": 1e6 * t_lib / n, "ratio": t_lib / t_ours, "python_ratio": t_py / t_ours}


def benchmark_threads(spec: RobotSpec, frames: int = 2000, repeats: int = 3, seed: int = 0) -> dict[str, float]:
    """The same work twice in turn vs in two threads at once (best of ``repeats``): ``computeAllTerms`` over
    ``frames`` states of the biped from Python and in the compiled model pass (:mod:`pipeline.robot.passes`), numpy's
    batched complete QR of as many ``22 x 24`` matrices, and the compiled group QR of the same matrices. A ratio near
    2 means the call releases the GIL (threads can use both cores), near 1 (or below) that it holds it."""
    import pinocchio as pin

    robot = spec.model()
    model = robot.model
    rng = np.random.default_rng(seed)
    q = np.tile(robot.neutral(), (frames, 1))
    q[:, 7:] = robot.joint_vector(spec.nominal_q) + rng.uniform(-0.2, 0.2, (frames, robot.n_joints))
    v = rng.normal(size=(frames, robot.nv))
    A = rng.standard_normal((frames, robot.nv, 24))
    AT = np.ascontiguousarray(np.swapaxes(A, -1, -2))  # the same matrices as J_C (24 x 22) for the kernel
    sel = np.arange(12)

    def pinocchio_pass() -> None:
        data = model.createData()
        for i in range(frames):
            pin.computeAllTerms(model, data, q[i], v[i])

    def lapack() -> None:
        np.linalg.qr(A, mode="complete")

    def compiled() -> None:
        kernels.group_qr(AT, sel)

    def compiled_pass() -> None:  # a pass (and its Data) per thread, as a worker's model would own
        ModelPasses(model).terms(q, v, [1])

    return {name: _thread_ratio(fn, repeats) for name, fn in (("computeAllTerms", pinocchio_pass),
                                                               ("compiled model pass", compiled_pass),
                                                               ("numpy batched QR", lapack),
                                                               ("compiled group QR", compiled))}


def _thread_ratio(fn: Callable[[], None], repeats: int) -> float:
    """Best time of ``fn`` twice in turn over the best of ``fn`` in two threads at once."""
    import threading

    def two_threads() -> None:
        threads = [threading.Thread(target=fn) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def in_turn() -> None:
        fn()
        fn()

    return _best_of(in_turn, repeats) / _best_of(two_threads, repeats)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline.bench", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--json", type=Path, default=None, help="also write the numbers to this JSON file")
    p.add_argument("--log", type=Path, default=Path("logs/biped_stepping_pdff.mcap"),
                   help="the log for the replay benchmark (make record writes the default)")
    p.add_argument("--memory-minutes", type=float, nargs=2, default=(1.0, 10.0), metavar=("SHORT", "LONG"),
                   help="lengths of the two tiled logs for the peak-memory comparison")
    args = p.parse_args(argv)
    spec = RobotSpec.from_json_file(ROBOT_JSON)
    r = benchmark_inverse_dynamics(spec, frames=args.frames)
    print(f"inverse_dynamics on the {r['robot']} ({r['contact_rows']} contact rows), {r['frames']} frames:")
    print(f"  batched        {r['id_batched_fps']:10.0f} frames/s  ({r['id_batched_us_per_frame']:.1f} us/frame)")
    print(f"  per-frame loop {r['id_loop_fps']:10.0f} frames/s  ({r['id_loop_us_per_frame']:.1f} us/frame)")
    diff = r["max_abs_diff_batched_vs_loop_Nm"]
    print(f"  speed-up       {r['id_speedup']:10.1f} x   (max |batched - loop| = {diff:.1e} N m)")
    print(f"  model eval     {r['model_eval_fps']:10.0f} frames/s  (M, h, J_C, Jdot_C v: batch_dynamics, the compiled "
          "pass and lever rows)")
    results: dict[str, Any] = {"inverse_dynamics": r}
    kb = benchmark_kernels(spec, frames=args.frames)
    results["kernels"] = kb
    print("compiled kernels vs the numpy code they replaced (biped, 24 x 22 J_C of rank 12; us per frame):")
    for name, row in kb.items():
        print(f"  {name:<30}{row['kernel_us']:8.1f} vs {row['numpy_us']:6.1f}  ({row['ratio']:.1f} x)")
    print("  (the model rows: the compiled pass vs pin's Python calls per frame)")
    th = benchmark_threads(spec, frames=args.frames)
    results["threads"] = th
    print("two threads vs twice in turn (~2x: the call releases the GIL; ~1x: it holds it):")
    for name, ratio in th.items():
        print(f"  {name:<20}{ratio:8.2f} x")
    io_speed = benchmark_logio()
    results["logio"] = io_speed
    print(f"log I/O, {io_speed['n_frames']:.0f} synthetic biped frames ({io_speed['messages_per_frame']:.0f} messages "
          "each, as the recorder writes them):")
    print(f"  write          {io_speed['write_frames_per_s']:10.0f} frames/s  (mcap.writer.Writer)")
    print(f"  read control   {io_speed['read_control_frames_per_s']:10.0f} frames/s  (numpy CDR decode)")
    if args.log.exists():
        rp = benchmark_replay(args.log)
        results["replay"] = rp
        print(f"replay of {args.log} ({rp['frames']} frames):")
        print(f"  all checks     {rp['replay_fps']:10.0f} frames/s")
        print(f"  without jumps  {rp['replay_no_jumps_fps']:10.0f} frames/s")
        print(f"  naive loop     {rp['naive_loop_fps']:10.0f} frames/s  (per-message decode, per-frame eq 15/17 only)")
        print(f"  ratio          {rp['speedup_vs_naive']:10.1f} x   (all checks vs naive eq 15/17 only)")
        with tempfile.TemporaryDirectory() as tmp:
            mem = {}
            for minutes in args.memory_minutes:
                path = Path(tmp) / f"tiled_{minutes:g}min.mcap"
                frames = _tiled_log(args.log, path, minutes)
                mem[f"{minutes:g} min"] = {"frames": frames, "peak_rss_MB": peak_memory_mb(path)}
                print(f"  peak memory, {minutes:g}-minute log ({frames} frames): "
                      f"{mem[f'{minutes:g} min']['peak_rss_MB']:.0f} MB")
        results["memory"] = mem
        wk = benchmark_workers(args.log)
        results["workers"] = wk
        print(f"  2 workers vs 1 {wk['speedup'][1]:10.2f} x   (fbid batch, process pool, {wk['logs']} copies of the "
              f"log: {wk['frames_per_s'][0]:.0f} -> {wk['frames_per_s'][1]:.0f} frames/s)")
        est = benchmark_estimators(args.log)
        results["estimators"] = est
        print(f"contact-force estimators in the replay of {args.log} (us per frame, best of 2):")
        for name, us in est["us_per_frame"].items():
            print(f"  {name:<16}{us:8.1f}")
        for label, us in est["replay_us_per_frame"].items():
            print(f"  replay, {label:<14}{us:8.1f}  ({1e6 / us:.0f} frames/s)")
        steps = benchmark_steps(args.log)
        results["steps"] = steps
        print(f"where a replayed frame's time goes ({args.log}, every check on, us per frame under cProfile):")
        for label, us in steps.items():
            print(f"  {label:<36}{us:8.1f}")
        g = benchmark_gather(args.log)
        results["gather"] = g
        print(f"gathering /fbid/control payloads from the decompressed chunks ({g['messages']:.0f} messages):")
        print(f"  record-head scan {g['ours_us_per_message']:8.2f} us/message  (compiled)")
        print(f"  Python loop      {g['python_us_per_message']:8.2f} us/message  ({g['python_ratio']:.1f} x slower)")
        print(f"  breakup_chunk    {g['library_us_per_message']:8.2f} us/message  ({g['ratio']:.1f} x slower)")
    else:
        print(f"(no {args.log}: run 'make record' for the replay benchmark)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
