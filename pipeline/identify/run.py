"""``identify(logs, config)``: model calibration from logs, the inertial parameters identified in the constraint-free
space (Mistry, Schaal & Yamane, "Inertial parameter estimation of floating base humanoid systems using partial force
sensing", Humanoids 2009; ref. [13] of Mistry, Buchli & Schaal 2010).

Each log is read by the replay's own source (:func:`~pipeline.replay.sources.open_source`: fbid logs and robots' ROS
logs) and context; its frames' constraint-free rows are stacked (:mod:`.collect`); what the data identify is found and
the physically consistent parameters nearest to the data and the prior are solved for (:mod:`.solve`); the torque
residual is measured before and after on the held-out frames. The prior is the first log's model (an fbid log: the
model its controller used; a robot log: its URDF), or ``--urdf``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ..errors import InputError, ModelError, ModelMismatchError
from ..io.source import FrameSource
from ..replay.config import ReplayConfig
from ..replay.context import ReplayContext
from ..replay.sources import open_source
from ..robot.model import RobotModel
from ..state.source import RobotLogSource
from .accumulate import RowFactor
from .bodies import Body, body_list
from .collect import LogRows, collect
from .regressor import reference_rows
from .solve import IDENTIFIED_STD, PRIOR_STD, Directions, ParameterSpace, Solution, Subspaces, analyse, solve

__all__ = ["ACCELERATIONS", "IdentificationResult", "IdentifyConfig", "Prior", "identify"]

REFERENCE_STATES = 3  # random states per contact set for the reference null spaces: this many x the needed rows
#: Rounds of holding at zero the friction parameters the data ask to be negative (an artefact: friction takes up
#: whatever is proportional to the joint velocity or its sign, such as a slightly mistimed acceleration) and
#: refitting the rest; a held parameter stays held, so the rounds end.
MAX_FRICTION_ROUNDS = 4
ACCELERATIONS = ("forward", "smooth")
_KINEMATICS_ATOL = 1e-9  # m / rad: joint placements of the prior and a log's model must agree to this


@dataclass(frozen=True)
class IdentifyConfig:
    """How to identify: ``holdout`` (the last fraction of each log's frames, by time, held out for the residual
    check; 0: none), ``friction`` (Coulomb + viscous per joint as extra regressors), the replay's config (contacts,
    eq-16 weights of the per-joint residual, the robot-log options; ``replay.robot.urdf``: the prior URDF), and an
    fbid log's ``acceleration``: the forward difference of its velocities (exact for a noise-free simulation) or
    the zero-phase smoothing derivative at ``replay.force_cutoff_hz`` with ``v`` and the torque smoothed alike (a
    log of noisy sensors; a robot log always has its own smoothed state)."""

    holdout: float = 0.3
    friction: bool = True
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    acceleration: str = "forward"  # an fbid log's: "forward" difference, or "smooth" (replay.force_cutoff_hz)
    stick_radps: float = 0.0  # joints slower than this are taken as in stiction (their torque unknown); 0: none
    identified_std: float = IDENTIFIED_STD  # a direction whose estimate's deviation is below this is identified

    def __post_init__(self) -> None:
        if not (isinstance(self.holdout, int | float) and 0.0 <= self.holdout < 0.9):
            raise InputError(f"--holdout must be a fraction in [0, 0.9), got {self.holdout!r}")
        if self.acceleration not in ACCELERATIONS:
            raise InputError(f"--acceleration must be one of {', '.join(ACCELERATIONS)}, got {self.acceleration!r}")
        stick = self.stick_radps
        if not (isinstance(stick, int | float) and math.isfinite(stick) and stick >= 0):
            raise InputError(f"--stiction-radps must be a number >= 0, got {self.stick_radps!r}")
        if not (isinstance(self.identified_std, int | float) and 0.0 < self.identified_std < PRIOR_STD):
            raise InputError(f"--identified-std must be in (0, {PRIOR_STD:g}) (the prior's deviation), got "
                             f"{self.identified_std!r}")


@dataclass(frozen=True)
class Prior:
    """The prior model: its Pinocchio model, the URDF text the calibrated URDF is written from, and where it came
    from (for the report)."""

    model: RobotModel
    xml: str
    origin: str
    bodies: tuple[Body, ...]


@dataclass(frozen=True)
class IdentificationResult:
    """Everything ``fbid identify`` reports (:mod:`.report`): the prior, the parameter space, the subspaces and the
    data's directions, the solution, and each log's rows (frame counts, held-out residuals)."""

    prior: Prior
    space: ParameterSpace
    subspaces: Subspaces
    directions: Directions
    solution: Solution
    logs: tuple[LogRows, ...]
    config: IdentifyConfig

    @property
    def x_prior(self) -> np.ndarray:
        return self.space.x0

    def params(self, x: np.ndarray) -> np.ndarray:
        """``(n_bodies, 10)`` body parameters of ``x``."""
        return x[: self.space.n_pi].reshape(-1, 10)

    def residuals(self) -> dict[str, dict[str, float]]:
        """RMS of the constraint-free residual (N m) of the training and held-out rows, prior and identified."""
        width = self.space.T.shape[0] + 1
        train = RowFactor.merged([b for lr in self.logs for b in lr.train], width)
        test = RowFactor.merged([lr.test for lr in self.logs], width)
        return {name: {"prior": f.rms(self.space.x0), "identified": f.rms(self.solution.x), "rows": float(f.rows)}
                for name, f in (("train", train), ("test", test))}

    def joint_residuals(self) -> dict[str, dict[str, float]]:
        """Per joint, RMS of ``tau - tau_pred`` (N m) over the held-out frames, prior and identified."""
        width = self.space.T.shape[0] + 1
        out = {}
        for j, name in enumerate(self.space.joints):
            f = RowFactor.merged([lr.test_joints[j] for lr in self.logs], width)
            out[name] = {"prior": f.rms(self.space.x0), "identified": f.rms(self.solution.x)}
        return out


def _same_kinematics(a: pin.Model, b: pin.Model, what: str) -> None:
    """:class:`ModelMismatchError` unless ``a`` and ``b`` have the same joints, tree and joint motions (compared at
    three seeded random configurations)."""
    if tuple(a.names) != tuple(b.names) or tuple(a.parents) != tuple(b.parents):
        raise ModelMismatchError(f"{what}: the joints differ from the prior's ({list(a.names)[1:]} vs "
                                 f"{list(b.names)[1:]})")
    rng = np.random.default_rng(0)
    da, db = a.createData(), b.createData()
    for _ in range(3):
        q = pin.neutral(a)
        q[7:] = rng.uniform(-1.0, 1.0, a.nq - 7)
        pin.forwardKinematics(a, da, q)
        pin.forwardKinematics(b, db, q)
        for j in range(1, a.njoints):
            if not da.oMi[j].isApprox(db.oMi[j], _KINEMATICS_ATOL):
                raise ModelMismatchError(f"{what}: joint {a.names[j]!r} is placed or moves differently than in the "
                                         "prior (the kinematics must be the same; only inertias are identified)")


def _prior(first: FrameSource, ctx: ReplayContext, config: IdentifyConfig) -> Prior:
    """The prior: ``--urdf`` (with the log's contacts and the replay's mass scale) or the first log's model."""
    urdf = config.replay.robot.urdf
    if isinstance(first, RobotLogSource):
        xml, origin = first.log.urdf_text, first.log.setup.urdf_source
        model = ctx.model
    elif urdf is not None:
        try:
            xml = Path(urdf).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"{urdf}: cannot read the URDF: {getattr(err, 'strerror', None) or err}") from err
        if "<robot" not in xml:  # (from_urdf would take the text for a file name)
            raise ModelError(f"{urdf}: not a URDF (no <robot> element)")
        try:
            model = RobotModel.from_urdf(xml, ctx.log.robot.all_contacts, mass_scale=ctx.mass_scale)
        except ModelError as err:
            raise ModelError(f"{urdf}: {err}") from err
        origin = f"--urdf {urdf}"
        _same_kinematics(ctx.model.model, model.model, str(urdf))
    else:
        xml, model = ctx.log.robot.urdf_xml, ctx.model
        origin = f"the model of {ctx.log.source}" + (f" (masses x {ctx.mass_scale:g})" if ctx.mass_scale != 1 else "")
    return Prior(model, xml, origin, body_list(model.model, xml))


def _frame_count(path: Path, config: IdentifyConfig, source: FrameSource) -> int:
    """The log's frame count: the source's, else counted in a pass of its own."""
    n = source.frame_count
    if n is not None:
        return int(n)
    with open_source(path, config.replay.robot) as again:
        return sum(b.n_frames for b in again.batches(config.replay.batch_frames))


def _friction_scale(logs: Sequence[LogRows]) -> np.ndarray:
    """``(2n,)`` the scales of the friction coordinates: RMS torque (N m), RMS torque / RMS velocity (N m s/rad)."""
    frames = max(sum(lr.frames["train"] for lr in logs), 1)
    tau_rms = np.sqrt(sum(lr.tau_sq for lr in logs) / frames)
    qd_rms = np.sqrt(sum(lr.qd_sq for lr in logs) / frames)
    s_c = np.maximum(tau_rms, 1e-6)
    return np.concatenate([s_c, s_c / np.maximum(qd_rms, 1e-3)])


def identify(logs: Sequence[str | Path], config: IdentifyConfig = IdentifyConfig(),
             progress: Callable[[str], None] | None = None) -> IdentificationResult:
    """Identify the inertial parameters (and friction) of ``logs``' robot (module docstring). The linear algebra runs
    on one BLAS thread (:mod:`.accumulate`: its matrices are small)."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(logs, config, progress)


def _identify(logs: Sequence[str | Path], config: IdentifyConfig,
              progress: Callable[[str], None] | None) -> IdentificationResult:
    if not logs:
        raise InputError("no logs given")
    say = progress or (lambda msg: None)
    rows: list[LogRows] = []
    prior: Prior | None = None
    for path in map(Path, logs):
        with open_source(path, config.replay.robot) as source:
            ctx = ReplayContext.build(source.context, config.replay, bool(getattr(source, "has_truth", False)))
            if prior is None:
                prior = _prior(source, ctx, config)
            else:
                _same_kinematics(prior.model.model, ctx.model.model, str(path))
            n = _frame_count(path, config, source)
            say(f"{path}: {n} frames")
            smooth_hz = config.replay.force_cutoff_hz if config.acceleration == "smooth" else None
            rows.append(collect(source, ctx, n, config.holdout, config.friction, config.replay.batch_frames, smooth_hz,
                                config.stick_radps))
    assert prior is not None
    used = sum(lr.frames["train"] for lr in rows)
    if used == 0:
        raise InputError(f"{', '.join(map(str, logs))}: no frame is usable for identification (every frame is "
                         "near a contact switch, a push or a fall, or has no acceleration)")
    space = ParameterSpace.build(prior.bodies, prior.model.joint_names, _friction_scale(rows) if config.friction
                                 else None)
    sets = sorted(set().union(*(lr.contact_sets for lr in rows)))
    need = -(-(space.n_z + 1) // max(prior.model.nv - 12, 1))
    flight = reference_rows(prior.model, [()], config.friction, REFERENCE_STATES * need)
    contact = reference_rows(prior.model, sets, config.friction, REFERENCE_STATES * need)
    say(f"{used} training frames, {space.n_z} parameters, {len(sets)} contact sets")
    blocks = [b for lr in rows for b in lr.train]
    subspaces, directions = analyse(space, blocks, flight, contact, config.identified_std)
    for _ in range(MAX_FRICTION_ROUNDS):  # friction the data ask to be negative: held at 0, the rest refit
        negative = space.negative_friction(directions.D[:, directions.identified] @ directions.w[directions.identified])
        if not negative.any():
            break
        space = space.with_fixed(negative)
        subspaces, directions = analyse(space, blocks, flight, contact, config.identified_std)
    solution = solve(space, directions)
    if not np.all(np.isfinite(solution.x)):
        raise ModelError("the identification did not converge to finite parameters")
    return IdentificationResult(prior, space, subspaces, directions, solution, tuple(rows), config)
