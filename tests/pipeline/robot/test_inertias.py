"""Per-body inertial parameters (:mod:`pipeline.robot.inertias`): read, replaced, written to and read from JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

import sims.robots
from pipeline import body_inertias, inertias_from_json, inertias_to_json
from pipeline.errors import ModelError, UnknownNameError
from pipeline.robot.inertias import BodyInertia


def test_replaced_bodies_round_trip_through_json_and_change_the_dynamics():
    """A model built with one body's parameters replaced has exactly those parameters (the JSON form reads back
    bit for bit), the other bodies unchanged, a mass larger by the mass added, and a different mass matrix."""
    spec = sims.robots.load("biped")
    base = spec.model()
    bodies = body_inertias(base.model)
    assert "pelvis" in bodies and len(bodies) == base.model.njoints - 1
    b = bodies["l_thigh"]
    new = {"l_thigh": BodyInertia(b.mass_kg * 1.2, b.com_m + 0.01, b.inertia_kg_m2 * 0.9)}
    back = inertias_from_json(json.loads(json.dumps(inertias_to_json(new))))
    assert back["l_thigh"].mass_kg == new["l_thigh"].mass_kg
    np.testing.assert_array_equal(back["l_thigh"].com_m, new["l_thigh"].com_m)
    model = spec.model(body_inertias=back)
    got = body_inertias(model.model)
    assert got["l_thigh"].mass_kg == new["l_thigh"].mass_kg
    np.testing.assert_array_equal(got["r_thigh"].inertia_kg_m2, bodies["r_thigh"].inertia_kg_m2)
    assert model.total_mass_kg == pytest.approx(base.total_mass_kg + 0.2 * b.mass_kg, rel=1e-12)
    q = base.neutral()
    assert not np.allclose(model.mass_matrix(q), base.mass_matrix(q))


def test_bad_parameters_are_refused_naming_the_body():
    """A negative mass, a CoM of two numbers, an inertia that breaks the triangle inequality, or an unknown link are
    refused with one line naming the body (untrusted log metadata)."""
    spec = sims.robots.load("biped")
    b = body_inertias(spec.model().model)["l_thigh"]
    good = inertias_to_json({"l_thigh": b})["l_thigh"]
    for bad, match in (({**good, "mass_kg": -1.0}, "mass"), ({**good, "com_m": [0.0, 0.0]}, "com_m"),
                       ({**good, "inertia_kg_m2": np.diag([1.0, 1.0, 3.0]).tolist()}, "consistent")):
        with pytest.raises(ModelError, match=f"l_thigh.*{match}"):
            inertias_from_json({"l_thigh": bad})
    with pytest.raises(UnknownNameError, match="no_such_link"):
        spec.model(body_inertias={"no_such_link": b})
