"""One module per experiment, each whole: the paper's numbers, its claims, why ours differs, its
results.json entry, its results.md section and its figure.

Paper experiments (Mistry, Buchli & Schaal 2010, Section IV): :mod:`.squat_slow` (Fig. 4),
:mod:`.squat_fast` (Fig. 5), :mod:`.knee_sparing` (Figs. 6-7), :mod:`.stepping` (Fig. 9),
:mod:`.quadruped` (Fig. 11). Studies the paper did not make: :mod:`.contact_forces` (eq 17 vs eq 6
against the ground truth), :mod:`.continuity` (Q vs the projector and the torque), :mod:`.model_error`
(the controller's masses off by +-10% and +-20%), :mod:`.feasibility` (forces and torques a robot could produce),
:mod:`.estimators` (the contact-force estimators under noise), :mod:`.calibration` (the controller's model identified
from a realistic log, and the controller re-run with it).
"""

from typing import Any

from . import (
    calibration,
    contact_forces,
    continuity,
    estimators,
    feasibility,
    knee_sparing,
    model_error,
    quadruped,
    squat_fast,
    squat_slow,
    stepping,
)
from .common import Experiment, FigureInputs, Measured

__all__ = ["EXPERIMENTS", "PAPER", "PAPER_EXPERIMENTS", "STUDIES", "Experiment", "FigureInputs", "Measured"]

#: the paper's experiments, in the order of results.json and results.md
PAPER_EXPERIMENTS: tuple[Experiment, ...] = (squat_slow.EXPERIMENT, squat_fast.EXPERIMENT, knee_sparing.EXPERIMENT,
                                             stepping.EXPERIMENT, quadruped.EXPERIMENT)
#: studies of the replay the paper did not make (they read the replay table, after the paper's experiments)
STUDIES: tuple[Experiment, ...] = (contact_forces.EXPERIMENT, continuity.EXPERIMENT, model_error.EXPERIMENT,
                                   feasibility.EXPERIMENT, estimators.EXPERIMENT, calibration.EXPERIMENT)
EXPERIMENTS = PAPER_EXPERIMENTS + STUDIES

#: the paper's numbers (Mistry, Buchli & Schaal, ICRA 2010, Section IV and Figs. 4-11), by results key
PAPER: dict[str, Any] = {e.key: e.paper for e in PAPER_EXPERIMENTS if e.paper is not None}
