"""Helpers of the identification tests (importable as ``calibration``): a URDF with seeded per-body errors (the prior
a robot's CAD model would be), the truth in the identification's coordinates, and synthetic constraint-free rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from pipeline import RobotSpec
from pipeline.identify.bodies import Body, body_list
from pipeline.identify.run import IdentificationResult, IdentifyConfig
from pipeline.identify.urdf_out import with_inertials
from pipeline.replay.config import ReplayConfig
from pipeline.state.source import RobotLogOptions

#: The seeded model error of a CAD model (what issue 14's realistic plant draws): per body mass +-20 %, centre of mass
#: +-2 cm, rotational inertia +-20 %.
MASS_FRACTION, COM_M, INERTIA_FRACTION = 0.2, 0.02, 0.2


def perturbed_parameters(bodies: tuple[Body, ...], seed: int) -> np.ndarray:
    """``(n_bodies, 10)``: every body's parameters with the seeded error above (each body stays physical)."""
    rng = np.random.default_rng(seed)
    out = []
    for b in bodies:
        inertia = pin.Inertia.FromDynamicParameters(b.prior)
        s = 1 + rng.uniform(-MASS_FRACTION, MASS_FRACTION)
        si = 1 + rng.uniform(-INERTIA_FRACTION, INERTIA_FRACTION)
        out.append(pin.Inertia(inertia.mass * s, inertia.lever + rng.uniform(-COM_M, COM_M, 3),
                               inertia.inertia * s * si).toDynamicParameters())
    return np.array(out)


def perturbed_urdf(spec: RobotSpec, path: Path, seed: int = 0) -> Path:
    """``spec``'s URDF with :func:`perturbed_parameters` written to ``path``."""
    bodies = body_list(spec.model().model, spec.urdf_xml)
    path.write_text(with_inertials(spec.urdf_xml, bodies, perturbed_parameters(bodies, seed)))
    return path


def truth_z(res: IdentificationResult, spec: RobotSpec) -> np.ndarray:
    """The true parameters (``spec``'s URDF, no friction) in the result's metric coordinates ``z``."""
    pm = spec.model().model
    x = np.concatenate([np.concatenate([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)]),
                        np.zeros(len(res.space.friction_scale))])
    return np.linalg.lstsq(res.space.T, x - res.space.x0, rcond=None)[0]


def config(urdf: Path | None = None, profile: Path | None = None) -> IdentifyConfig:
    """The identification's defaults with the prior ``urdf`` and a robot log's ``profile``."""
    return IdentifyConfig(replay=ReplayConfig(robot=RobotLogOptions(urdf=urdf, profile=profile)))


def identified_error(res: IdentificationResult, spec: RobotSpec) -> np.ndarray:
    """The identified combinations' distance to the truth, ``D_id^T (z - z_truth)`` (metric units)."""
    d = res.directions
    return d.D[:, d.identified].T @ (res.solution.z - truth_z(res, spec))
