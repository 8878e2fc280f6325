"""A robot's own URDF made ready for the replay: mesh files never read, continuous joints as revolute, joints the
log lacks locked, and the robot spec of a log built from feet given by name.

- :func:`strip_mesh_files`: every ``<visual>``/``<collision>`` naming a mesh file and every ``<texture>`` removed
  (primitive shapes stay, for the viewer). Pinocchio's kinematic model never opens meshes; Rerun's URDF loader
  would, and a log must not make the replay read files (``package://`` meshes that are not installed included).
- :func:`continuous_as_revolute`: a ``continuous`` joint becomes ``revolute`` without position limits. Pinocchio
  models a continuous joint by ``(cos, sin)`` (``nq = 2``, ``nv = 1``); a JointState reports its angle, and
  ``M``, ``h`` and the Jacobians depend on the angle only through its cosine and sine, so the dynamics are the same
  with ``nq = nv = 1``.
- :func:`lock_joints`: a joint held at a value becomes a ``fixed`` joint whose origin is the old origin times the
  joint's motion at that value (``R(axis, value)`` or ``axis * value``): the model Pinocchio builds from it is
  ``pinocchio.buildReducedModel`` of the full model at that configuration (checked in the tests), and the viewer
  draws the locked joints where they are.
- :func:`robot_spec_for_log`: the :class:`~pipeline.robot.spec.RobotSpec` of a robot's log from its URDF and
  :class:`FootSpec` s (a frame of the URDF per foot, ``point`` or ``6d``, optional sole polygon).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, ModelError
from .model import Contact
from .spec import FRAME_SUFFIX, RobotSpec

__all__ = ["FootSpec", "UrdfInfo", "continuous_as_revolute", "lock_joints", "parse_urdf", "robot_spec_for_log",
           "strip_mesh_files"]

MOVING = ("revolute", "continuous", "prismatic")
_UNLIMITED = "1.7976931348623157e308"


@dataclass(frozen=True)
class UrdfInfo:
    """What the replay needs to know of a URDF: its name, root link, links, moving joints (name -> type)."""

    name: str
    root_link: str
    links: tuple[str, ...]
    joints: Mapping[str, str]  # moving joints: name -> revolute | continuous | prismatic
    meshes: int = 0  # visual/collision elements naming mesh files (removed)


def _parse(xml: str) -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ModelError(f"URDF is not valid XML: {err}") from err
    if root.tag != "robot":
        raise ModelError(f"URDF's root element is <{root.tag}>, not <robot>")
    return root


def parse_urdf(xml: str) -> UrdfInfo:
    root = _parse(xml)
    links = tuple(str(link.get("name")) for link in root.findall("link"))
    children = {str(c.get("link")) for j in root.findall("joint") for c in j.findall("child")}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ModelError(f"URDF must have exactly one root link (a link that is no joint's child); it has {roots}")
    joints = {str(j.get("name")): str(j.get("type")) for j in root.findall("joint") if j.get("type") in MOVING}
    return UrdfInfo(str(root.get("name", "robot")), roots[0], links, joints)


def strip_mesh_files(xml: str) -> tuple[str, list[str]]:
    """The URDF without elements naming files (see the module docstring), and the file names removed."""
    root = _parse(xml)
    removed: list[str] = []
    for parent in list(root.iter()):
        for child in list(parent):
            named = [el.get("filename", "") for el in child.iter() if el.tag in ("mesh", "texture")]
            if child.tag in ("visual", "collision", "texture") and (named or child.tag == "texture"):
                removed += named or [child.get("filename", "")]
                parent.remove(child)
    if not removed:
        return xml, []
    return ET.tostring(root, encoding="unicode"), removed


def continuous_as_revolute(xml: str) -> tuple[str, list[str]]:
    """Continuous joints as unlimited revolute joints (see the module docstring), and their names."""
    root = _parse(xml)
    changed: list[str] = []
    for j in root.findall("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            limit = j.find("limit")
            if limit is None:
                limit = ET.SubElement(j, "limit", {"effort": "0", "velocity": "0"})
            limit.set("lower", "-" + _UNLIMITED)
            limit.set("upper", _UNLIMITED)
            changed.append(str(j.get("name")))
    return (ET.tostring(root, encoding="unicode") if changed else xml), changed


def _floats(text: str | None, n: int, default: float, what: str) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        vals = np.array([float(x) for x in text.split()])
    except ValueError as err:
        raise ModelError(f"URDF: {what} is not {n} numbers: {text!r}") from err
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise ModelError(f"URDF: {what} is not {n} finite numbers: {text!r}")
    return vals


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _matrix_rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of a rotation matrix."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) > 1e-9:
        return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])
    return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])  # gimbal lock: roll and yaw share one axis


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def lock_joints(xml: str, values: Mapping[str, float]) -> str:
    """The URDF with each joint of ``values`` fixed at its value (rad or m; see the module docstring)."""
    root = _parse(xml)
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    for name, value in values.items():
        j = joints.get(name)
        if j is None or j.get("type") not in MOVING:
            raise ModelError(f"cannot lock {name!r}: not a moving joint of the URDF (its moving joints: "
                             f"{sorted(n for n, e in joints.items() if e.get('type') in MOVING)})")
        if not math.isfinite(float(value)):
            raise InputError(f"lock value of joint {name!r} must be finite, got {value!r}")
        origin = j.find("origin")
        xyz = _floats(None if origin is None else origin.get("xyz"), 3, 0.0, f"joint {name!r} origin xyz")
        rpy = _floats(None if origin is None else origin.get("rpy"), 3, 0.0, f"joint {name!r} origin rpy")
        axis_el = j.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), 3, 0.0, f"joint {name!r} axis")
        if axis_el is None:
            axis = np.array([1.0, 0.0, 0.0])
        norm = float(np.linalg.norm(axis))
        if norm == 0:
            raise ModelError(f"cannot lock {name!r}: its axis is zero")
        axis = axis / norm
        R = _rpy_matrix(rpy)
        if j.get("type") == "prismatic":
            xyz = xyz + R @ (axis * float(value))
        else:
            R = R @ _axis_rotation(axis, float(value))
        for tag in ("axis", "limit", "dynamics", "safety_controller", "calibration", "mimic", "origin"):
            for el in j.findall(tag):
                j.remove(el)
        j.set("type", "fixed")
        ET.SubElement(j, "origin", {"xyz": " ".join(repr(float(x)) for x in xyz),
                                    "rpy": " ".join(repr(float(x)) for x in _matrix_rpy(R))})
    return ET.tostring(root, encoding="unicode")


@dataclass(frozen=True)
class FootSpec:
    """A foot of a robot's log: a frame of the URDF (a link), how it touches the ground, its sole.

    ``kind``: ``"point"`` (a 3-D force at the frame origin) or ``"6d"`` (the full wrench at the frame, a flat
    foot); ``offset_m``: the contact frame's origin in the link frame (its axes are the link's); ``sole_m``:
    ``(K, 2)`` polygon in the contact frame's x-y plane (its vertices become contact points of the foot).
    """

    name: str
    frame: str
    kind: str = "point"
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sole_m: tuple[tuple[float, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.kind not in ("point", "6d"):
            raise InputError(f"foot {self.name!r}: contact must be 'point' or '6d', got {self.kind!r}")
        if not self.name or not self.frame:
            raise InputError("a foot needs a name and a frame")

    @classmethod
    def parse(cls, text: str) -> FootSpec:
        """``FRAME[:point|:6d]`` (``--feet``): the foot named after its frame."""
        frame, _, kind = text.partition(":")
        return cls(frame, frame, kind or "point")

    @property
    def contact_name(self) -> str:
        """The model contact the replay uses when the foot touches: its point, or its 6-D frame."""
        return self.name + (FRAME_SUFFIX if self.kind == "6d" else "_contact")


def robot_spec_for_log(xml: str, info: UrdfInfo, feet: Sequence[FootSpec], source: str) -> RobotSpec:
    """The robot spec of a log (see the module docstring). A foot frame the URDF lacks is a
    :class:`~pipeline.errors.LogFormatError` listing the URDF's links (the log and its robot do not match)."""
    from ..errors import LogFormatError

    points: list[Contact] = []
    groups: dict[str, tuple[str, ...]] = {}
    frames: dict[str, Contact] = {}
    for foot in feet:
        if foot.frame not in info.links:
            raise LogFormatError(f"{source}: foot frame {foot.frame!r} is not a link of the URDF {info.name!r}; its "
                                 f"links: {', '.join(info.links[:60])}")
        off = np.asarray(foot.offset_m, dtype=float)
        if foot.sole_m:
            names = [f"{foot.name}_c{i}" for i in range(len(foot.sole_m))]
            for n, (x, y) in zip(names, foot.sole_m, strict=True):
                points.append(Contact(n, foot.frame, tuple(off + np.array([x, y, 0.0]))))
        else:
            names = [foot.name + "_contact"]
            points.append(Contact(names[0], foot.frame, tuple(off)))
        if foot.kind == "point" and foot.sole_m:
            names = [foot.name + "_contact", *names]
            points.append(Contact(names[0], foot.frame, tuple(off)))
        groups[foot.name] = tuple(names)
        frames[foot.name] = Contact(foot.name + FRAME_SUFFIX, foot.frame, tuple(off), "frame")
    mode = "6d" if feet and all(f.kind == "6d" for f in feet) else "point"
    return RobotSpec(name=info.name, urdf_xml=xml, contact_points=tuple(points), feet=groups, foot_frames=frames,
                     foot_contact=mode)
