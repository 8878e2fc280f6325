"""A recording as a robot's log: standard ROS topics only, written with ``rosbags`` (no ROS install).

What a real robot's log holds, from an fbid log (:func:`export_fbid_log`) or any arrays (:func:`write_standard_log`):

    /joint_states        sensor_msgs/msg/JointState   position (rad), velocity (rad/s), effort (N m), by name
    /tf                  tf2_msgs/msg/TFMessage       odom -> base link (every ``pose_every``-th frame)
    /imu                 sensor_msgs/msg/Imu          orientation, angular velocity (base frame), proper
                                                      acceleration R^T (pdd + g) (base frame, REP 145)
    /robot_description   std_msgs/msg/String          the URDF, once

Formats (:data:`FORMATS`): ``ros2-mcap`` (one ``.mcap`` file, what ``ros2 bag record -s mcap`` writes inside its
folder), ``rosbag2-sqlite3`` and ``rosbag2-mcap`` (rosbag2 folders with ``metadata.yaml``), ``ros1`` (a ``.bag``).
No ``/fbid/*`` topic, no contact flags, no desired accelerations: what ``fbid replay`` must recover from a robot.

Realism options: seeded Gaussian noise on the measurements (:class:`ExportNoise`), dropped joint-state frames
(uneven stamps), the pose at a lower rate than the joints (interpolated by the reader), joint names in another
order than the URDF's, wall-clock-like stamps (``time_offset_ns``) with the bag's receive time a little after the
header stamp.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["EPOCH_NS", "FORMATS", "ExportNoise", "StandardTopics", "export_fbid_log", "standard_topics_of_log",
           "write_standard_log"]

FORMATS = ("ros2-mcap", "rosbag2-sqlite3", "rosbag2-mcap", "ros1")
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # stamps like a robot's wall clock (2023-11-14)
RECEIVE_LATENCY_NS = 150_000  # the bag's receive time after the header stamp
GRAVITY_MPS2 = 9.81
ODOM_FRAME = "odom"


@dataclass(frozen=True)
class ExportNoise:
    """Seeded zero-mean Gaussian noise (standard deviations) added to what a robot measures."""

    q_rad: float = 0.0  # joint positions
    v_radps: float = 0.0  # joint velocities
    tau_Nm: float = 0.0  # joint efforts
    base_position_m: float = 0.0  # the pose's position (motion capture, state estimator)
    base_rotation_rad: float = 0.0  # the pose's and the IMU's orientation (a random rotation vector per frame)
    gyro_radps: float = 0.0  # the IMU's angular velocity
    seed: int = 0

    def describe(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items() if k != "seed" and v}


@dataclass(frozen=True)
class StandardTopics:
    """What is exported, Pinocchio order: ``t_ns (F,)``, ``q (F, 7 + n)`` (base xyz world, quaternion xyzw,
    joints), ``v (F, 6 + n)`` (base linear, angular in the base frame, joints), ``tau (F, n)`` N m."""

    t_ns: np.ndarray
    joint_names: tuple[str, ...]
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray | None
    urdf: str
    base_link: str


def _rotate(quat_xyzw: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``R(quat) vec`` for ``(F, 4)`` and ``(F, 3)``."""
    x, y, z, w = quat_xyzw.T
    u = np.stack([x, y, z], axis=1)
    t = 2.0 * np.cross(u, vec)
    return vec + w[:, None] * t + np.cross(u, t)


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=1)


def _small_rotations(rng: np.random.Generator, sigma: float, n: int) -> np.ndarray:
    """Quaternions (xyzw) of random rotation vectors with ``sigma`` rad per axis."""
    r = rng.normal(scale=sigma, size=(n, 3))
    angle = np.linalg.norm(r, axis=1)
    half = 0.5 * angle
    axis = r / np.where(angle > 0, angle, 1.0)[:, None]
    return np.concatenate([axis * np.sin(half)[:, None], np.cos(half)[:, None]], axis=1)


def _imu(data: StandardTopics) -> tuple[np.ndarray, np.ndarray]:
    """IMU angular velocity (base frame) and proper acceleration ``R^T (pdd + g z)`` (base frame), ``(F, 3)``."""
    quat = data.q[:, 3:7]
    vel_world = _rotate(quat, data.v[:, 0:3])
    t_s = (data.t_ns - data.t_ns[0]) * 1e-9
    acc_world = np.gradient(vel_world, t_s, axis=0) if len(t_s) > 1 else np.zeros_like(vel_world)
    acc_world[:, 2] += GRAVITY_MPS2
    conj = quat * np.array([-1.0, -1.0, -1.0, 1.0])
    return data.v[:, 3:6].copy(), _rotate(conj, acc_world)


class _Bag:
    """One output bag of the chosen format: connections, messages, close."""

    def __init__(self, path: Path, fmt: str) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path, self.fmt = path, fmt
        self.ros1 = fmt == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:  # the Noetic store has no tf2_msgs
            from rosbags.typesys import get_types_from_msg

            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                   "tf2_msgs/msg/TFMessage"))
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if self.ros1:
            from rosbags.rosbag1 import Writer as Writer1

            self.writer: Any = Writer1(path)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            target = path
            if fmt == "ros2-mcap":  # a single .mcap file: written as a rosbag2 folder, the file moved out
                self._tmp = tempfile.TemporaryDirectory(prefix="fbid_export_", dir=path.parent)
                target = Path(self._tmp.name) / "bag"
            plugin = StoragePlugin.SQLITE3 if fmt == "rosbag2-sqlite3" else StoragePlugin.MCAP
            self.writer = Writer2(target, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, Any] = {}
        self.seq = 0

    def connect(self, topic: str, msgtype: str) -> None:
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        t = self.store.types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                             nanosec=int(stamp_ns % 1_000_000_000))
        H = self.store.types["std_msgs/msg/Header"]
        if self.ros1:
            self.seq += 1
            return H(seq=self.seq, stamp=t, frame_id=frame_id)
        return H(stamp=t, frame_id=frame_id)

    def write(self, topic: str, bag_time_ns: int, message: Any) -> None:
        conn = self.connections[topic]
        typ = conn.msgtype
        raw = self.store.serialize_ros1(message, typ) if self.ros1 else self.store.serialize_cdr(message, typ)
        self.writer.write(conn, int(bag_time_ns), raw)

    def close(self) -> None:
        self.writer.close()
        if self._tmp is not None:
            files = sorted((Path(self._tmp.name) / "bag").glob("*.mcap"))
            shutil.move(str(files[0]), self.path)
            self._tmp.cleanup()

    def abort(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()


def _noisy(data: StandardTopics, noise: ExportNoise | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                                                     np.ndarray, np.ndarray]:
    """Measured q, v, tau, IMU gyro and orientation with the noise added (seeded)."""
    q, v = data.q.copy(), data.v.copy()
    tau = None if data.tau is None else data.tau.copy()
    gyro, _ = _imu(data)
    imu_quat = q[:, 3:7].copy()
    if noise is None:
        return q, v, tau, gyro, imu_quat
    rng = np.random.default_rng(noise.seed)
    F, n = len(q), len(data.joint_names)
    q[:, 7:] += rng.normal(scale=noise.q_rad, size=(F, n)) if noise.q_rad else 0.0
    v[:, 6:] += rng.normal(scale=noise.v_radps, size=(F, n)) if noise.v_radps else 0.0
    if tau is not None and noise.tau_Nm:
        tau += rng.normal(scale=noise.tau_Nm, size=(F, n))
    if noise.base_position_m:
        q[:, 0:3] += rng.normal(scale=noise.base_position_m, size=(F, 3))
    if noise.base_rotation_rad:
        q[:, 3:7] = _quat_multiply(q[:, 3:7], _small_rotations(rng, noise.base_rotation_rad, F))
        imu_quat = _quat_multiply(imu_quat, _small_rotations(rng, noise.base_rotation_rad, F))
    if noise.gyro_radps:
        gyro = gyro + rng.normal(scale=noise.gyro_radps, size=(F, 3))
    return q, v, tau, gyro, imu_quat


def write_standard_log(path: str | Path, data: StandardTopics, fmt: str, *, noise: ExportNoise | None = None,
                       pose_every: int = 1, drop_fraction: float = 0.0, imu: bool = True, pose: bool = True,
                       efforts: bool = True, joint_states: bool = True, name_order: Sequence[str] | None = None,
                       time_offset_ns: int = EPOCH_NS, seed: int = 0,
                       header_stamps_ns: np.ndarray | None = None) -> Path:
    """Write ``data`` as a robot's log at ``path`` (see the module docstring); returns the path.

    ``drop_fraction`` of the joint-state frames (and their IMU messages) are left out at random (uneven stamps);
    ``name_order``: the joint order of ``/joint_states`` (default: reversed model order); ``header_stamps_ns``:
    other header stamps than ``data.t_ns`` (the bag's receive times stay ``data.t_ns``: a clock going backwards).
    Refuses an existing path.
    """
    path = Path(path)
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    if path.exists():
        raise FileExistsError(f"{path} exists")
    q, v, tau, gyro, imu_quat = _noisy(data, noise)
    _, proper_acc = _imu(data)
    keep = np.ones(len(data.t_ns), dtype=bool)
    if drop_fraction > 0:
        rng = np.random.default_rng(seed)
        keep[1:-1] = rng.random(len(keep) - 2) >= drop_fraction
    names = list(name_order) if name_order is not None else list(reversed(data.joint_names))
    cols = [data.joint_names.index(j) for j in names]
    bag = _Bag(path, fmt)
    try:
        _write_messages(bag, data, q, v, tau if efforts else None, gyro, imu_quat, proper_acc, keep, names, cols,
                        pose_every, (joint_states, imu, pose), time_offset_ns,
                        data.t_ns if header_stamps_ns is None else np.asarray(header_stamps_ns))
        bag.close()
    except BaseException:
        bag.abort()
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
        raise
    return path


def _write_messages(bag: _Bag, data: StandardTopics, q: np.ndarray, v: np.ndarray, tau: np.ndarray | None,
                    gyro: np.ndarray, imu_quat: np.ndarray, proper_acc: np.ndarray, keep: np.ndarray,
                    names: list[str], cols: list[int], pose_every: int, which: tuple[bool, bool, bool],
                    time_offset_ns: int, stamps_ns: np.ndarray) -> None:
    T = bag.store.types
    joint_states, imu, pose = which
    bag.connect("/robot_description", "std_msgs/msg/String")
    if joint_states:
        bag.connect("/joint_states", "sensor_msgs/msg/JointState")
    if pose:
        bag.connect("/tf", "tf2_msgs/msg/TFMessage")
    if imu:
        bag.connect("/imu", "sensor_msgs/msg/Imu")
    t0 = int(data.t_ns[0]) + time_offset_ns
    bag.write("/robot_description", t0, T["std_msgs/msg/String"](data=data.urdf))
    V3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    empty = np.zeros(0)
    cov = np.zeros(9)
    for k in range(len(data.t_ns)):
        stamp = int(stamps_ns[k]) + time_offset_ns
        received = int(data.t_ns[k]) + time_offset_ns + RECEIVE_LATENCY_NS
        if keep[k] and joint_states:
            bag.write("/joint_states", received, T["sensor_msgs/msg/JointState"](
                header=bag.header(stamp, ""), name=names, position=q[k, 7:][cols].copy(),
                velocity=v[k, 6:][cols].copy(), effort=tau[k][cols].copy() if tau is not None else empty))
        if keep[k] and imu:
            x, y, z, w = imu_quat[k]
            bag.write("/imu", received, T["sensor_msgs/msg/Imu"](
                header=bag.header(stamp, data.base_link), orientation=Quat(x=x, y=y, z=z, w=w),
                orientation_covariance=cov, angular_velocity=V3(x=gyro[k, 0], y=gyro[k, 1], z=gyro[k, 2]),
                angular_velocity_covariance=cov,
                linear_acceleration=V3(x=proper_acc[k, 0], y=proper_acc[k, 1], z=proper_acc[k, 2]),
                linear_acceleration_covariance=cov))
        if pose and k % pose_every == 0:
            x, y, z, w = q[k, 3:7]
            tf = T["geometry_msgs/msg/TransformStamped"](
                header=bag.header(stamp, ODOM_FRAME), child_frame_id=data.base_link,
                transform=T["geometry_msgs/msg/Transform"](translation=V3(x=q[k, 0], y=q[k, 1], z=q[k, 2]),
                                                           rotation=Quat(x=x, y=y, z=z, w=w)))
            bag.write("/tf", received, T["tf2_msgs/msg/TFMessage"](transforms=[tf]))


def standard_topics_of_log(log: str | Path) -> StandardTopics:
    """The measured arrays of an fbid log (``/fbid/control``: q, v, applied tau) and its URDF."""
    from pipeline import open_log

    with open_log(log) as reader:
        c = reader.read_control()
        h = reader.header
        return StandardTopics(c.t_ns.astype(np.int64), tuple(h.joint_names), c.q, c.v, c.tau, reader.urdf,
                              h.base_link)


def export_fbid_log(log: str | Path, path: str | Path, fmt: str, **options: Any) -> Path:
    """An fbid log's reduced copy with standard messages only (:func:`write_standard_log`'s options)."""
    return write_standard_log(path, standard_topics_of_log(log), fmt, **options)
