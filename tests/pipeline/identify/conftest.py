"""The identification tests' prior: the biped's URDF with seeded per-body errors (a CAD model's)."""

from __future__ import annotations

from pathlib import Path

import pytest
from calibration import perturbed_urdf


@pytest.fixture(scope="session")
def prior(biped_spec, tmp_path_factory) -> Path:
    """The biped's URDF with :func:`calibration.perturbed_urdf`'s errors, seed 0."""
    return perturbed_urdf(biped_spec, tmp_path_factory.mktemp("prior") / "biped_cad.urdf", seed=0)
