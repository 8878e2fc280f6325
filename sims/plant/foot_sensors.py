"""Modelled sensors of the plant: a force sensor per foot (LittleDog-style foot force sensing).

A controller that adapts to terrain it cannot see must learn where the ground is from what the robot
measures, not from the simulator's contact state. :class:`FootLoadSensors` models a three-axis force
sensor in each foot's link: it reads the ground force on the foot's contact points (the plant's penalty
force, summed over the foot's points) in the link's frame (the shank of a point foot, the sole of a flat
foot), plus seeded zero-mean Gaussian noise on each axis. The controller turns it into the world with its
own kinematics and base estimate (:class:`sims.control.reflexes.TerrainReflexes`). It is sampled at the
control instant from the plant's last simulation step (the force computed from the state before that
step: 0.5-1 ms old), the way a real sensor is read by the control loop.

Parameters are data (:class:`FootSensing`, in the scenario and the log's parameters).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pipeline import RobotSpec
from pipeline.errors import InputError

__all__ = ["FootLoadSensors", "FootSensing"]


@dataclass(frozen=True)
class FootSensing:
    """A three-axis foot force sensor per foot: noise standard deviation ``noise_N`` (N) on each axis,
    zero-mean Gaussian, seeded.

    The default 0.1 N is 0.4% of the quadruped's weight (25 N); a stance foot carries 1-12 N (the crawl
    unloads the foot it lifts next to about 1 N), and the contact thresholds of
    :class:`sims.control.reflexes.Reflexes` (1.0 / 0.5 N) sit 5-10 noise standard deviations above zero
    load (chosen, not from a data sheet).
    """

    noise_N: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_N) and self.noise_N >= 0):
            raise InputError(f"foot sensing noise_N must be finite and >= 0, got {self.noise_N!r}")

    def to_json(self) -> dict[str, float | str]:
        return {**asdict(self), "measures": "ground force on the foot in its link's frame (N, 3 axes)"}


class FootLoadSensors:
    """The force sensors of every foot of ``spec`` (in ``spec.feet`` order), read from a :class:`~sims.plant.Plant`.

    ``read()`` returns ``(n_feet, 3)`` forces in N, each in its foot link's frame. The noise is drawn from
    ``numpy.random.default_rng(seed)``: the same scenario and seed give the same readings.
    """

    def __init__(self, spec: RobotSpec, plant, sensing: FootSensing, seed: int) -> None:
        self.feet = tuple(spec.feet)
        self.sensing = sensing
        self.plant = plant
        index = {n: i for i, n in enumerate(plant.point_names)}
        links = {c.name: c.link for c in spec.contact_points}
        self._points = [np.array([index[p] for p in spec.feet[f]]) for f in self.feet]
        foot_links = []
        for f in self.feet:
            names = {links[p] for p in spec.feet[f]}
            if len(names) != 1:
                raise InputError(f"foot {f!r}: its contact points lie on links {sorted(names)}: a foot load cell "
                                 "needs them on one link")
            foot_links.append(plant.skel.getBodyNode(names.pop()))
        self._bodies = foot_links
        self._rng = np.random.default_rng(seed)

    def read(self) -> np.ndarray:
        """Each foot's force (n_feet, 3; N): the ground force on its points in its link's frame, plus noise."""
        F = self.plant.force
        out = np.empty((len(self.feet), 3))
        for k, (idx, bn) in enumerate(zip(self._points, self._bodies, strict=True)):
            out[k] = bn.getWorldTransform().matrix()[:3, :3].T @ F[idx].sum(axis=0)
        if self.sensing.noise_N > 0:
            out += self._rng.normal(0.0, self.sensing.noise_N, size=out.shape)
        return out
