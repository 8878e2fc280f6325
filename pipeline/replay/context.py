"""Per-log replay context, built once per replay: the robot model, eq-16 weights, mass scale, foot layout."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..dynamics.feasibility import FeasibilityTolerances
from ..errors import LogFormatError, MissingChannelError, ModelError, ModelMismatchError, UnknownNameError
from ..io.source import LogContext
from ..robot.inertias import inertias_from_json
from ..robot.model import RobotModel
from ..robot.profile import FootProfile, RobotProfile, _points_in_frame
from ..robot.spec import FRAME_SUFFIX
from .config import ReplayConfig

__all__ = ["ReplayContext", "moment_feet", "replay_model"]


def moment_feet(log: LogContext) -> tuple[str, ...]:
    """The feet of ``log`` whose contact is their 6-D frame (``<foot>_frame`` among the contact names)."""
    return tuple(f for f in log.feet if f + FRAME_SUFFIX in log.contact_names)


def _logged_weights(log: LogContext) -> Mapping[str, float]:
    """The log's own eq-16 weights (untrusted: checked like ``--weights``)."""
    logged = log.controller_parameters.get("weights")
    weights = logged if isinstance(logged, Mapping) else {}
    for name, val in weights.items():
        if isinstance(val, bool) or not isinstance(val, int | float) or not (math.isfinite(val) and val > 0):
            raise LogFormatError(f"log parameters: controller weight of joint {name!r} must be a positive "
                                 f"number, got {val!r}")
    return weights


def replay_model(log: LogContext, config: ReplayConfig) -> tuple[RobotModel, np.ndarray | None, float]:
    """The Pinocchio model, eq-16 weights (model joint order) and mass scale a replay uses: the log controller's
    model (its mass scale and per-body parameters, ``model_body_inertias``), or the URDF's with masses x
    ``config.model_mass_scale`` when that is given."""
    scale = config.model_mass_scale
    bodies = None
    if scale is None:
        logged = log.controller_parameters.get("model_mass_scale", 1.0)
        scale = float(logged) if isinstance(logged, int | float) and logged > 0 else 1.0
        if (logged_bodies := log.controller_parameters.get("model_body_inertias")) is not None:
            try:
                bodies = inertias_from_json(logged_bodies, f"{log.source}: parameters controller.model_body_inertias")
            except ModelError as err:
                raise LogFormatError(str(err)) from err
    try:
        model = log.robot.model(mass_scale=scale, body_inertias=bodies)
    except UnknownNameError as err:
        raise LogFormatError(f"{log.source}: parameters controller.model_body_inertias: {err}") from err
    if tuple(model.joint_names) != tuple(log.joint_names):
        raise ModelMismatchError(
            f"log joint order {list(log.joint_names)} differs from the model's {list(model.joint_names)}"
        )
    weights = config.weights if config.weights is not None else _logged_weights(log)
    w = None
    if weights:
        w = np.ones(model.n_joints)
        for name, val in weights.items():
            w[model.joint_index(str(name))] = float(val)
    return model, w, scale


@dataclass
class ReplayContext:
    """Everything per log the replay steps need, built once (:meth:`build`): the log's context, the config,
    the model (masses x ``mass_scale``), the weights, which foot each contact and truth point belongs to, and the
    robot's limits and feet (``profile``)."""

    log: LogContext
    config: ReplayConfig
    model: RobotModel
    weights: np.ndarray | None
    mass_scale: float
    has_truth: bool
    foot_of: dict[str, int]
    truth_foot: np.ndarray  # (P,) foot index of each truth point (-1: none)
    profile: RobotProfile  # the robot's limits and feet (the log's own, else from its robot spec and URDF)
    _aggregation: dict[tuple[str, ...], np.ndarray] = field(default_factory=dict, repr=False)
    _wrench_maps: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    @classmethod
    def build(cls, log: LogContext, config: ReplayConfig, has_truth: bool) -> ReplayContext:
        model, weights, scale = replay_model(log, config)
        unknown = [c for c in (*log.contact_names, *log.truth_point_names) if c not in model.contacts]
        if unknown:
            raise ModelMismatchError(f"log names contacts the robot spec does not define: {unknown}")
        if config.contacts == "truth" and not has_truth:
            raise MissingChannelError(f"{log.source}: --contacts truth needs /fbid/contact_truth, which the log lacks")
        foot_of = log.foot_of()
        truth_foot = np.array([foot_of.get(p, -1) for p in log.truth_point_names], dtype=int)
        profile = log.profile or RobotProfile.from_spec(log.robot, model, friction_coefficient=log.friction_coefficient)
        return cls(log, config, model, weights, scale, has_truth, foot_of, truth_foot, profile)

    @property
    def feet(self) -> tuple[str, ...]:
        return self.log.feet

    @property
    def moment_feet(self) -> tuple[str, ...]:
        """Feet whose contact in the log is their 6-D frame (``<foot>_frame``): their moments are reported."""
        return moment_feet(self.log) if self.config.contacts == "log" else ()

    def moment_aggregation(self, names: tuple[str, ...], m_max: int) -> np.ndarray:
        """``(3 n_feet, m_max)`` matrix picking the moment rows of each 6-D foot-frame contact into its foot."""
        key = ("moment", *names, str(m_max))
        A = self._aggregation.get(key)
        if A is None:
            A = np.zeros((3 * len(self.feet), m_max))
            row = 0
            for n in names:
                c = self.model.contacts[n]
                foot = self.foot_of.get(n)
                if c.kind == "frame" and foot is not None:
                    A[3 * foot : 3 * foot + 3, row + 3 : row + 6] = np.eye(3)
                row += c.rows
            self._aggregation[key] = A
        return A

    @property
    def foot_profiles(self) -> tuple[FootProfile, ...]:
        """The profile's feet in the order of :attr:`feet` (the per-foot arrays)."""
        return tuple(self.profile.foot(name) for name in self.feet)

    @property
    def mu(self) -> float | None:
        """The friction coefficient of the checks: ``--mu``, else the profile's (the log's ground's), else None."""
        return self.config.mu if self.config.mu is not None else self.profile.friction_coefficient

    @property
    def tolerances(self) -> FeasibilityTolerances:
        return FeasibilityTolerances.for_weight(self.model.total_mass_kg * 9.81)

    def wrench_map(self, names: tuple[str, ...], m_max: int) -> tuple[np.ndarray, np.ndarray]:
        """For a contact set: ``G (6 n_feet, m_max)`` taking the contact forces, each 3-vector rotated into its
        foot's local axes, to each foot's local wrench ``(f, m)`` about its frame origin; and ``(m_max / 3,)`` the
        foot of each 3-vector of ``lambda`` (-1: none)."""
        key = (*names, str(m_max))
        cached = self._wrench_maps.get(key)
        if cached is None:
            feet = self.foot_profiles
            G = np.zeros((6 * len(feet), m_max))
            foot_of = np.full(m_max // 3, -1)
            row = 0
            for n in names:
                i = self.foot_of.get(n)
                rows = self.model.contacts[n].rows
                if i is not None:
                    frame = feet[i].frame
                    o = _points_in_frame(self.model, frame, [n])[0] if frame is not None else np.zeros(3)
                    lever = np.array([[0.0, -o[2], o[1]], [o[2], 0.0, -o[0]], [-o[1], o[0], 0.0]])
                    G[6 * i : 6 * i + 3, row : row + 3] = np.eye(3)
                    if frame is not None:
                        G[6 * i + 3 : 6 * i + 6, row : row + 3] = lever  # o x f
                    if rows == 6:
                        G[6 * i + 3 : 6 * i + 6, row + 3 : row + 6] = np.eye(3)
                    foot_of[row // 3 : (row + rows) // 3] = i
                row += rows
            cached = self._wrench_maps[key] = (G, foot_of)
        return cached

    def aggregation(self, names: tuple[str, ...], m_max: int) -> np.ndarray:
        """``(3 n_feet, m_max)`` matrix summing the force part of each contact into its foot."""
        key = (*names, str(m_max))
        A = self._aggregation.get(key)
        if A is None:
            A = np.zeros((3 * len(self.feet), m_max))
            row = 0
            for n in names:
                foot = self.foot_of.get(n)
                if foot is not None:
                    A[3 * foot : 3 * foot + 3, row : row + 3] = np.eye(3)
                row += self.model.contacts[n].rows
            self._aggregation[key] = A
        return A
