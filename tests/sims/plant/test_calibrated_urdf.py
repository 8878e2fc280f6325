"""A URDF written by ``fbid identify`` (:func:`pipeline.identify.urdf_out.with_inertials`) is a model DART simulates:
DART parses it, and its mass matrix and bias forces are Pinocchio's of the same text, not the original robot's."""

from __future__ import annotations

import numpy as np
from calibration import perturbed_parameters
from helpers import random_configuration

import sims.robots
from pipeline import RobotModel
from pipeline.identify.bodies import body_list
from pipeline.identify.urdf_out import with_inertials
from sims.plant.bridge import DartPinocchioMap, load_skeleton

#: M and h of two independent libraries (test_plant_bridge measures ~1e-15 relative agreement).
TOL_REL = 1e-9


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_dart_simulates_the_calibrated_urdf_with_its_new_inertials():
    """The biped's URDF with every body's inertial changed (the seeded CAD errors: mass +-20 %, CoM +-2 cm, inertia
    +-20 %) loads in DART; at seeded random states DART's M and h map to Pinocchio's of the new text to TOL_REL, and
    differ from the original model's by far more (the new inertials are the ones DART uses)."""
    spec = sims.robots.load("biped")
    pm = spec.model().model
    bodies = body_list(pm, spec.urdf_xml)
    xml = with_inertials(spec.urdf_xml, bodies, perturbed_parameters(bodies, seed=1))
    model, original = RobotModel.from_urdf(xml), spec.model()
    skel = load_skeleton(xml)
    bridge = DartPinocchioMap(skel, model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = random_configuration(model, spec, rng)
        v = rng.normal(size=model.nv)
        bridge.set_dart_state(skel, q, v)
        M_dart, h_dart = np.asarray(skel.getMassMatrix()), np.asarray(skel.getCoriolisAndGravityForces())
        M_map, h_map = bridge.dynamics_to_dart(q, v, model.mass_matrix(q), model.bias(q, v))
        assert _rel(M_map, M_dart) < TOL_REL and _rel(h_map, h_dart) < TOL_REL
        M_old, _ = bridge.dynamics_to_dart(q, v, original.mass_matrix(q), original.bias(q, v))
        assert _rel(M_old, M_dart) > 1e-3
