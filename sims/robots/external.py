"""Robots we did not make: URDFs of ``example-robot-data`` (a test dependency, pinned in ``pyproject.toml``) as robot
specs for the DART plant, built the way a user's replay builds its robot: from the URDF and the robot profile fbid
ships for it (``sims/robots/<name>.profile.toml``, the file a user would replay its logs with) through
:func:`pipeline.robot.urdf.robot_spec_for_log`. A recording of them tests the robot-log replay on a robot of
someone else's making.

- ``solo12`` (ODRI Solo 12, 2.5 kg, 12 joints): point feet at the ``*_FOOT`` frames (the frame origin, the foot
  ball's centre, is the contact point, in the simulation as in the replay);
- ``talos_reduced`` (PAL Talos, 90.3 kg, 32 moving joints): flat feet, the full wrench at ``left_sole_link`` /
  ``right_sole_link`` with the SRDF's 0.205 x 0.122 m sole around it. Its logs hold only the legs and the torso
  (:attr:`ExternalRobot.log_joints`, 14 joints): the arms, the head and the grippers are locked in the simulation
  at the profile's ``[lock]`` values (the half-sitting posture), which is what the replay locks them at.

:func:`external_urdf` is the URDF as shipped (meshes, Gazebo sensors, transmissions): what such a robot publishes on
``/robot_description``. :func:`external_spec` is the plant's robot: mesh files stripped, the locked joints fixed
(:func:`~pipeline.robot.urdf.lock_joints`), and the massless leaf links on fixed joints dropped
(:func:`drop_massless_leaves`: Talos's camera frames ``rgbd_*_frame`` have mass 0, which DART warns may make it
misbehave; a link without ``<inertial>`` would get 1 kg in DART and 0 in Pinocchio). Dropping a massless leaf
changes no mass matrix, bias or Jacobian of the other links: the plant's dynamics are those of the shipped URDF
with the joints locked (tested against ``pinocchio.buildReducedModel``).
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import RobotSpec
from pipeline.errors import InputError, UnknownNameError
from pipeline.robot.profile_file import ProfileFile, load_profile_file
from pipeline.robot.urdf import FootSpec, lock_joints, parse_urdf, robot_spec_for_log, strip_mesh_files

__all__ = ["EXTERNAL_ROBOTS", "ExternalRobot", "drop_massless_leaves", "example_robot_data_dir",
           "export_external_log", "external_spec", "external_urdf"]

PACKAGE = "example-robot-data"
_PREFIX = ("cmeel.prefix", "share", "example-robot-data", "robots")


@dataclass(frozen=True)
class ExternalRobot:
    """A robot of ``example-robot-data``: its URDF (relative to the package's ``robots/`` folder), the robot profile
    fbid ships for it (``sims/robots/<name>.profile.toml``: its feet and the joints its logs lack, with the values
    they are locked at; the same file a user replays its logs with) and its standing posture (rad; joints not named
    are 0)."""

    name: str
    urdf: str
    nominal_q: Mapping[str, float]

    @property
    def profile_path(self) -> Path:
        return PROFILES_DIR / f"{self.name}.profile.toml"

    @property
    def profile(self) -> ProfileFile:
        return load_profile_file(self.profile_path)

    @property
    def feet(self) -> tuple[FootSpec, ...]:
        return self.profile.feet

    @property
    def locked(self) -> Mapping[str, float]:
        return self.profile.lock

    @property
    def log_joints(self) -> tuple[str, ...]:
        """The joints a log of this robot holds: the URDF's moving joints that are not locked, in URDF order."""
        locked = self.locked
        return tuple(j for j in parse_urdf(external_urdf(self.name)).joints if j not in locked)


PROFILES_DIR = Path(__file__).resolve().parent
_TALOS_LEG = {"1": 0.0, "2": 0.0, "3": -0.411354, "4": 0.859395, "5": -0.448041, "6": 0.0}  # half sitting, soles flat

#: The robots, by name (postures from the packages' SRDF: Solo's ``standing``, Talos's ``half_sitting`` with the
#: ankle roll at 0 instead of -0.0017 rad, so that both soles start flat on the ground).
EXTERNAL_ROBOTS: dict[str, ExternalRobot] = {
    "solo12": ExternalRobot(
        "solo12", "solo_description/robots/solo12.urdf",
        {"FL_HAA": 0.1, "FL_HFE": 0.8, "FL_KFE": -1.6, "FR_HAA": -0.1, "FR_HFE": 0.8, "FR_KFE": -1.6,
         "HL_HAA": 0.1, "HL_HFE": -0.8, "HL_KFE": 1.6, "HR_HAA": -0.1, "HR_HFE": -0.8, "HR_KFE": 1.6},
    ),
    "talos_reduced": ExternalRobot(
        "talos_reduced", "talos_data/robots/talos_reduced.urdf",
        {f"leg_{side}_{k}_joint": v for side in ("left", "right") for k, v in _TALOS_LEG.items()}
        | {"torso_1_joint": 0.0, "torso_2_joint": 0.006761},
    ),
}


def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed ``example-robot-data`` (:class:`InputError` when it is not)."""
    try:
        dist = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        raise InputError(f"the robots of {PACKAGE} need it installed: pip install {PACKAGE}==6.0.0 (make venv "
                         "installs it)") from None
    root = Path(str(dist.locate_file(""))).joinpath(*_PREFIX)
    if not root.is_dir():
        raise InputError(f"{PACKAGE} is installed but has no {root}")
    return root


def _robot(name: str) -> ExternalRobot:
    if name not in EXTERNAL_ROBOTS:
        raise UnknownNameError("external robot", name, sorted(EXTERNAL_ROBOTS))
    return EXTERNAL_ROBOTS[name]


def external_urdf(name: str) -> str:
    """The robot's URDF as ``example-robot-data`` ships it (what the robot publishes on ``/robot_description``)."""
    return (example_robot_data_dir() / _robot(name).urdf).read_text(encoding="utf-8")


def _massless(link: ET.Element) -> bool:
    inertial = link.find("inertial")
    mass = None if inertial is None else inertial.find("mass")
    return mass is None or float(mass.get("value", "0")) <= 0.0


def drop_massless_leaves(xml: str, keep: tuple[str, ...] = ()) -> tuple[str, list[str]]:
    """The URDF without the links that have no mass, no child and a fixed parent joint (repeatedly: a chain of
    such frames goes), except those in ``keep``; and the names of the links dropped."""
    root = ET.fromstring(xml)
    dropped: list[str] = []
    while True:
        joints = root.findall("joint")
        parents = {str(p.get("link")) for j in joints for p in j.findall("parent")}
        by_child = {str(c.get("link")): j for j in joints for c in j.findall("child")}
        leaves = [link for link in root.findall("link")
                  if (name := str(link.get("name"))) not in parents and name not in keep and name in by_child
                  and by_child[name].get("type") == "fixed" and _massless(link)]
        if not leaves:
            break
        for link in leaves:
            name = str(link.get("name"))
            root.remove(link)
            root.remove(by_child[name])
            for g in [g for g in root.findall("gazebo") if g.get("reference") == name]:
                root.remove(g)
            dropped.append(name)
    return ET.tostring(root, encoding="unicode"), dropped


def external_spec(name: str) -> RobotSpec:
    """The plant's robot spec (see the module docstring): feet as the spec's contacts, the standing posture, and
    the base height that puts the lowest contact point on the ground."""
    robot = _robot(name)
    profile = robot.profile
    xml, _ = strip_mesh_files(external_urdf(name))
    if profile.lock:
        xml = lock_joints(xml, profile.lock)
    xml, _ = drop_massless_leaves(xml, tuple(f.frame for f in profile.feet))
    spec = robot_spec_for_log(xml, parse_urdf(xml), profile.feet, name)
    # a point foot has no 6-D frame here: the gain design stands the robot on its feet's frames when there are any
    # (four 6-D feet would fix every degree of freedom of a 3-joint-leg quadruped)
    frames = {f.name: spec.foot_frames[f.name] for f in profile.feet if f.kind == "6d"}
    spec = replace(spec, name=name, nominal_q=dict(robot.nominal_q), foot_frames=frames)
    model = spec.model()
    q = model.neutral()
    q[7:] = model.joint_vector(spec.nominal_q)
    z = model.contact_positions(q, [c.name for c in spec.contact_points])[:, 2]
    return replace(spec, nominal_base_height_m=float(-np.min(z)))


def export_external_log(log: str | Path, path: str | Path, fmt: str, **options: Any) -> Path:
    """A recording of an external robot (an fbid log of :data:`EXTERNAL_ROBOTS`) as that robot's own log: standard
    topics only (:func:`sims.ros_export.write_standard_log` and its ``options``), the URDF as shipped on
    ``/robot_description`` (meshes and all), ``/joint_states`` naming the log's joints only (the locked ones absent)."""
    from pipeline import open_log

    from ..ros_export import standard_topics_of_log, write_standard_log

    with open_log(log) as reader:
        name = reader.header.robot_spec.name
    robot = _robot(name)
    data = replace(standard_topics_of_log(log), urdf=external_urdf(name))
    return write_standard_log(path, data, fmt, **{"name_order": robot.log_joints, **options})
