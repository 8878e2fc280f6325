"""A robot's ROS log decoded into frames: :class:`RosLog` gives the robot (:class:`~pipeline.io.source.LogContext`)
and :class:`MeasuredFrames` batches on the joint-state stamps (or a fixed-rate grid), every other topic aligned
onto them. It only decodes: base state, accelerations and contacts are estimated after it (:mod:`pipeline.state`).

Setup (once, before any frame): the URDF from ``--urdf`` or ``/robot_description`` (meshes stripped, continuous
joints as revolute); the first ``/joint_states`` message names the log's joints: every one must be a moving joint
of the URDF, the URDF's others are locked (at 0 or their ``lock`` value); the feet name frames of the URDF. The
base frame is the URDF's root link; a pose, twist or IMU in another frame rigidly attached to it (a ``base_footprint``,
an ``imu_link``) is carried over to it. Errors name what is missing and what the log has
(:class:`~pipeline.errors.LogFormatError`, exit 4).

Streaming: messages are read in log-time order, decoded in batches (:class:`~.layout.TopicDecoder`), appended to a
:class:`~.channels.Timeline` per role, and a frame is handed on once every role it needs has a sample at or after
its stamp (frames before a needed role's first sample or after its last are dropped and counted). Memory is
bounded by a few batches, not by the log.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pinocchio as pin

from ...errors import InputError, LogFormatError, MissingChannelError
from ...robot.model import RobotModel
from ...robot.profile import RobotProfile
from ...robot.urdf import (
    FootSpec,
    UrdfInfo,
    continuous_as_revolute,
    lock_joints,
    parse_urdf,
    robot_spec_for_log,
    strip_mesh_files,
)
from ..reader import Event
from ..source import LogContext
from .bag import RosBag
from .channels import JointStateExtractor, Timeline, extractor
from .roles import TF, Role, RoleMap, find_roles

__all__ = ["MeasuredFrames", "RosLog", "RosLogSetup"]

_PEEK_TF = 400  # /tf messages looked at for the base link's transform


@dataclass(frozen=True)
class MeasuredFrames:
    """Frames of a robot's log (``F`` frames, model joint order, ``n_feet`` feet); ``None``: not in the log.

    ``q, v, tau (F, n)`` joints (rad, rad/s, N m); base in the URDF root link's frame: ``base_position (F, 3)`` m and
    ``base_quat (F, 4)`` xyzw in the pose's world frame, ``base_linear, base_angular (F, 3)`` (base frame, m/s,
    rad/s); IMU carried to the base frame: ``imu_quat (F, 4)`` (NaN: the IMU gives no orientation), ``imu_gyro,
    imu_acc (F, 3)``; ``wrench (F, n_feet, 6)`` force (N) and torque (N m) in each sensor's frame (NaN for a foot
    without a sensor); ``contact_flags (F, n_feet)`` (NaN for a foot without one).
    """

    t_ns: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    tau: np.ndarray | None
    base_position: np.ndarray | None = None
    base_quat: np.ndarray | None = None
    base_linear: np.ndarray | None = None
    base_angular: np.ndarray | None = None
    imu_quat: np.ndarray | None = None
    imu_gyro: np.ndarray | None = None
    imu_acc: np.ndarray | None = None
    wrench: np.ndarray | None = None
    contact_flags: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class RosLogSetup:
    """What :class:`RosLog` found and decided (for the summary and ``fbid inspect``)."""

    kind: str
    roles: RoleMap
    urdf_source: str  # "--urdf FILE", "profile FILE" or the topic
    log_joints: tuple[str, ...]  # as the first /joint_states names them
    locked: Mapping[str, float]
    continuous: tuple[str, ...]
    meshes_removed: int
    has_velocity: bool
    has_effort: bool
    base: str  # "pose" or "imu"
    frames: Mapping[str, str] = field(default_factory=dict)  # role -> the frame its values are in


def _rigid(model: RobotModel, frame: str) -> pin.SE3 | None:
    """``T_base_frame`` of a URDF link rigidly attached to the root link (None: not such a link)."""
    pm = model.model
    if not frame or not pm.existFrame(frame, pin.FrameType.BODY):
        return None
    f = pm.frames[pm.getFrameId(frame, pin.FrameType.BODY)]
    return f.placement if f.parentJoint == 1 else None


class RosLog:
    """A robot's log opened for the replay (a context manager); see the module docstring.

    ``feet``: the feet (``--feet`` or a profile); ``urdf``: a URDF file instead of the log's; ``lock``: values of
    URDF joints the log lacks (default 0); ``topics``: ``--topic`` overrides; ``resample_hz``: frames on a grid of
    that rate instead of the joint-state stamps; ``profile``: limits and friction on top of the URDF's.
    """

    def __init__(self, path: str | os.PathLike[str], *, feet: Sequence[FootSpec], urdf: str | Path | None = None,
                 lock: Mapping[str, float] | None = None, topics: Mapping[str, str] | None = None,
                 resample_hz: float | None = None, friction_coefficient: float | None = None,
                 effort_limit_Nm: Mapping[str, float] | None = None,
                 velocity_limit_radps: Mapping[str, float] | None = None) -> None:
        self.bag = RosBag(path)
        self.source = self.bag.source
        self.damage: list[str] = []
        self._events: list[Event] = []
        try:
            self._setup(feet, urdf, dict(lock or {}), dict(topics or {}), resample_hz, friction_coefficient,
                        effort_limit_Nm or {}, velocity_limit_radps or {})
        except BaseException:
            self.bag.close()
            raise

    # ------------------------------------------------------------------ setup
    def _first(self, topic: str) -> tuple[int, Any]:
        for _, t, raw in self.bag.messages([topic]):
            return t, self.bag.decode_one(raw, self.bag.topics[topic].msgtype)
        raise MissingChannelError(f"{self.source}: {topic} has no messages")

    def _urdf(self, urdf: str | Path | None, roles: RoleMap) -> tuple[str, str]:
        if urdf is not None:
            try:
                return Path(urdf).read_text(encoding="utf-8"), f"--urdf {urdf}"
            except (OSError, UnicodeDecodeError) as err:
                raise InputError(f"{urdf}: cannot read the URDF: {getattr(err, 'strerror', None) or err}") from err
        rd = roles.get(Role.ROBOT_DESCRIPTION)
        if rd is None:
            raise MissingChannelError(f"{self.source}: no robot description: the log has no std_msgs/String topic "
                                      f"like /robot_description (topics: {self._topic_list()}); give --urdf FILE")
        return str(self._first(rd.name)[1].data), rd.name

    def _topic_list(self) -> str:
        return ", ".join(f"{t.name} ({t.msgtype})" for t in self.bag.topics.values()) or "none"

    def _setup(self, feet: Sequence[FootSpec], urdf: str | Path | None, lock: dict[str, float],
               overrides: dict[str, str], resample_hz: float | None, mu: float | None,
               effort: Mapping[str, float], velocity: Mapping[str, float]) -> None:
        if not feet:
            raise InputError(f"{self.source}: no feet given: --feet FRAME[:point|:6d] ... or a robot profile "
                             "(--profile FILE) with [feet] tables")
        roles = find_roles(self.bag.topics, self.source, [f.name for f in feet], overrides)
        js = roles.get(Role.JOINT_STATES)
        if js is None:
            raise MissingChannelError(f"{self.source}: no joint states: the log has no sensor_msgs/JointState topic; "
                                      f"it has {self._topic_list()}")
        xml, urdf_source = self._urdf(urdf, roles)
        xml, removed = strip_mesh_files(xml)
        xml, continuous = continuous_as_revolute(xml)
        info = parse_urdf(xml)
        _, first = self._first(js.name)
        names = tuple(str(n) for n in first.name)
        if not names:
            raise LogFormatError(f"{self.source}: the first {js.name} message names no joints")
        missing = [n for n in names if n not in info.joints]
        if missing:
            raise LogFormatError(f"{self.source}: {js.name} names joints the URDF {info.name!r} lacks: {missing}; "
                                 f"the URDF's moving joints: {sorted(info.joints)}")
        unknown_locks = [j for j in lock if j not in info.joints or j in names]
        if unknown_locks:
            raise InputError(f"{self.source}: --lock {unknown_locks}: not URDF joints missing from the log (those "
                             f"are {sorted(set(info.joints) - set(names))})")
        locked = {j: float(lock.get(j, 0.0)) for j in info.joints if j not in names}
        if locked:
            xml = lock_joints(xml, locked)
        spec = robot_spec_for_log(xml, info, feet, self.source)
        model = spec.model()
        self.model, self.spec, self.info = model, spec, info
        self.feet = tuple(feet)
        self.resample_hz = resample_hz
        roles = self._check_pose(roles, info)
        has_v = len(first.velocity) == len(names)
        has_tau = len(first.effort) == len(names)
        base = "pose" if roles.get(Role.BASE_POSE) is not None else "imu"
        if base == "imu" and roles.get(Role.IMU) is None:
            raise MissingChannelError(f"{self.source}: neither a base pose (nav_msgs/Odometry, a /tf transform to "
                                      f"{info.root_link!r}, geometry_msgs/PoseStamped) nor an IMU (sensor_msgs/Imu); "
                                      f"the log has {self._topic_list()}")
        self.roles = roles
        self.setup = RosLogSetup(self.bag.kind, roles, urdf_source, names, locked, tuple(continuous), len(removed),
                                 has_v, has_tau, base)
        profile = RobotProfile.from_spec(spec, model, friction_coefficient=mu).with_overrides(
            effort_limit_Nm=effort, velocity_limit_radps=velocity, source="robot profile")
        dt = self._median_dt(js.name)
        self.context = LogContext(
            source=self.source, robot=spec, joint_names=model.joint_names,
            contact_names=tuple(f.contact_name for f in feet), base_link=info.root_link,
            scenario=f"{self.bag.kind} log", controller="", control_dt_ns=dt, friction_coefficient=mu,
            profile=profile,
        )

    def _median_dt(self, topic: str) -> int | None:
        stamps = []
        for i, (_, t, _) in enumerate(self.bag.messages([topic])):
            stamps.append(t)
            if i >= 200:
                break
        return int(np.median(np.diff(stamps))) if len(stamps) > 2 else None

    def _check_pose(self, roles: RoleMap, info: UrdfInfo) -> RoleMap:
        """Drop a /tf base pose whose messages never hold a transform to the base link (or a link fixed to it)."""
        pose = roles.get(Role.BASE_POSE)
        if pose is None or pose.msgtype != TF:
            return roles
        children: set[str] = set()
        for i, (_, _, raw) in enumerate(self.bag.messages([pose.name])):
            children.update(tr.child_frame_id.strip("/") for tr in self.bag.decode_one(raw, TF).transforms)
            if i >= _PEEK_TF:
                break
        for child in (info.root_link, *sorted(children)):
            if child in children and (child == info.root_link or _rigid(self.model, child) is not None):
                self.pose_child = child
                return roles
        chosen = {k: v for k, v in roles.chosen.items() if k != Role.BASE_POSE}
        return RoleMap(chosen, roles.candidates)

    # ------------------------------------------------------------------ frames
    @property
    def frame_count(self) -> int | None:
        js = self.roles.get(Role.JOINT_STATES)
        return None if js is None or self.resample_hz else js.count

    def _timelines(self) -> dict[str, Timeline]:
        widths = {
            Role.BASE_POSE: ({"position": 3, "quat": 4}, ("quat",)),
            Role.BASE_TWIST: ({"linear": 3, "angular": 3}, ()),
            Role.IMU: ({"quat": 4, "gyro": 3, "acc": 3}, ("quat",)),
        }
        out: dict[str, Timeline] = {}
        n = self.model.n_joints
        js = self.roles.chosen[Role.JOINT_STATES]
        out[Role.JOINT_STATES] = Timeline(js.name, {"q": n, "v": n, "tau": n}, self.source)
        for role, topic in self.roles.chosen.items():
            kind = role.split(":", 1)[0]
            if role in widths:
                w, quats = widths[role]  # type: ignore[index]
                out[role] = Timeline(topic.name, w, self.source, quaternions=quats)
            elif kind == Role.WRENCH:
                out[role] = Timeline(topic.name, {"force": 3, "torque": 3}, self.source)
            elif kind == Role.CONTACT:
                out[role] = Timeline(topic.name, {"flag": 1}, self.source, hold=True)
        return out

    def batches(self, batch_frames: int) -> Iterator[MeasuredFrames]:
        """The frames, ``batch_frames`` per batch (the last one shorter), in time order."""
        if isinstance(batch_frames, bool) or not isinstance(batch_frames, int) or batch_frames < 1:
            raise InputError(f"batch_frames must be a positive int, got {batch_frames!r}")
        return _Stream(self, batch_frames).run()

    def events(self) -> list[Event]:
        return list(self._events)

    def close(self) -> None:
        self.bag.close()

    def __enter__(self) -> RosLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class _Stream:
    """One pass over a :class:`RosLog`: decode, align, hand on batches (see the module docstring)."""

    def __init__(self, log: RosLog, batch_frames: int) -> None:
        self.log, self.batch_frames = log, batch_frames
        self.timelines = log._timelines()
        roles = log.roles
        js = roles.chosen[Role.JOINT_STATES]
        self.joints = JointStateExtractor({n: i for i, n in enumerate(log.model.joint_names)}, log.model.n_joints)
        self.by_topic: dict[str, list[tuple[str, Any]]] = {}
        for role, topic in roles.chosen.items():
            if role not in self.timelines:
                continue
            ex = extractor(role, topic.msgtype, base_link=getattr(log, "pose_child", log.info.root_link),
                           joints=self.joints if role == Role.JOINT_STATES else None)
            self.by_topic.setdefault(topic.name, []).append((role, ex))
        self.decoders = {t: log.bag.decoder(t) for t in self.by_topic}
        self.pending: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in self.by_topic}
        self.js_topic = js.name
        self.ready: list[MeasuredFrames] = []
        self.next_frame_t: int | None = None  # resampling: the next grid stamp
        self.dropped = 0
        self.held = 0

    def run(self) -> Iterator[MeasuredFrames]:
        limit = 4 * self.batch_frames
        for topic, t, raw in self.log.bag.messages(list(self.by_topic)):
            times, raws = self.pending[topic]
            times.append(t)
            raws.append(raw)
            if len(self.pending[self.js_topic][1]) >= self.batch_frames or len(raws) >= limit:
                yield from self._flush(ended=False)
        yield from self._flush(ended=True)
        if self.ready:
            yield self._merge(self.ready)
        self.log.setup_frames = {r: tl.frame for r, tl in self.timelines.items()}  # type: ignore[attr-defined]
        self.log.dropped_frames = self.dropped  # type: ignore[attr-defined]

    def _flush(self, ended: bool) -> Iterator[MeasuredFrames]:
        for topic, (times, raws) in self.pending.items():
            if not raws:
                continue
            groups = self.decoders[topic].decode(raws)
            log_t = np.asarray(times, dtype=np.int64)
            for role, ex in self.by_topic[topic]:
                self.timelines[role].extend(ex(groups, log_t))
            times.clear()
            raws.clear()
        frames = self._aligned(ended)
        if frames is not None:
            self.ready.append(frames)
        while sum(f.n_frames for f in self.ready) >= self.batch_frames:
            merged = self._merge(self.ready)
            head, tail = _split(merged, self.batch_frames)
            self.ready = [tail] if tail.n_frames else []
            yield head

    def _frame_stamps(self, js: Timeline, upto: int) -> np.ndarray:
        t = js.samples.t_ns
        if not self.log.resample_hz:
            return t[t <= upto]
        step = round(1e9 / self.log.resample_hz)
        if self.next_frame_t is None:
            self.next_frame_t = int(t[0]) if len(t) else None
        if self.next_frame_t is None or upto < self.next_frame_t:
            return np.zeros(0, np.int64)
        return np.arange(self.next_frame_t, upto + 1, step, dtype=np.int64)

    def _aligned(self, ended: bool) -> MeasuredFrames | None:
        """The frames every needed role covers, aligned; the joint states taken up to them."""
        js = self.timelines[Role.JOINT_STATES]
        others = {r: tl for r, tl in self.timelines.items() if r != Role.JOINT_STATES}
        if js.last_t is None or (any(tl.last_t is None for tl in others.values()) and not ended):
            return None
        ends = [tl.last_t for tl in others.values() if tl.last_t is not None]
        upto = min([js.last_t, *ends])
        t = self._frame_stamps(js, upto)
        if not len(t):
            return None
        starts = [tl.first_t for tl in others.values() if tl.first_t is not None]
        if any(tl.last_t is None for tl in others.values()):  # a role with no sample at all: nothing to align
            self.dropped += len(t)
            js.drop_before(int(t[-1]) + 1)
            return None
        keep = t >= max(starts, default=t[0])
        self.dropped += int((~keep).sum())
        values = self._joint_values(js, t)
        aligned = {r: tl.at(t) for r, tl in others.items()}
        if self.log.resample_hz:
            self.next_frame_t = int(t[-1]) + round(1e9 / self.log.resample_hz)
        for tl in self.timelines.values():
            tl.drop_before(int(t[-1]))
        if not self.log.resample_hz:
            js.samples = js.samples.take(np.flatnonzero(js.samples.t_ns > t[-1]))
        idx = np.flatnonzero(keep)
        if not idx.size:
            return None
        return self._frames(t[idx], {k: v[idx] for k, v in values.items()},
                            {r: {k: v[idx] for k, v in a.items()} for r, a in aligned.items()})

    def _joint_values(self, js: Timeline, t: np.ndarray) -> dict[str, np.ndarray]:
        if self.log.resample_hz:
            return js.at(t)
        s = js.samples.take(np.flatnonzero(js.samples.t_ns <= t[-1]))
        out = {}
        for k, v in s.values.items():  # a joint a message lacks: the last value before it
            if np.isnan(v).any():
                self.held += int(np.isnan(v).sum())
                v = _hold(v, getattr(self, f"_last_{k}", None))
            setattr(self, f"_last_{k}", v[-1].copy())
            out[k] = v
        return out

    def _frames(self, t: np.ndarray, joints: dict[str, np.ndarray],
                aligned: Mapping[str, Mapping[str, np.ndarray]]) -> MeasuredFrames:
        log = self.log
        setup = log.setup
        q = joints["q"]
        if np.isnan(q).any():
            j = log.model.joint_names[int(np.argmax(np.isnan(q).any(axis=0)))]
            raise LogFormatError(f"{log.source}: joint {j!r} has no position in {self.js_topic} at t_ns={int(t[0])}")
        pose = aligned.get(Role.BASE_POSE)
        twist = aligned.get(Role.BASE_TWIST)
        imu = aligned.get(Role.IMU)
        pos, quat = (None, None) if pose is None else self._pose(pose)
        lin, ang = (None, None) if twist is None or quat is None else self._twist(twist, quat)
        iq, gyro, acc = (None, None, None) if imu is None else self._imu(imu)
        F, nf = len(t), len(log.feet)
        wrench = flags = None
        if any(r.startswith(f"{Role.WRENCH}:") for r in aligned):
            wrench = np.full((F, nf, 6), np.nan)
        if any(r.startswith(f"{Role.CONTACT}:") for r in aligned):
            flags = np.full((F, nf), np.nan)
        for i, foot in enumerate(log.feet):
            w = aligned.get(f"{Role.WRENCH}:{foot.name}")
            if w is not None and wrench is not None:
                wrench[:, i] = np.concatenate([w["force"], w["torque"]], axis=1)
            c = aligned.get(f"{Role.CONTACT}:{foot.name}")
            if c is not None and flags is not None:
                flags[:, i] = c["flag"][:, 0]
        return MeasuredFrames(t.astype(np.int64), q, joints["v"] if setup.has_velocity else None,
                              joints["tau"] if setup.has_effort else None, pos, quat, lin, ang, iq, gyro, acc, wrench,
                              flags)

    def _pose(self, pose: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        child = getattr(self.log, "pose_child", self.log.info.root_link)
        pos, quat = pose["position"], pose["quat"]
        if child != self.log.info.root_link:  # T_world_base = T_world_child T_child_base
            X = _rigid(self.log.model, child)
            assert X is not None
            inv = X.inverse()
            R = _rotations(quat)
            pos = pos + np.einsum("fij,j->fi", R, inv.translation)
            quat = _quat_mul(quat, np.asarray(pin.Quaternion(inv.rotation).coeffs())[None, :])
        return pos, quat

    def _twist(self, twist: Mapping[str, np.ndarray], quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        frame = self.timelines[Role.BASE_TWIST].frame.strip("/")
        lin, ang = twist["linear"], twist["angular"]
        X = _rigid(self.log.model, frame) if frame else None
        if frame == self.log.info.root_link or (X is None and frame in ("", self.log.info.root_link)):
            return lin, ang
        if X is not None:  # a frame on the base: rotate, and move the linear velocity to the base origin
            ang_b = ang @ X.rotation.T
            return lin @ X.rotation.T - np.cross(ang_b, X.translation), ang_b
        R = _rotations(quat)  # a world frame (odom, map): into the base frame
        return np.einsum("fji,fj->fi", R, lin), np.einsum("fji,fj->fi", R, ang)

    def _imu(self, imu: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        frame = self.timelines[Role.IMU].frame.strip("/")
        X = _rigid(self.log.model, frame)
        quat, gyro, acc = imu["quat"], imu["gyro"], imu["acc"]
        if X is None or frame == self.log.info.root_link:
            return quat, gyro, acc
        R = X.rotation  # base <- imu
        q_ib = np.asarray(pin.Quaternion(R.T).coeffs())[None, :]
        return _quat_mul(quat, q_ib), gyro @ R.T, acc @ R.T

    @staticmethod
    def _merge(parts: list[MeasuredFrames]) -> MeasuredFrames:
        if len(parts) == 1:
            return parts[0]
        fields = {}
        for name in MeasuredFrames.__dataclass_fields__:
            vals = [getattr(p, name) for p in parts]
            fields[name] = None if vals[0] is None else np.concatenate(vals)
        return MeasuredFrames(**fields)  # type: ignore[arg-type]


def _split(f: MeasuredFrames, k: int) -> tuple[MeasuredFrames, MeasuredFrames]:
    head, tail = {}, {}
    for name in MeasuredFrames.__dataclass_fields__:
        v = getattr(f, name)
        head[name] = None if v is None else v[:k]
        tail[name] = None if v is None else v[k:]
    return MeasuredFrames(**head), MeasuredFrames(**tail)  # type: ignore[arg-type]


def _hold(v: np.ndarray, last: np.ndarray | None) -> np.ndarray:
    """NaN entries replaced by the last finite value before them (``last``: the value before the first row)."""
    v = v.copy()
    prev = last
    for i in range(len(v)):
        bad = np.isnan(v[i])
        if bad.any() and prev is not None:
            v[i, bad] = prev[bad]
        prev = v[i]
    return v


def _rotations(quat: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotation matrices of quaternions ``(F, 4)`` xyzw."""
    x, y, z, w = quat.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions xyzw (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)

