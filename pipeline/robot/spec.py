"""Robot specs: a robot is data (URDF text, named contacts, feet, nominal posture).

A spec is a JSON object (the files under ``sims/robots/*.json``, and the copy embedded in every
log) with the keys::

    name, urdf (file name, resolved next to the JSON) or urdf_xml (the text itself),
    contact_points {name: {link, offset_m}},      # 3 constraint rows each
    feet {foot: [contact point names]},           # which points belong to which foot
    foot_frames {foot: {link, offset_m}},         # optional: a 6-D contact frame per foot
    foot_contact "point" | "6d",                  # how a controller models a stance foot
    nominal_q {joint: rad}, nominal_base_height_m

The 6-D frame of foot ``f`` is registered as the contact ``f + "_frame"``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ModelError, UnknownNameError
from .inertias import BodyInertia
from .model import Contact, RobotModel

__all__ = ["RobotSpec"]

FRAME_SUFFIX = "_frame"


@dataclass(frozen=True)
class RobotSpec:
    """A robot as data. Build the Pinocchio model with :meth:`model`."""

    name: str
    urdf_xml: str
    contact_points: tuple[Contact, ...]
    feet: Mapping[str, tuple[str, ...]]
    foot_frames: Mapping[str, Contact] = field(default_factory=dict)
    foot_contact: str = "point"
    nominal_q: Mapping[str, float] = field(default_factory=dict)
    nominal_base_height_m: float = 0.0

    def __post_init__(self) -> None:
        names = {c.name for c in self.contact_points}
        for foot, pts in self.feet.items():
            for p in pts:
                if p not in names:
                    raise UnknownNameError("contact point", p, sorted(names))
            if not pts:
                raise ModelError(f"spec {self.name!r}: foot {foot!r} has no contact points")
        for foot in self.foot_frames:
            if foot not in self.feet:
                raise UnknownNameError("foot", foot, list(self.feet))
        if self.foot_contact not in ("point", "6d"):
            raise ModelError(f"spec {self.name!r}: foot_contact must be 'point' or '6d', got {self.foot_contact!r}")
        if self.foot_contact == "6d" and set(self.foot_frames) != set(self.feet):
            raise ModelError(f"spec {self.name!r}: foot_contact '6d' needs a foot_frame for every foot")
        if not math.isfinite(self.nominal_base_height_m):
            raise ModelError(f"spec {self.name!r}: nominal_base_height_m must be finite")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, d: Mapping[str, Any], base_dir: Path | None = None) -> RobotSpec:
        try:
            name = str(d["name"])
            if "urdf_xml" in d:
                xml = str(d["urdf_xml"])
            elif "urdf" not in d:
                raise ModelError(f"spec {name!r} has no URDF (neither 'urdf_xml' nor 'urdf')")
            else:
                if base_dir is None:
                    raise ModelError(f"spec {name!r}: 'urdf' is a file name but no base directory is known")
                path = (base_dir / str(d["urdf"])).resolve()
                try:
                    xml = path.read_text()
                except OSError as err:
                    raise ModelError(f"{path}: cannot read URDF: {err.strerror or err}") from err
            points = tuple(Contact.from_json(n, c) for n, c in dict(d["contact_points"]).items())
            feet = {str(f): tuple(str(p) for p in pts) for f, pts in dict(d["feet"]).items()}
            frames = {
                str(f): Contact.from_json(str(f) + FRAME_SUFFIX, {**dict(c), "kind": "frame"})
                for f, c in dict(d.get("foot_frames", {})).items()
            }
            return cls(
                name=name,
                urdf_xml=xml,
                contact_points=points,
                feet=feet,
                foot_frames=frames,
                foot_contact=str(d.get("foot_contact", "point")),
                nominal_q={str(k): float(v) for k, v in dict(d.get("nominal_q", {})).items()},
                nominal_base_height_m=float(d.get("nominal_base_height_m", 0.0)),
            )
        except KeyError as err:
            raise ModelError(f"robot spec is missing the key {err.args[0]!r}") from err
        except (TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"robot spec is malformed: {err}") from err

    @classmethod
    def from_json_file(cls, path: str | Path) -> RobotSpec:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except OSError as err:
            raise ModelError(f"{path}: cannot read robot spec: {err.strerror or err}") from err
        except json.JSONDecodeError as err:
            raise ModelError(f"{path}: robot spec is not valid JSON: {err}") from err
        return cls.from_dict(d, base_dir=path.parent)

    def to_dict(self) -> dict[str, Any]:
        """Self-contained JSON-able form (the URDF text inline), as embedded in logs."""
        return {
            "name": self.name,
            "urdf_xml": self.urdf_xml,
            "contact_points": {c.name: {"link": c.link, "offset_m": list(c.offset_m)} for c in self.contact_points},
            "feet": {f: list(p) for f, p in self.feet.items()},
            "foot_frames": {f: {"link": c.link, "offset_m": list(c.offset_m)} for f, c in self.foot_frames.items()},
            "foot_contact": self.foot_contact,
            "nominal_q": dict(self.nominal_q),
            "nominal_base_height_m": self.nominal_base_height_m,
        }

    # ------------------------------------------------------------------ use
    @property
    def all_contacts(self) -> tuple[Contact, ...]:
        return self.contact_points + tuple(self.foot_frames.values())

    def model(self, mass_scale: float = 1.0, body_inertias: Mapping[str, BodyInertia] | None = None) -> RobotModel:
        """The Pinocchio model with every contact point and foot frame registered (``mass_scale``,
        ``body_inertias``: a model error, see :meth:`RobotModel.from_urdf`)."""
        return RobotModel.from_urdf(self.urdf_xml, self.all_contacts, mass_scale=mass_scale,
                                    body_inertias=body_inertias)

    def stance_contacts(self, feet: Iterable[str], mode: str | None = None) -> list[str]:
        """Contact names of a stance: the points of each foot, or its 6-D frame (``mode='6d'``)."""
        mode = self.foot_contact if mode is None else mode
        out: list[str] = []
        for f in feet:
            if f not in self.feet:
                raise UnknownNameError("foot", f, list(self.feet))
            if mode == "6d":
                if f not in self.foot_frames:
                    raise ModelError(f"foot {f!r} has no 6-D contact frame in spec {self.name!r}")
                out.append(f + FRAME_SUFFIX)
            elif mode == "point":
                out.extend(self.feet[f])
            else:
                raise ModelError(f"contact mode must be 'point' or '6d', got {mode!r}")
        return out
