"""ROS 2 message definitions as ``ros2 bag`` embeds them (``ros2msg``): the message, then each dependency after a line
of 80 ``=`` and a ``MSG: pkg/Name`` line. :class:`MessageDefinition` and the text fragments the log schema
(:mod:`.schema`) builds its messages from, and the standard messages viewers read besides the robot's state:
``geometry_msgs/msg/WrenchStamped`` (a foot's wrench), ``rcl_interfaces/msg/Log`` (events in a log panel) and
``visualization_msgs/msg/MarkerArray`` (force arrows in a 3D panel: Foxglove draws no WrenchStamped).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "HEADER",
    "LATCHED_QOS",
    "LOG",
    "MARKER_ARRAY",
    "QUATERNION",
    "TIME",
    "TRANSFORM",
    "TRANSFORM_STAMPED",
    "TWIST",
    "VECTOR3",
    "WRENCH_STAMPED",
    "MessageDefinition",
    "concatenate",
]

SEPARATOR = "=" * 80

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
TRANSFORM = "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
TWIST = "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
WRENCH = "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
COLOR = "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n"
DURATION = "int32 sec\nuint32 nanosec\n"


def concatenate(main: str, *deps: tuple[str, str]) -> str:
    """``main`` and its dependencies ``(pkg/Name, text)`` in the ``ros2 bag`` layout."""
    parts = [main]
    for name, text in deps:
        parts.append(f"{SEPARATOR}\nMSG: {name}\n{text}")
    return "\n".join(parts)


@dataclass(frozen=True)
class MessageDefinition:
    """A message type: its name (``pkg/msg/Name``) and concatenated ``ros2msg`` definition text."""

    name: str
    text: str

    @property
    def data(self) -> bytes:
        """The MCAP Schema record's data: the definition text, UTF-8."""
        return self.text.encode()


WRENCH_STAMPED = MessageDefinition(
    "geometry_msgs/msg/WrenchStamped",
    concatenate(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Wrench", WRENCH),
        ("geometry_msgs/Vector3", VECTOR3),
    ),
)

LOG = MessageDefinition(
    "rcl_interfaces/msg/Log",
    concatenate(
        "uint8 DEBUG=10\nuint8 INFO=20\nuint8 WARN=30\nuint8 ERROR=40\nuint8 FATAL=50\n"
        "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\nstring function\n"
        "uint32 line\n",
        ("builtin_interfaces/Time", TIME),
    ),
)

MARKER_ARRAY = MessageDefinition(  # visualization_msgs as of ROS 2 Humble (texture and mesh_file fields included)
    "visualization_msgs/msg/MarkerArray",
    concatenate(
        "visualization_msgs/Marker[] markers\n",
        ("visualization_msgs/Marker",
         "int32 ARROW=0\nint32 ADD=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
         "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
         "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n"
         "bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\n"
         "sensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n"
         "string mesh_resource\nvisualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials\n"),
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Pose", POSE),
        ("geometry_msgs/Point", VECTOR3),
        ("geometry_msgs/Quaternion", QUATERNION),
        ("geometry_msgs/Vector3", VECTOR3),
        ("std_msgs/ColorRGBA", COLOR),
        ("builtin_interfaces/Duration", DURATION),
        ("sensor_msgs/CompressedImage", "std_msgs/Header header\nstring format\nuint8[] data\n"),
        ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v\n"),
        ("visualization_msgs/MeshFile", "string filename\nuint8[] data\n"),
    ),
)

#: rosbag2's ``offered_qos_profiles`` (channel metadata) of a latched topic: reliable, transient local, depth 1, so
#: that ``ros2 bag play`` re-publishes it to late subscribers (RViz's robot model and TF) as the original would.
LATCHED_QOS = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 0\n    nsec: 0\n"
    "  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
    "  avoid_ros_namespace_conventions: false\n"
)
