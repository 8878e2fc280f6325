"""How to replay a log: :class:`ReplayConfig`, frozen and validated where it is built."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..dynamics.checks import JumpThresholds
from ..errors import InputError
from ..state.source import RobotLogOptions

__all__ = ["DEFAULT_FORCE_ESTIMATORS", "ReplayConfig"]

#: What ``fbid replay`` estimates by default, the first being the replay's estimate ``est`` (README: why).
DEFAULT_FORCE_ESTIMATORS = ("momentum", "eq17-diff", "eq17-smooth", "eq6", "feasible")


@dataclass(frozen=True)
class ReplayConfig:
    """How to replay. ``None`` fields fall back to what the log says (else the neutral choice).

    - ``weights``: eq-16 joint weights by name (small = spared); ``None``: the log's controller
      weights if it records any, else W = I; ``{}``: W = I whatever the log says.
    - ``model_mass_scale``: the replay model's link masses x this; ``None``: the log controller's
      own model scale (so its feedforward is reproduced), else 1.
    - ``contacts``: ``"log"`` (the controller's belief) or ``"truth"`` (points whose ground-truth
      normal force exceeds ``truth_contact_threshold_N``).
    - ``robot``: how to read a robot's ROS log (robot, feet, topics, estimation; fbid logs ignore it).
    - ``force_estimators``: the contact-force estimators to run (:data:`pipeline.replay.estimators.ESTIMATORS`
      names), the first being the replay's estimate ``est``; ``pred`` is always computed.
    - ``force_cutoff_hz``: the -3 dB bandwidth of ``eq17-smooth`` and ``momentum``.
    - ``mu``: the friction coefficient of the feasibility checks and ``feasible`` (None: the robot profile's,
      else the log's ground's); ``feasibility``: run the checks.
    """

    weights: Mapping[str, float] | None = None
    model_mass_scale: float | None = None
    contacts: str = "log"
    truth_contact_threshold_N: float = 1.0
    batch_frames: int = 2048
    thresholds: JumpThresholds = field(default_factory=JumpThresholds)
    jumps: bool = True
    robot: RobotLogOptions = field(default_factory=RobotLogOptions)
    force_estimators: tuple[str, ...] = DEFAULT_FORCE_ESTIMATORS
    force_cutoff_hz: float = 20.0
    mu: float | None = None
    feasibility: bool = True

    def __post_init__(self) -> None:
        from .estimators import ESTIMATORS

        object.__setattr__(self, "force_estimators", tuple(dict.fromkeys(self.force_estimators)))
        for name in self.force_estimators:
            if name not in ESTIMATORS:
                raise InputError(f"unknown force estimator {name!r}; valid: {', '.join(ESTIMATORS)}")
        if not (isinstance(self.force_cutoff_hz, int | float) and math.isfinite(self.force_cutoff_hz)
                and self.force_cutoff_hz > 0):
            raise InputError(f"force_cutoff_hz must be a positive number, got {self.force_cutoff_hz!r}")
        if self.mu is not None and not (math.isfinite(self.mu) and self.mu > 0):
            raise InputError(f"--mu must be a positive number, got {self.mu!r}")
        if self.contacts not in ("log", "truth"):
            raise InputError(f"contacts must be 'log' or 'truth', got {self.contacts!r}")
        if self.model_mass_scale is not None and not (
            math.isfinite(self.model_mass_scale) and self.model_mass_scale > 0
        ):
            raise InputError(f"model mass scale must be a positive number, got {self.model_mass_scale!r}")
        if self.weights is not None:
            for name, w in self.weights.items():
                if not (isinstance(w, int | float) and math.isfinite(w) and w > 0):
                    raise InputError(f"weight of joint {name!r} must be a positive number, got {w!r}")
        if not (isinstance(self.batch_frames, int) and self.batch_frames > 0):
            raise InputError(f"batch_frames must be a positive int, got {self.batch_frames!r}")
        if not (math.isfinite(self.truth_contact_threshold_N) and self.truth_contact_threshold_N >= 0):
            raise InputError("truth_contact_threshold_N must be >= 0")

