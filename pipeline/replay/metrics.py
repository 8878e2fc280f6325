"""Per-log experiment metrics (what the paper reports): tracking RMS, torque RMS, torque shares, events.

Reads the logged arrays only (no recomputation), in streamed batches.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..io.reader import open_log

__all__ = ["log_metrics"]


def log_metrics(path: str | Path) -> dict[str, Any]:
    """RMS joint tracking error (rad), applied torque, feedforward and feedback torque (N m) per joint, feedforward
    share, events.

    ``ff_share = sum |tau_ff| / (sum |tau_ff| + sum |tau_fb|)`` over all joints and frames (the
    paper's Fig. 11 statement: the feedforward carries most of the torque).
    """
    with open_log(path) as log:
        h = log.header
        n = h.n_joints
        sq_err = np.zeros(n)
        sq_tau = np.zeros(n)
        sq_ff = np.zeros(n)
        sq_fb = np.zeros(n)
        abs_ff = abs_fb = 0.0
        frames = 0
        t0 = t1 = None
        base0 = base1 = None
        for b in log.iter_control():
            e = b.q[:, 7:] - b.q_des
            sq_err += np.sum(e**2, axis=0)
            sq_tau += np.sum(b.tau**2, axis=0)
            sq_ff += np.sum(b.tau_ff**2, axis=0)
            sq_fb += np.sum(b.tau_fb**2, axis=0)
            abs_ff += float(np.abs(b.tau_ff).sum())
            abs_fb += float(np.abs(b.tau_fb).sum())
            frames += b.n_frames
            if t0 is None:
                t0, base0 = int(b.t_ns[0]), b.q[0, :3].copy()
            t1, base1 = int(b.t_ns[-1]), b.q[-1, :3].copy()
        events = log.events()
    kinds: dict[str, int] = {}
    for ev in events:
        kinds[ev.kind] = kinds.get(ev.kind, 0) + 1
    fall = next((ev.t_ns * 1e-9 for ev in events if ev.kind == "fall"), None)
    joints = list(h.joint_names)
    rms_err = np.sqrt(sq_err / max(frames, 1))
    rms_tau = np.sqrt(sq_tau / max(frames, 1))
    total = abs_ff + abs_fb
    return {
        "log": str(path),
        "robot": h.robot_name,
        "scenario": h.scenario,
        "controller": h.controller,
        "frames": frames,
        "duration_s": (t1 - t0) * 1e-9 if t0 is not None and t1 is not None else 0.0,
        "fell": fall is not None,
        "fall_time_s": fall,
        "events": kinds,
        "rms_tracking_rad": dict(zip(joints, rms_err.tolist(), strict=True)),
        "rms_torque_Nm": dict(zip(joints, rms_tau.tolist(), strict=True)),
        "rms_tau_ff_Nm": dict(zip(joints, np.sqrt(sq_ff / max(frames, 1)).tolist(), strict=True)),
        "rms_tau_fb_Nm": dict(zip(joints, np.sqrt(sq_fb / max(frames, 1)).tolist(), strict=True)),
        "ff_share": abs_ff / total if total > 0 else math.nan,
        "base_displacement_m": (base1 - base0).tolist() if base0 is not None and base1 is not None else None,
    }
