"""Per-body inertial parameters of a model: read them, replace them, and their JSON form (a log's metadata).

A *body* is what one Pinocchio joint moves (the free-flyer's: the base), named by its URDF link. Its parameters
are ``mass_kg``, ``com_m`` (3,) (centre of mass in the body's joint frame, m) and ``inertia_kg_m2`` (3, 3)
(rotational inertia about the centre of mass, body axes). A controller whose model differs from the robot (model
error) records its bodies' parameters in the log (:func:`inertias_to_json`), so that a replay rebuilds the same
model (:func:`inertias_from_json`, :meth:`RobotModel.from_urdf`'s ``body_inertias``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError, UnknownNameError

__all__ = ["BodyInertia", "apply_body_inertias", "body_inertias", "body_names", "inertias_from_json",
           "inertias_to_json"]


class BodyInertia(NamedTuple):
    """One body's inertial parameters (see the module docstring)."""

    mass_kg: float
    com_m: np.ndarray  # (3,) in the joint frame
    inertia_kg_m2: np.ndarray  # (3, 3) about the centre of mass


def body_names(model: pin.Model) -> dict[str, int]:
    """``{link name: joint index}`` of every body of a Pinocchio model (the first body frame of each joint)."""
    out: dict[str, int] = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint >= 1 and f.parentJoint not in out.values():
            out[f.name] = int(f.parentJoint)
    return out


def body_inertias(model: pin.Model) -> dict[str, BodyInertia]:
    """The bodies' parameters of a Pinocchio model, by link name."""
    return {name: BodyInertia(float(model.inertias[j].mass), np.array(model.inertias[j].lever),
                              np.array(model.inertias[j].inertia)) for name, j in body_names(model).items()}


def _check(name: str, b: BodyInertia) -> BodyInertia:
    mass = b.mass_kg
    com = np.asarray(b.com_m, dtype=float)
    inertia = np.asarray(b.inertia_kg_m2, dtype=float)
    if isinstance(mass, bool) or not isinstance(mass, int | float) or not (math.isfinite(mass) and mass > 0):
        raise InputError(f"body {name!r}: mass must be a positive finite number, got {mass!r}")
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        raise InputError(f"body {name!r}: com_m must be 3 finite numbers")
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)) or not np.allclose(inertia, inertia.T,
                                                                                       rtol=0, atol=1e-12):
        raise InputError(f"body {name!r}: inertia_kg_m2 must be a finite symmetric 3 x 3 matrix")
    ev = np.linalg.eigvalsh(inertia)
    # physically consistent: positive principal moments obeying the triangle inequality (to rounding)
    if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12 * ev[2]:
        raise InputError(f"body {name!r}: inertia_kg_m2 is not physically consistent (principal moments "
                         f"{ev.tolist()})")
    return BodyInertia(float(mass), com, inertia)


def apply_body_inertias(model: pin.Model, inertias: Mapping[str, BodyInertia]) -> None:
    """Replace (in place) the parameters of the named bodies of a Pinocchio model; unknown names raise."""
    names = body_names(model)
    for name, b in inertias.items():
        if name not in names:
            raise UnknownNameError("body (link)", name, list(names))
        b = _check(name, b)
        model.inertias[names[name]] = pin.Inertia(b.mass_kg, b.com_m, b.inertia_kg_m2)


def inertias_to_json(inertias: Mapping[str, BodyInertia]) -> dict[str, dict[str, Any]]:
    """``{link: {"mass_kg", "com_m": [3], "inertia_kg_m2": [[3] x 3]}}`` (exact: floats are written in full)."""
    return {name: {"mass_kg": float(b.mass_kg), "com_m": np.asarray(b.com_m, dtype=float).tolist(),
                   "inertia_kg_m2": np.asarray(b.inertia_kg_m2, dtype=float).tolist()}
            for name, b in inertias.items()}


def inertias_from_json(d: Any, source: str = "log") -> dict[str, BodyInertia]:
    """The parameters of :func:`inertias_to_json`, checked (untrusted input: :class:`ModelError` naming the body)."""
    if not isinstance(d, Mapping):
        raise ModelError(f"{source}: body inertias must be a JSON object by link name")
    out: dict[str, BodyInertia] = {}
    for name, v in d.items():
        try:
            out[str(name)] = _check(str(name), BodyInertia(v["mass_kg"], np.asarray(v["com_m"], dtype=float),
                                                           np.asarray(v["inertia_kg_m2"], dtype=float)))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{source}: body {name!r} needs mass_kg, com_m (3) and inertia_kg_m2 (3 x 3): "
                             f"{err}") from err
        except InputError as err:
            raise ModelError(f"{source}: {err}") from err
    return out
