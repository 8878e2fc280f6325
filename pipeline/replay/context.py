"""Per-log replay context, built once per replay: the robot model, eq-16 weights, mass scale, foot layout."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import LogFormatError, MissingChannelError, ModelError, ModelMismatchError, UnknownNameError
from ..io.source import LogContext
from ..robot.inertias import inertias_from_json
from ..robot.model import RobotModel
from ..robot.profile import RobotProfile
from .config import ReplayConfig

__all__ = ["ReplayContext", "replay_model"]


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
