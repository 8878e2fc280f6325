"""The robot profile file (TOML) a user keeps beside the URDF: feet, soles, friction, limits, locked joints, and
the contact detection's thresholds, for replaying the robot's own logs.

::

    [robot]
    urdf = "biped.urdf"             # optional: a URDF beside this file (default: the log's /robot_description)
    friction_coefficient = 1.0      # the ground's Coulomb mu (the friction-cone check)

    [feet.l_foot]                   # one table per foot; its name is the foot's in the table's columns
    frame = "l_foot"                # a link of the URDF
    contact = "6d"                  # "point": a 3-D force at the frame origin; "6d": the full wrench (flat foot)
    offset_m = [0.03, 0.0, -0.06]   # the contact frame's origin in the link frame (default 0 0 0)
    sole_m = [[-0.12, -0.08], [0.12, -0.08], [0.12, 0.08], [-0.12, 0.08]]  # x-y polygon, contact frame, m

    [limits.effort_Nm]              # override the URDF's limits, by joint
    l_knee_flex = 150.0
    [limits.velocity_radps]

    [lock]                          # URDF joints the logs do not have, held at these values (rad or m; default 0)
    head_yaw = 0.0

    [contacts]                      # kinematic contact detection (pipeline.state.contacts.ContactThresholds)
    height_on_m = 0.01

Every key is checked: an unknown key, a wrong type or a value out of range is one
:class:`~pipeline.errors.InputError` line naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from .urdf import FootSpec

__all__ = ["ProfileFile", "load_profile_file"]

_TOP = {"robot", "feet", "limits", "lock", "contacts"}
_ROBOT = {"urdf", "friction_coefficient", "name"}
_FOOT = {"frame", "contact", "offset_m", "sole_m"}
_LIMITS = {"effort_Nm", "velocity_radps"}


@dataclass(frozen=True)
class ProfileFile:
    """A parsed profile file (see the module docstring)."""

    path: Path
    urdf: Path | None = None
    friction_coefficient: float | None = None
    feet: tuple[FootSpec, ...] = ()
    effort_limit_Nm: Mapping[str, float] = field(default_factory=dict)
    velocity_limit_radps: Mapping[str, float] = field(default_factory=dict)
    lock: Mapping[str, float] = field(default_factory=dict)
    contacts: Mapping[str, float] = field(default_factory=dict)


def _number(path: Path, key: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{path}: {key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"{path}: {key} must be > 0, got {value!r}")
    return float(value)


def _unknown(path: Path, where: str, given: Mapping[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(given) - allowed)
    if extra:
        raise InputError(f"{path}: unknown key(s) {extra} in {where}; allowed: {sorted(allowed)}")


def _numbers(path: Path, where: str, table: Any, positive: bool = False) -> dict[str, float]:
    if not isinstance(table, dict):
        raise InputError(f"{path}: [{where}] must be a table of name = number")
    return {str(k): _number(path, f"{where}.{k}", v, positive=positive) for k, v in table.items()}


def _foot(path: Path, name: str, t: Any) -> FootSpec:
    if not isinstance(t, dict):
        raise InputError(f"{path}: [feet.{name}] must be a table")
    _unknown(path, f"[feet.{name}]", t, _FOOT)
    frame = t.get("frame")
    if not isinstance(frame, str) or not frame:
        raise InputError(f"{path}: feet.{name}.frame must name a link of the URDF")
    offset = t.get("offset_m", [0.0, 0.0, 0.0])
    if not isinstance(offset, list) or len(offset) != 3:
        raise InputError(f"{path}: feet.{name}.offset_m must be 3 numbers")
    off = tuple(_number(path, f"feet.{name}.offset_m", x) for x in offset)
    sole = t.get("sole_m", [])
    if not isinstance(sole, list) or any(not isinstance(p, list) or len(p) != 2 for p in sole) or len(sole) in (1, 2):
        raise InputError(f"{path}: feet.{name}.sole_m must be a list of at least 3 [x, y] vertices")
    vertices = tuple((_number(path, f"feet.{name}.sole_m", p[0]), _number(path, f"feet.{name}.sole_m", p[1]))
                     for p in sole)
    try:
        return FootSpec(name, frame, str(t.get("contact", "point")), off, vertices)  # type: ignore[arg-type]
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def load_profile_file(path: str | Path) -> ProfileFile:
    """Parse and check a profile file; :class:`InputError` naming the file and key for anything wrong."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise InputError(f"{path}: cannot read the robot profile: {err.strerror or err}") from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: not a valid TOML robot profile: {err}") from err
    _unknown(path, "the file", data, _TOP)
    robot = data.get("robot", {})
    _unknown(path, "[robot]", robot, _ROBOT)
    urdf = robot.get("urdf")
    if urdf is not None and not isinstance(urdf, str):
        raise InputError(f"{path}: robot.urdf must be a file name")
    mu = robot.get("friction_coefficient")
    limits = data.get("limits", {})
    _unknown(path, "[limits]", limits, _LIMITS)
    feet = data.get("feet", {})
    if not isinstance(feet, dict):
        raise InputError(f"{path}: [feet] must hold one table per foot")
    return ProfileFile(
        path=path,
        urdf=(path.parent / urdf) if urdf else None,
        friction_coefficient=None if mu is None else _number(path, "robot.friction_coefficient", mu, positive=True),
        feet=tuple(_foot(path, str(n), t) for n, t in feet.items()),
        effort_limit_Nm=_numbers(path, "limits.effort_Nm", limits.get("effort_Nm", {}), positive=True),
        velocity_limit_radps=_numbers(path, "limits.velocity_radps", limits.get("velocity_radps", {}), positive=True),
        lock=_numbers(path, "lock", data.get("lock", {})),
        contacts=_numbers(path, "contacts", data.get("contacts", {}), positive=True),
    )
