"""Which topic of a robot's log plays which role, found by message type and the usual names.

Roles (:class:`Role`) and the message types that can fill them::

    joint_states        sensor_msgs/msg/JointState                       positions, velocities, efforts by name
    base_pose           nav_msgs/msg/Odometry, tf2_msgs/msg/TFMessage (the base link as a child frame),
                        geometry_msgs/msg/PoseStamped, geometry_msgs/msg/PoseWithCovarianceStamped
    base_twist          nav_msgs/msg/Odometry, geometry_msgs/msg/TwistStamped, .../TwistWithCovarianceStamped
    imu                 sensor_msgs/msg/Imu
    robot_description   std_msgs/msg/String                              the URDF
    wrench:<foot>       geometry_msgs/msg/WrenchStamped                  a force/torque sensor of a foot
    contact:<foot>      std_msgs/msg/Bool                                a foot's contact flag

Among the topics of a role's types the choice prefers the usual names (``/joint_states``, ``/odom``, ``/tf``,
``/imu``, ``/robot_description``) and avoids commands (``desired``, ``command``, ``cmd``, ``target``, ``reference``,
``setpoint``); a foot's wrench or contact topic is the one whose name contains the foot's name. ``--topic
ROLE=NAME`` (:func:`parse_topic_overrides`) chooses instead; a name the log lacks, or of a type the role cannot
use, is a :class:`~pipeline.errors.LogFormatError` listing what the log has.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from ...errors import InputError, LogFormatError
from .bag import TopicInfo

__all__ = ["ROLE_TYPES", "Role", "RoleMap", "find_roles", "parse_topic_overrides"]


class Role(StrEnum):
    JOINT_STATES = "joint_states"
    BASE_POSE = "base_pose"
    BASE_TWIST = "base_twist"
    IMU = "imu"
    ROBOT_DESCRIPTION = "robot_description"
    WRENCH = "wrench"  # per foot: wrench:<foot>
    CONTACT = "contact"  # per foot: contact:<foot>


JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST_COV = "geometry_msgs/msg/TwistWithCovarianceStamped"
IMU = "sensor_msgs/msg/Imu"
STRING = "std_msgs/msg/String"
WRENCH = "geometry_msgs/msg/WrenchStamped"
BOOL = "std_msgs/msg/Bool"

#: The message types each role accepts, in order of preference.
ROLE_TYPES: dict[Role, tuple[str, ...]] = {
    Role.JOINT_STATES: (JOINT_STATE,),
    Role.BASE_POSE: (ODOMETRY, TF, POSE_STAMPED, POSE_COV),
    Role.BASE_TWIST: (ODOMETRY, TWIST_STAMPED, TWIST_COV),
    Role.IMU: (IMU,),
    Role.ROBOT_DESCRIPTION: (STRING,),
    Role.WRENCH: (WRENCH,),
    Role.CONTACT: (BOOL,),
}
_USUAL = {
    Role.JOINT_STATES: ("joint_states",),
    Role.BASE_POSE: ("odom", "odometry", "state_estimat", "tf", "pose", "mocap", "vrpn", "vicon"),
    Role.BASE_TWIST: ("odom", "odometry", "state_estimat", "twist", "velocity"),
    Role.IMU: ("imu",),
    Role.ROBOT_DESCRIPTION: ("robot_description",),
}
_COMMAND = re.compile(r"desired|command|cmd|target|reference|setpoint|goal|_ref\b", re.IGNORECASE)
_PER_FOOT = (Role.WRENCH, Role.CONTACT)


def parse_topic_overrides(items: Sequence[str]) -> dict[str, str]:
    """``ROLE=NAME`` pairs (``--topic``) as a dict; :class:`InputError` naming the valid roles otherwise."""
    out: dict[str, str] = {}
    valid = [r.value for r in Role if r not in _PER_FOOT] + ["wrench:<foot>", "contact:<foot>"]
    for item in items:
        role, sep, name = item.partition("=")
        kind = role.split(":", 1)[0]
        per_foot = kind in (Role.WRENCH, Role.CONTACT)
        if not sep or not name or kind not in {r.value for r in Role} or (per_foot != (":" in role)):
            raise InputError(f"--topic takes ROLE=NAME with ROLE one of {', '.join(valid)}; got {item!r}")
        out[role] = name
    return out


@dataclass(frozen=True)
class RoleMap:
    """The topic chosen for each role (``chosen[role]``; per-foot roles as ``wrench:<foot>``), with its type;
    ``candidates[role]``: every topic of the role's types (for ``fbid inspect``)."""

    chosen: Mapping[str, TopicInfo] = field(default_factory=dict)
    candidates: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def get(self, role: str) -> TopicInfo | None:
        return self.chosen.get(role)

    def topics(self) -> tuple[str, ...]:
        """The chosen topics, each once."""
        return tuple(dict.fromkeys(t.name for t in self.chosen.values()))


def _score(role: Role, topic: TopicInfo) -> tuple[int, int, int, str]:
    """Lower is better: no command word, a usual name, the preferred type, then by name."""
    name = topic.name.lower()
    usual = _USUAL.get(role, ())
    rank = next((i for i, u in enumerate(usual) if u in name), len(usual))
    return (int(bool(_COMMAND.search(name))), rank, ROLE_TYPES[role].index(topic.msgtype), topic.name)


def _foot_topics(topics: Mapping[str, TopicInfo], role: Role, feet: Sequence[str]) -> dict[str, TopicInfo]:
    out: dict[str, TopicInfo] = {}
    for foot in feet:
        matches = sorted((t for t in topics.values() if t.msgtype in ROLE_TYPES[role]
                          and foot.lower() in t.name.lower()), key=lambda t: (len(t.name), t.name))
        if matches:
            out[f"{role}:{foot}"] = matches[0]
    return out


def find_roles(topics: Mapping[str, TopicInfo], source: str, feet: Sequence[str] = (),
               overrides: Mapping[str, str] | None = None) -> RoleMap:
    """The topic of each role (see the module docstring); ``overrides`` from ``--topic``."""
    chosen: dict[str, TopicInfo] = {}
    candidates: dict[str, tuple[str, ...]] = {}
    for role in Role:
        if role in _PER_FOOT:
            continue
        cands = sorted((t for t in topics.values() if t.msgtype in ROLE_TYPES[role] and t.count > 0),
                       key=lambda t: _score(role, t))
        candidates[role] = tuple(t.name for t in cands)
        if cands:
            chosen[role] = cands[0]
    for role in _PER_FOOT:
        found = _foot_topics(topics, role, feet)
        chosen.update(found)
        for key, t in found.items():
            candidates[key] = (t.name,)
    for key, name in (overrides or {}).items():
        role = Role(key.split(":", 1)[0])
        if name not in topics:
            raise LogFormatError(f"{source}: --topic {key}={name}: the log has no topic {name!r}; it has "
                                 f"{sorted(topics)}")
        t = topics[name]
        if t.msgtype not in ROLE_TYPES[role]:
            raise LogFormatError(f"{source}: --topic {key}={name}: {name} is a {t.msgtype}; {role} takes "
                                 f"{', '.join(ROLE_TYPES[role])}")
        chosen[key] = t
    if Role.BASE_TWIST not in (overrides or {}) and Role.BASE_POSE in chosen:
        pose = chosen[Role.BASE_POSE]
        if pose.msgtype == ODOMETRY:  # an odometry's twist goes with its pose
            chosen[Role.BASE_TWIST] = pose
    return RoleMap(chosen, candidates)
