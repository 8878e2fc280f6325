"""Decoded messages of each role as stamped arrays, and their alignment onto the joint-state stamps.

Extractors turn the :class:`~.layout.Group` s of a batch of one topic into :class:`Samples` (stamps in integer ns
from the message headers, the log time where a header stamp is zero; values as float arrays)::

    joint_states   q (B, n), v (B, n), tau (B, n)   model joint order, NaN where a message lacks the joint
    base_pose      position (B, 3) m, quat (B, 4) xyzw      of the base link in the pose's parent frame
    base_twist     linear (B, 3), angular (B, 3)            in the twist's frame (``frame`` attribute)
    imu            quat (B, 4), gyro (B, 3) rad/s, acc (B, 3) m/s^2 (proper acceleration), in the IMU's frame
    wrench         force (B, 3) N, torque (B, 3) N m        in the sensor's frame
    contact        flag (B,)                                 1.0 / 0.0

:class:`Timeline` keeps a role's recent samples and interpolates them at frame stamps: linearly (quaternions:
normalised linear interpolation after making consecutive ones the same hemisphere), flags by the last sample.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import LogFormatError
from .layout import Group
from .roles import IMU, JOINT_STATE, ODOMETRY, POSE_COV, POSE_STAMPED, TF, TWIST_COV, TWIST_STAMPED, WRENCH

__all__ = ["Samples", "Timeline", "extractor"]

NS = 1_000_000_000
_XYZ = ("x", "y", "z")
_XYZW = ("x", "y", "z", "w")


@dataclass
class Samples:
    """Stamped values of one role: ``t_ns (B,)`` int64 and ``values[name] (B, k)`` float64."""

    t_ns: np.ndarray
    values: dict[str, np.ndarray]
    frame: str = ""  # the frame the values are in (header.frame_id, an odometry's child frame, a tf's parent)

    @classmethod
    def empty(cls, widths: Mapping[str, int]) -> Samples:
        return cls(np.zeros(0, np.int64), {k: np.zeros((0, w)) for k, w in widths.items()})

    def take(self, idx: np.ndarray) -> Samples:
        return Samples(self.t_ns[idx], {k: v[idx] for k, v in self.values.items()}, self.frame)


def _vec(arrays: Mapping[str, np.ndarray], prefix: str, axes: Sequence[str]) -> np.ndarray:
    return np.stack([arrays[f"{prefix}{a}"].astype(float) for a in axes], axis=1)


def _stamp(arrays: Mapping[str, np.ndarray], prefix: str, log_t: np.ndarray) -> np.ndarray:
    t = arrays[f"{prefix}stamp.sec"].astype(np.int64) * NS + arrays[f"{prefix}stamp.nanosec"].astype(np.int64)
    return np.where(t > 0, t, log_t)


def _concat(parts: list[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]], widths: Mapping[str, int],
            frame: str) -> Samples:
    """Groups' (index in batch, stamps, values) put back in batch order."""
    if not parts:
        return Samples.empty(widths)
    idx = np.concatenate([p[0] for p in parts])
    order = np.argsort(idx, kind="stable")
    t = np.concatenate([p[1] for p in parts])[order]
    values = {k: np.concatenate([p[2][k] for p in parts])[order] for k in widths}
    return Samples(t, values, frame)


@dataclass
class JointStateExtractor:
    """``/joint_states`` into model joint order (``columns``: log joint name -> model column)."""

    columns: Mapping[str, int]
    n: int
    absent: set[str] = field(default_factory=set)  # names seen in the log but not in the model

    def __call__(self, groups: list[Group], log_t: np.ndarray) -> Samples:
        parts = []
        for g in groups:
            names = list(g.first.name)
            t = _stamp(g.arrays, "header.", log_t[g.index])
            vals = {}
            for key, path in (("q", "position"), ("v", "velocity"), ("tau", "effort")):
                out = np.full((len(g.index), self.n), np.nan)
                arr = g.arrays.get(path)
                if arr is not None and arr.shape[1] == len(names):
                    for j, name in enumerate(names):
                        col = self.columns.get(name)
                        if col is not None:
                            out[:, col] = arr[:, j]
                vals[key] = out
            self.absent.update(n for n in names if n not in self.columns)
            parts.append((g.index, t, vals))
        return _concat(parts, {"q": self.n, "v": self.n, "tau": self.n}, "")


def _pose_parts(g: Group, log_t: np.ndarray, msgtype: str, child: str) -> tuple[Any, str] | None:
    """(index, stamps, values) and the parent frame of the base pose in one group, or None."""
    a = g.arrays
    if msgtype == TF:
        k = next((i for i, tr in enumerate(g.first.transforms) if tr.child_frame_id.strip("/") == child), None)
        if k is None:
            return None
        p = f"transforms.{k}."
        vals = {"position": _vec(a, p + "transform.translation.", _XYZ),
                "quat": _vec(a, p + "transform.rotation.", _XYZW)}
        return (g.index, _stamp(a, p + "header.", log_t[g.index]), vals), g.first.transforms[k].header.frame_id
    pose = {ODOMETRY: "pose.pose.", POSE_COV: "pose.pose.", POSE_STAMPED: "pose."}[msgtype]
    vals = {"position": _vec(a, pose + "position.", _XYZ), "quat": _vec(a, pose + "orientation.", _XYZW)}
    return (g.index, _stamp(a, "header.", log_t[g.index]), vals), g.first.header.frame_id


def pose_extractor(msgtype: str, child: str) -> Callable[[list[Group], np.ndarray], Samples]:
    def extract(groups: list[Group], log_t: np.ndarray) -> Samples:
        parts, frame = [], ""
        for g in groups:
            found = _pose_parts(g, log_t, msgtype, child)
            if found is not None:
                parts.append(found[0])
                frame = found[1]
        return _concat(parts, {"position": 3, "quat": 4}, frame)

    return extract


def twist_extractor(msgtype: str) -> Callable[[list[Group], np.ndarray], Samples]:
    prefix = {ODOMETRY: "twist.twist.", TWIST_COV: "twist.twist.", TWIST_STAMPED: "twist."}[msgtype]

    def extract(groups: list[Group], log_t: np.ndarray) -> Samples:
        parts, frame = [], ""
        for g in groups:
            a = g.arrays
            vals = {"linear": _vec(a, prefix + "linear.", _XYZ), "angular": _vec(a, prefix + "angular.", _XYZ)}
            parts.append((g.index, _stamp(a, "header.", log_t[g.index]), vals))
            frame = g.first.child_frame_id if msgtype == ODOMETRY else g.first.header.frame_id
        return _concat(parts, {"linear": 3, "angular": 3}, frame)

    return extract


def _imu(groups: list[Group], log_t: np.ndarray) -> Samples:
    parts, frame = [], ""
    for g in groups:
        a = g.arrays
        quat = _vec(a, "orientation.", _XYZW)
        quat[a["orientation_covariance"][:, 0] == -1.0] = np.nan  # REP 145: no orientation given
        vals = {"quat": quat, "gyro": _vec(a, "angular_velocity.", _XYZ), "acc": _vec(a, "linear_acceleration.", _XYZ)}
        parts.append((g.index, _stamp(a, "header.", log_t[g.index]), vals))
        frame = g.first.header.frame_id
    return _concat(parts, {"quat": 4, "gyro": 3, "acc": 3}, frame)


def _wrench(groups: list[Group], log_t: np.ndarray) -> Samples:
    parts, frame = [], ""
    for g in groups:
        a = g.arrays
        vals = {"force": _vec(a, "wrench.force.", _XYZ), "torque": _vec(a, "wrench.torque.", _XYZ)}
        parts.append((g.index, _stamp(a, "header.", log_t[g.index]), vals))
        frame = g.first.header.frame_id
    return _concat(parts, {"force": 3, "torque": 3}, frame)


def _flag(groups: list[Group], log_t: np.ndarray) -> Samples:
    parts = [(g.index, log_t[g.index], {"flag": (g.arrays["data"] != 0).astype(float)[:, None]}) for g in groups]
    return _concat(parts, {"flag": 1}, "")


def extractor(role: str, msgtype: str, *, base_link: str = "",
              joints: JointStateExtractor | None = None) -> Callable[[list[Group], np.ndarray], Samples]:
    """The extractor of ``role`` (``wrench:<foot>``, ``contact:<foot>`` included) for topics of ``msgtype``."""
    kind = role.split(":", 1)[0]
    if kind == "joint_states":
        assert joints is not None and msgtype == JOINT_STATE
        return joints
    if kind == "base_pose":
        return pose_extractor(msgtype, base_link)
    if kind == "base_twist":
        return twist_extractor(msgtype)
    if kind == "imu":
        assert msgtype == IMU
        return _imu
    if kind == "wrench":
        assert msgtype == WRENCH
        return _wrench
    return _flag


class Timeline:
    """Recent samples of one role, in stamp order, interpolated at frame stamps (see the module docstring).

    Stamps must increase (a repeated stamp keeps the last sample): :class:`LogFormatError` naming the topic and
    both stamps otherwise.
    """

    def __init__(self, topic: str, widths: Mapping[str, int], source: str, hold: bool = False,
                 quaternions: Sequence[str] = ()) -> None:
        self.topic, self.source, self.hold, self.quaternions = topic, source, hold, tuple(quaternions)
        self.samples = Samples.empty(widths)
        self.first_t: int | None = None
        self.count = 0
        self.frame = ""

    @property
    def last_t(self) -> int | None:
        return int(self.samples.t_ns[-1]) if len(self.samples.t_ns) else None

    def extend(self, s: Samples) -> None:
        if not len(s.t_ns):
            return
        prev = self.last_t
        t = s.t_ns
        steps = np.diff(t, prepend=prev if prev is not None else t[0] - 1)
        if np.any(steps < 0):
            i = int(np.argmax(steps < 0))
            before = int(t[i - 1]) if i else prev
            raise LogFormatError(f"{self.source}: {self.topic} stamps go backwards: {int(t[i])} ns follows "
                                 f"{before} ns")
        keep = np.append(steps[1:] != 0, True) if len(t) > 1 else np.ones(1, bool)
        s = s.take(np.flatnonzero(keep))
        if prev is not None and int(s.t_ns[0]) == prev:  # the same stamp as the last kept: the newer wins
            self.samples = self.samples.take(np.arange(len(self.samples.t_ns) - 1))
        for name in self.quaternions:
            q = s.values[name]
            ref = self.samples.values[name][-1] if len(self.samples.t_ns) else q[0]
            s.values[name] = _continuous(q, ref)
        if self.first_t is None:
            self.first_t = int(s.t_ns[0])
        self.count += len(s.t_ns)
        self.frame = s.frame or self.frame
        self.samples = Samples(np.concatenate([self.samples.t_ns, s.t_ns]),
                               {k: np.concatenate([v, s.values[k]]) for k, v in self.samples.values.items()},
                               self.frame)

    def drop_before(self, t_ns: int) -> None:
        """Forget samples before the last one at or before ``t_ns`` (which stays, for interpolation)."""
        i = int(np.searchsorted(self.samples.t_ns, t_ns, side="right")) - 1
        if i > 0:
            self.samples = self.samples.take(np.arange(i, len(self.samples.t_ns)))

    def at(self, t_ns: np.ndarray) -> dict[str, np.ndarray]:
        """The values at the stamps ``t_ns`` (inside the samples' time range; outside it they are held)."""
        s = self.samples
        if self.hold:
            i = np.clip(np.searchsorted(s.t_ns, t_ns, side="right") - 1, 0, len(s.t_ns) - 1)
            return {k: v[i] for k, v in s.values.items()}
        ts = s.t_ns
        j = np.clip(np.searchsorted(ts, t_ns, side="right"), 1, max(len(ts) - 1, 1))
        i = j - 1
        if len(ts) == 1:
            return {k: np.repeat(v[:1], len(t_ns), axis=0) for k, v in s.values.items()}
        span = (ts[j] - ts[i]).astype(float)
        a = np.clip((t_ns - ts[i]).astype(float) / span, 0.0, 1.0)[:, None]
        out = {k: (1.0 - a) * v[i] + a * v[j] for k, v in s.values.items()}
        for name in self.quaternions:
            q = out[name]
            out[name] = q / np.linalg.norm(q, axis=1, keepdims=True)
        return out


def _continuous(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Quaternions ``(B, 4)`` with signs flipped so that each is in the hemisphere of the one before (``ref``
    before the first); normalised."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    out = q.copy()
    prev = ref
    flips = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
    # the sign of each relative to the first is the running product of the pairwise signs
    sign0 = 1.0 if float(np.dot(q[0], prev)) >= 0 else -1.0
    signs = sign0 * np.concatenate([[1.0], np.cumprod(np.where(flips == 0, 1.0, flips))])
    out *= signs[:, None]
    return out
