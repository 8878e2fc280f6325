"""The log schema, defined once: topics, message definitions, metadata keys and the run header.

A log is an MCAP file with ``ros2msg`` schemas and ``cdr`` messages (what Foxglove, PlotJuggler,
ros2 bag, rosbags and Rerun read). Per control frame (500 Hz typically) the recorder writes one
message on each of :data:`FRAME_TOPICS`; ground truth and events are optional and sparse. Every stamp
is simulated time in integer nanoseconds (``t_ns``): MCAP ``log_time`` = ``publish_time`` = the stamp,
and the message header carries the same instant as ``builtin_interfaces/Time`` (sec, nanosec).

Channels (:data:`CHANNELS`, in registration order)::

    /robot_description      std_msgs/msg/String          URDF text, once, at the first stamp
    /joint_states           sensor_msgs/msg/JointState   measured q, qd (joints), applied tau (N m)
    /joint_states/desired   sensor_msgs/msg/JointState   q_des, qd_des, tau_ff (N m)
    /tf                     tf2_msgs/msg/TFMessage       world -> base link: base position, quaternion
    /base/twist             geometry_msgs/msg/TwistStamped  base linear, angular velocity, base frame
    /fbid/control           fbid_msgs/msg/ControlFrame   everything replay needs (q, v, qdd_des, ...)
    /fbid/contact_truth     fbid_msgs/msg/ContactTruth   simulator ground truth per point (optional)
    /fbid/events            fbid_msgs/msg/Event          contact switches, pushes, falls, ...

and the standard messages viewers read (Foxglove, RViz, PlotJuggler, ``rerun mcap convert``)::

    /tf                     (above) also every moving joint's parent -> child link, as robot_state_publisher
    /tf_static              tf2_msgs/msg/TFMessage       fixed joints and the feet's wrench frames, once (latched)
    /rosout                 rcl_interfaces/msg/Log       every event, at its stamp
    /fbid/wrench/<source>/<foot>  geometry_msgs/msg/WrenchStamped  per control frame, in the foot's wrench frame:
                            truth (simulator), pred (the controller's eq-17 prediction, feedforward controllers)
    /fbid/wrench_markers/<source> visualization_msgs/msg/MarkerArray  the same forces as arrows (3D panels)

``fbid replay --mcap OUT.mcap`` writes its results under :data:`REPLAY_NAMESPACE` (:func:`wrench_topic`).

Run parameters are one MCAP metadata record named :data:`METADATA_NAME` with string values (JSON for
nested ones), keys :class:`MetaKey`; :class:`LogHeader` is its typed, validated form. The URDF is also
the attachment :data:`URDF_ATTACHMENT`.

Vector conventions (Pinocchio's, DESIGN.md section 2)::

    q = [base xyz (world, m), base quaternion x y z w, joints (rad)]   # (nq,) = (7 + n,)
    v = [base linear, base angular (both base frame), joints]        # (nv,) = (6 + n,)
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from ..errors import InputError, LogFormatError, ModelError, ModelMismatchError, UnknownNameError
from ..robot.spec import RobotSpec
from .msgdefs import HEADER as _HEADER
from .msgdefs import LATCHED_QOS, LOG, MARKER_ARRAY, WRENCH_STAMPED, MessageDefinition
from .msgdefs import QUATERNION as _QUATERNION
from .msgdefs import TIME as _TIME
from .msgdefs import TRANSFORM as _TRANSFORM
from .msgdefs import TRANSFORM_STAMPED as _TRANSFORM_STAMPED
from .msgdefs import TWIST as _TWIST
from .msgdefs import VECTOR3 as _VECTOR3
from .msgdefs import concatenate as _concatenate

__all__ = [
    "BASE_ANGULAR",
    "BASE_LINEAR",
    "BASE_POSITION",
    "BASE_QUATERNION_XYZW",
    "CHANNELS",
    "CONTACT_TRUTH",
    "CONTROL_FRAME",
    "EVENT",
    "EVENT_LOG_LEVELS",
    "FBID_NAMESPACE",
    "FRAME_TOPICS",
    "JOINT_STATE",
    "LATCHED_QOS",
    "LOG",
    "LOG_DEBUG",
    "LOG_ERROR",
    "LOG_FATAL",
    "LOG_INFO",
    "LOG_WARN",
    "MARKER_ARRAY",
    "MESSAGE_ENCODING",
    "METADATA_NAME",
    "PROFILE",
    "REPLAY_NAMESPACE",
    "SCHEMA_ENCODING",
    "SCHEMA_VERSION",
    "STRING",
    "TF_MESSAGE",
    "TWIST_STAMPED",
    "URDF_ATTACHMENT",
    "URDF_MEDIA_TYPE",
    "WORLD_FRAME",
    "WRENCH_STAMPED",
    "ChannelSpec",
    "EventKind",
    "LogHeader",
    "MessageDefinition",
    "MetaKey",
    "NamedSizes",
    "Topic",
    "ros_name",
    "wrench_markers_topic",
    "wrench_topic",
]

SCHEMA_VERSION = "1"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "fbid"
URDF_ATTACHMENT = "robot.urdf"
URDF_MEDIA_TYPE = "application/xml"
WORLD_FRAME = "world"

# The quaternion order and the base blocks of q and v, written once.
BASE_POSITION = slice(0, 3)  # q[0:3]: base origin in the world frame, m
BASE_QUATERNION_XYZW = slice(3, 7)  # q[3:7]: base orientation, x y z w (Pinocchio and geometry_msgs order)
BASE_LINEAR = slice(0, 3)  # v[0:3]: base linear velocity in the base frame, m/s
BASE_ANGULAR = slice(3, 6)  # v[3:6]: base angular velocity in the base frame, rad/s


class Topic(StrEnum):
    """Channel (topic) names."""

    ROBOT_DESCRIPTION = "/robot_description"
    JOINT_STATES = "/joint_states"
    JOINT_STATES_DESIRED = "/joint_states/desired"
    TF = "/tf"
    BASE_TWIST = "/base/twist"
    CONTROL = "/fbid/control"
    CONTACT_TRUTH = "/fbid/contact_truth"
    EVENTS = "/fbid/events"
    TF_STATIC = "/tf_static"
    ROSOUT = "/rosout"


class EventKind(StrEnum):
    """Event kinds the project writes; the ``kind`` field is free-form, these are the known ones."""

    CONTACT_SWITCH = "contact_switch"
    PUSH_START = "push_start"
    PUSH_END = "push_end"
    FALL = "fall"
    SLIP = "slip"
    STUMBLE = "stumble"
    END = "end"


#: ``rcl_interfaces/msg/Log`` levels of the event kinds (others: INFO).
LOG_DEBUG, LOG_INFO, LOG_WARN, LOG_ERROR, LOG_FATAL = 10, 20, 30, 40, 50
EVENT_LOG_LEVELS = {"fall": LOG_ERROR, "slip": LOG_WARN, "stumble": LOG_WARN, "interrupted": LOG_WARN}

FBID_NAMESPACE = "/fbid"  # the recorder's own topics
REPLAY_NAMESPACE = "/fbid/replay"  # fbid replay --mcap: results beside the input's topics, without collisions


def ros_name(token: str) -> str:
    """``token`` as one token of a ROS topic name (letters, digits, ``_``; not starting with a digit)."""
    out = "".join(ch if ch.isascii() and (ch.isalnum() or ch == "_") else "_" for ch in token)
    return out if out and not out[0].isdigit() else f"_{out}"


def wrench_topic(source: str, foot: str, namespace: str = FBID_NAMESPACE) -> str:
    """``<namespace>/wrench/<source>/<foot>``: the WrenchStamped topic of force source ``source`` (truth, pred,
    est, eq6, ...) at foot ``foot``."""
    return f"{namespace}/wrench/{ros_name(source)}/{ros_name(foot)}"


def wrench_markers_topic(source: str, namespace: str = FBID_NAMESPACE) -> str:
    """``<namespace>/wrench_markers/<source>``: the MarkerArray topic (one arrow per foot) of ``source``."""
    return f"{namespace}/wrench_markers/{ros_name(source)}"


class MetaKey(StrEnum):
    """Keys of the ``fbid`` metadata record (all values are strings; lists and dicts are JSON)."""

    SCHEMA_VERSION = "schema_version"
    ROBOT_SPEC = "robot_spec"  # JSON of RobotSpec.to_dict(), the URDF inline
    ROBOT_NAME = "robot_name"
    JOINT_NAMES = "joint_names"  # JSON list, Pinocchio order (the last n entries of v)
    CONTACT_NAMES = "contact_names"  # JSON list, the order of ControlFrame.contact_active
    TRUTH_POINT_NAMES = "truth_point_names"  # JSON list, the order of ContactTruth points
    SCENARIO = "scenario"
    CONTROLLER = "controller"
    SEED = "seed"
    CONTROL_DT_NS = "control_dt_ns"
    SIM_DT_NS = "sim_dt_ns"
    PARAMETERS = "parameters"  # JSON object: gains, weights, task parameters, mass scale, ground model


# ---------------------------------------------------------------------------------------------
# Message definitions (ros2msg text as ros2 bag writes it: the message, then each dependency
# after a line of 80 '=' and a "MSG: pkg/Name" line).
# ---------------------------------------------------------------------------------------------
STRING = MessageDefinition("std_msgs/msg/String", "string data\n")

JOINT_STATE = MessageDefinition(
    "sensor_msgs/msg/JointState",
    _concatenate(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
    ),
)

TF_MESSAGE = MessageDefinition(
    "tf2_msgs/msg/TFMessage",
    _concatenate(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped", _TRANSFORM_STAMPED),
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Transform", _TRANSFORM),
        ("geometry_msgs/Vector3", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
)

TWIST_STAMPED = MessageDefinition(
    "geometry_msgs/msg/TwistStamped",
    _concatenate(
        "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Twist", _TWIST),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
)

CONTROL_FRAME = MessageDefinition(
    "fbid_msgs/msg/ControlFrame",
    _concatenate(
        "# One control frame of the floating-base inverse-dynamics controller (Pinocchio order).\n"
        "builtin_interfaces/Time stamp\n"
        "float64[] q            # nq: base xyz (world), base quaternion x y z w, joints (Pinocchio order)\n"
        "float64[] v            # nv: base linear, base angular (base frame), joints\n"
        "float64[] qdd_des      # nv: desired accelerations used by the ID\n"
        "float64[] q_des        # n joints\n"
        "float64[] v_des        # n joints\n"
        "float64[] tau_ff       # n: feedforward (ID) torque, N m\n"
        "float64[] tau_fb       # n: feedback torque\n"
        "float64[] tau          # n: applied torque\n"
        "uint8[] contact_active # one per name of metadata contact_names: 1 = the controller's contact set\n",
        ("builtin_interfaces/Time", _TIME),
    ),
)

CONTACT_TRUTH = MessageDefinition(
    "fbid_msgs/msg/ContactTruth",
    _concatenate(
        "# Simulator ground truth per point of metadata truth_point_names.\n"
        "builtin_interfaces/Time stamp\n"
        "float64[] force        # 3 per point: force on the robot, world frame, N\n"
        "float64[] position     # 3 per point: world frame, m\n"
        "uint8[] in_contact     # one per point: 1 = touching\n",
        ("builtin_interfaces/Time", _TIME),
    ),
)

EVENT = MessageDefinition(
    "fbid_msgs/msg/Event",
    _concatenate(
        "# A discrete event: contact_switch, push_start, push_end, fall, slip, stumble, end (free-form).\n"
        "builtin_interfaces/Time stamp\n"
        "string kind\n"
        "string detail          # JSON object\n",
        ("builtin_interfaces/Time", _TIME),
    ),
)


@dataclass(frozen=True)
class ChannelSpec:
    """A channel of the log: topic, message type, and whether every log has it."""

    topic: Topic
    message: MessageDefinition
    required: bool = True
    latched: bool = False  # written once; rosbag2 QoS metadata LATCHED_QOS


CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec(Topic.ROBOT_DESCRIPTION, STRING, latched=True),
    ChannelSpec(Topic.JOINT_STATES, JOINT_STATE),
    ChannelSpec(Topic.JOINT_STATES_DESIRED, JOINT_STATE),
    ChannelSpec(Topic.TF, TF_MESSAGE),
    ChannelSpec(Topic.TF_STATIC, TF_MESSAGE, latched=True),
    ChannelSpec(Topic.BASE_TWIST, TWIST_STAMPED),
    ChannelSpec(Topic.CONTROL, CONTROL_FRAME),
    ChannelSpec(Topic.CONTACT_TRUTH, CONTACT_TRUTH, required=False),
    ChannelSpec(Topic.EVENTS, EVENT),
    ChannelSpec(Topic.ROSOUT, LOG),
)

# One message on each of these per control frame (LogWriter.write_frame).
FRAME_TOPICS: tuple[Topic, ...] = (
    Topic.JOINT_STATES,
    Topic.JOINT_STATES_DESIRED,
    Topic.TF,
    Topic.BASE_TWIST,
    Topic.CONTROL,
)

_MOVABLE_1DOF = ("revolute", "prismatic")
_MULTI_DOF = ("continuous", "planar", "floating")  # nq != nv or nv != 1: not representable in schema v1


# ---------------------------------------------------------------------------------------------
# The run header (metadata record ``fbid``)
# ---------------------------------------------------------------------------------------------
def _names(field_name: str, value: Sequence[str], *, allow_empty: bool) -> tuple[str, ...]:
    if isinstance(value, str):
        raise InputError(f"LogHeader.{field_name} must be a sequence of names, got the string {value!r}")
    names = tuple(value)
    for n in names:
        if not isinstance(n, str) or not n:
            raise InputError(f"LogHeader.{field_name}: every name must be a non-empty string, got {n!r}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"LogHeader.{field_name}: duplicate names {dup}")
    if not names and not allow_empty:
        raise InputError(f"LogHeader.{field_name} must not be empty")
    return names


def _urdf_structure(urdf_xml: str, robot: str) -> tuple[str, dict[str, str]]:
    """The root link and ``{joint name: type}`` of the non-fixed joints of a URDF."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as err:
        raise ModelError(f"robot {robot!r}: URDF is not valid XML: {err}") from err
    if root.tag != "robot":  # also keeps RobotModel.from_urdf from taking the text for a file name
        raise ModelError(f"robot {robot!r}: URDF root element is <{root.tag}>, not <robot>")
    links = [el.get("name", "") for el in root.findall("link")]
    children = set()
    joints: dict[str, str] = {}
    for el in root.findall("joint"):
        child = el.find("child")
        if child is not None:
            children.add(child.get("link", ""))
        kind = el.get("type", "")
        if kind != "fixed":
            joints[el.get("name", "")] = kind
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ModelError(f"robot {robot!r}: URDF must have exactly one root link, found {roots}")
    return roots[0], joints


class NamedSizes:
    """The sizes a log's name lists give (``joint_names``, ``contact_names``, ``truth_point_names``)."""

    joint_names: tuple[str, ...]
    contact_names: tuple[str, ...]
    truth_point_names: tuple[str, ...]

    @property
    def n_joints(self) -> int:
        """n: actuated joints."""
        return len(self.joint_names)

    @property
    def nq(self) -> int:
        return 7 + len(self.joint_names)

    @property
    def nv(self) -> int:
        return 6 + len(self.joint_names)

    @property
    def n_contacts(self) -> int:
        return len(self.contact_names)

    @property
    def n_truth_points(self) -> int:
        return len(self.truth_point_names)


@dataclass(frozen=True)
class LogHeader(NamedSizes):
    """Typed form of the ``fbid`` metadata record: what a log is about, validated when built.

    ``joint_names`` is the Pinocchio order of the joints (entries ``7:`` of q, ``6:`` of v) and must
    be exactly the movable joints of the spec's URDF; ``contact_names`` (the order of
    ``contact_active``) must be contacts of the spec (points or ``<foot>_frame``);
    ``truth_point_names`` names the simulator's ground-truth points (may be empty: a real robot has
    none). Times are integer nanoseconds of simulated time; ``parameters`` is any JSON object.
    """

    robot_spec: RobotSpec
    joint_names: tuple[str, ...]
    contact_names: tuple[str, ...]
    truth_point_names: tuple[str, ...]
    scenario: str
    controller: str
    seed: int
    control_dt_ns: int
    sim_dt_ns: int
    parameters: Mapping[str, Any] = field(default_factory=dict)
    base_link: str = field(init=False, compare=False)  # root link of the URDF: the /tf child frame

    def __post_init__(self) -> None:
        if not isinstance(self.robot_spec, RobotSpec):
            raise InputError(f"LogHeader.robot_spec must be a RobotSpec, got {type(self.robot_spec).__name__}")
        robot = self.robot_spec.name
        set_ = object.__setattr__
        set_(self, "joint_names", _names("joint_names", self.joint_names, allow_empty=False))
        set_(self, "contact_names", _names("contact_names", self.contact_names, allow_empty=True))
        set_(self, "truth_point_names", _names("truth_point_names", self.truth_point_names, allow_empty=True))

        self._check_robot(robot)

        for name in ("scenario", "controller"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise InputError(f"LogHeader.{name} must be a non-empty string, got {value!r}")
        for name in ("seed", "control_dt_ns", "sim_dt_ns"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputError(f"LogHeader.{name} must be an int, got {value!r}")
        for name in ("control_dt_ns", "sim_dt_ns"):
            if getattr(self, name) <= 0:
                raise InputError(f"LogHeader.{name} must be > 0 ns, got {getattr(self, name)}")

        if not isinstance(self.parameters, Mapping) or not all(isinstance(k, str) for k in self.parameters):
            raise InputError("LogHeader.parameters must be a mapping with string keys")
        try:
            # A copy through JSON: the stored header is exactly what the file will hold.
            params = json.loads(json.dumps(dict(self.parameters), allow_nan=False))
        except (TypeError, ValueError) as err:
            raise InputError(f"LogHeader.parameters must be JSON-serializable with finite numbers: {err}") from err
        set_(self, "parameters", params)

    def _check_robot(self, robot: str) -> None:
        """The joint names are the URDF's movable joints (all 1-DOF), the contact names contacts of the spec."""
        set_ = object.__setattr__
        base, urdf_joints = _urdf_structure(self.robot_spec.urdf_xml, robot)
        set_(self, "base_link", base)
        multi = sorted(n for n, kind in urdf_joints.items() if kind in _MULTI_DOF)
        if multi:
            raise ModelError(
                f"robot {robot!r}: joints {multi} are not 1-DOF revolute/prismatic; log schema "
                f"{SCHEMA_VERSION} stores nq = 7 + n"
            )
        missing = sorted(set(urdf_joints) - set(self.joint_names))
        unknown = sorted(set(self.joint_names) - set(urdf_joints))
        if missing or unknown:
            raise ModelMismatchError(
                f"LogHeader.joint_names do not match the movable joints of robot {robot!r}: "
                f"missing {missing}, not in the URDF {unknown}"
            )
        valid_contacts = [c.name for c in self.robot_spec.all_contacts]
        for name in self.contact_names:
            if name not in valid_contacts:
                raise UnknownNameError("contact", name, valid_contacts)

    # ------------------------------------------------------------------ sizes
    @property
    def robot_name(self) -> str:
        return self.robot_spec.name

    # ------------------------------------------------------------------ metadata record
    def to_metadata(self) -> dict[str, str]:
        """The string dict stored as the MCAP metadata record :data:`METADATA_NAME`."""
        meta = {
            MetaKey.SCHEMA_VERSION: SCHEMA_VERSION,
            MetaKey.ROBOT_SPEC: json.dumps(self.robot_spec.to_dict()),
            MetaKey.ROBOT_NAME: self.robot_name,
            MetaKey.JOINT_NAMES: json.dumps(list(self.joint_names)),
            MetaKey.CONTACT_NAMES: json.dumps(list(self.contact_names)),
            MetaKey.TRUTH_POINT_NAMES: json.dumps(list(self.truth_point_names)),
            MetaKey.SCENARIO: self.scenario,
            MetaKey.CONTROLLER: self.controller,
            MetaKey.SEED: str(self.seed),
            MetaKey.CONTROL_DT_NS: str(self.control_dt_ns),
            MetaKey.SIM_DT_NS: str(self.sim_dt_ns),
            MetaKey.PARAMETERS: json.dumps(self.parameters, allow_nan=False),
        }
        return {str(k): v for k, v in meta.items()}

    @classmethod
    def from_metadata(cls, data: Mapping[str, str], source: str = "log") -> LogHeader:
        """Parse and validate a metadata record; every problem is a :class:`LogFormatError` naming ``source``."""
        missing = [str(k) for k in MetaKey if k not in data]
        if missing:
            raise LogFormatError(
                f"{source}: metadata {METADATA_NAME!r} is missing the keys {missing}; it has {sorted(data)}"
            )
        version = data[MetaKey.SCHEMA_VERSION]
        if version != SCHEMA_VERSION:
            raise LogFormatError(
                f"{source}: log schema_version {version!r}; this reader reads schema_version {SCHEMA_VERSION!r}"
            )

        def js(key: MetaKey, kind: type) -> Any:
            try:
                value = json.loads(data[key])
            except json.JSONDecodeError as err:
                raise LogFormatError(f"{source}: metadata {str(key)!r} is not valid JSON: {err}") from err
            except RecursionError as err:  # hostile nesting ([[[[...): no traceback
                raise LogFormatError(f"{source}: metadata {str(key)!r} is JSON nested too deeply to read") from err
            if not isinstance(value, kind):
                raise LogFormatError(f"{source}: metadata {str(key)!r} must be a JSON {kind.__name__}")
            return value

        def integer(key: MetaKey) -> int:
            try:
                return int(data[key])
            except ValueError as err:
                raise LogFormatError(f"{source}: metadata {str(key)!r} must be an integer, got {data[key]!r}") from err

        try:
            spec = RobotSpec.from_dict(js(MetaKey.ROBOT_SPEC, dict))
            header = cls(
                robot_spec=spec,
                joint_names=tuple(js(MetaKey.JOINT_NAMES, list)),
                contact_names=tuple(js(MetaKey.CONTACT_NAMES, list)),
                truth_point_names=tuple(js(MetaKey.TRUTH_POINT_NAMES, list)),
                scenario=data[MetaKey.SCENARIO],
                controller=data[MetaKey.CONTROLLER],
                seed=integer(MetaKey.SEED),
                control_dt_ns=integer(MetaKey.CONTROL_DT_NS),
                sim_dt_ns=integer(MetaKey.SIM_DT_NS),
                parameters=js(MetaKey.PARAMETERS, dict),
            )
        except LogFormatError:
            raise
        except (InputError, ModelError) as err:
            raise LogFormatError(f"{source}: invalid metadata {METADATA_NAME!r}: {err}") from err
        if data[MetaKey.ROBOT_NAME] != spec.name:
            raise LogFormatError(
                f"{source}: metadata robot_name {data[MetaKey.ROBOT_NAME]!r} differs from the robot spec's name "
                f"{spec.name!r}"
            )
        return header
