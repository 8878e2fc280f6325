"""Replay a log: recompute ID torques and contact forces per frame, check the numerics, write the outputs.

Streams the log in batches of frames, so a log far longer than memory replays in bounded memory; per batch all
linear algebra is batched over the frames. Per frame it computes

- ``tau_id``: eq 15 (eq 16 with weights) from the logged ``q``, ``v``, ``qdd_des`` and contact set, and
  ``tau_ff_error = max |tau_id - tau_ff|`` against the logged feedforward (our own logs: machine precision);
- contact forces per foot from ``pred`` and the selected estimators (:mod:`.estimators`: ``momentum``,
  ``eq17-diff``, ``eq17-smooth``, ``eq6``, ``feasible``; the first is the replay's estimate ``est``), each compared
  with the ground truth when the log has it, over batches with context (:mod:`.window`);
- feasibility of ``pred`` and ``est`` and of the torques and velocities (:mod:`.feasibility`);
- constraint consistency ``||J_C v||`` and ``||J_C qdd_des + Jdot_C v||``;
- numerics: rank and condition of ``J_C`` and of ``S_u Q^T S^T``, under-actuation, eq-15 residual;
- continuity: jumps of raw and canonical ``Q``, ``P``, ``tau`` and ``J^T lambda`` between frames, classified.

Modules: :mod:`.config` (:class:`ReplayConfig`), :mod:`.context` (per log, built once), :mod:`.steps` (the frame
computation in named steps), :mod:`.estimators`, :mod:`.continuity`, :mod:`.result` (:class:`FrameResult`),
:mod:`.columns` (the table's names, defined once), :mod:`.summary`, :mod:`.sinks`, :mod:`.run` (the driver),
:mod:`.metrics` (what the paper reports, from the logged arrays), :mod:`.compare` (``fbid compare-estimators``).
"""

from .columns import table
from .config import ReplayConfig
from .context import ReplayContext, replay_model
from .estimators import ESTIMATORS, register_estimator
from .metrics import log_metrics
from .result import FrameResult, Jumps
from .run import ReplayedBatch, default_outputs, replay, replay_frames, run_replay
from .sinks import OUTPUTS, Sink
from .summary import ReplayEnd, SummaryAccumulator, format_summary, json_default

__all__ = [
    "ESTIMATORS",
    "OUTPUTS",
    "FrameResult",
    "Jumps",
    "ReplayConfig",
    "ReplayContext",
    "ReplayEnd",
    "ReplayedBatch",
    "Sink",
    "SummaryAccumulator",
    "default_outputs",
    "format_summary",
    "json_default",
    "log_metrics",
    "register_estimator",
    "replay",
    "replay_frames",
    "replay_model",
    "run_replay",
    "table",
]
