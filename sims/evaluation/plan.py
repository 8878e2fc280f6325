"""What the evaluation records: every scenario and controller under both plant profiles (``realistic``, the
headline, and ``ideal``) over seeds, the stepping push sweep, the quadruped's terrain instances and the
model-error runs, each long enough for its claim.

A :class:`Run` is one log: scenario, controller, profile, seed (``None``: the nominal run without variation),
push (the stepping sweep) and mass scale (the model-error study). :meth:`Run.scenario_value` is the scenario it
records (the profile, the seed's variation and push applied); a seed draws the physical variation
(:data:`~sims.scenarios.SEEDED_VARIATION`: the initial posture; the stepping push's onset within one stepping
period) and, under ``realistic``, the sensor noise and the model error; for the quadruped also the terrain
instance.

How many seeds per experiment and profile, which push magnitudes and directions, and how long the quadruped
walks are a :class:`Matrix`: :data:`FULL` for ``make evaluate``, :data:`QUICK` for ``--quick``. Their sizes
come from the 8-minute budget of ``make evaluate`` on 2 cores (measured costs in the README).

``duration_scale`` (``--quick``: 0.2) shortens every run to ``scale x`` its scenario's duration, but never below
what its claim needs to be measurable (:func:`run_duration_s`): the fast squat keeps its full 3 s (PD's fall
comes at about 2.4 s), a quadruped its first step, and nothing is shorter than :data:`MIN_RUN_S` (the calibration's
excitation, shortened, identifies little: its closed loop is measured at full length). A stepping sweep run lasts
until :data:`PUSH_SURVIVAL_S` after its push (:func:`sweep_duration_s`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from pipeline.errors import InputError

from ..scenarios import SCENARIOS, SEEDED_VARIATION, PushSchedule, Scenario

__all__ = ["AIM_FACTOR", "BUDGET_CPUS", "BUDGET_WALL_S", "CALIBRATION_SCENARIO", "FULL", "MASS_SCALES", "MIN_RUN_S",
           "MODEL_ERROR_CONTROLLER",
           "MODEL_ERROR_SCENARIO", "PROFILES", "PUSH_DURATION_S", "PUSH_FIRST_S", "PUSH_ONSET_WINDOW_S",
           "PUSH_SURVIVAL_S", "QUICK", "QUICK_SCALE", "SEEDS_AIM", "STEPPING", "Matrix", "Run", "model_error_runs",
           "nominal_model_run", "plan_runs", "run_duration_s", "sweep_duration_s"]

PROFILES = ("realistic", "ideal")  # the headline profile first
AIM_FACTOR = 2.0  # the aim: every ratio within this factor of the paper's
MASS_SCALES = (0.8, 0.9, 1.1, 1.2)  # controller model masses / true masses (the model-error study)
MODEL_ERROR_SCENARIO, MODEL_ERROR_CONTROLLER = "biped_squat_slow", "pdff"
PUSH_SURVIVAL_S = 1.0  # a push is survived when the robot has not fallen this long after it ends
MIN_RUN_S = 2.0  # shortest run: the squats' 1-cycle ramp, a quadruped step
QUICK_SCALE = 0.2
BUDGET_WALL_S, BUDGET_CPUS = 480.0, 2  # make evaluate's budget: 8 minutes on 2 cores, fresh logs
SEEDS_AIM = 10  # the aim: seeds per cell (fewer where the budget forces it: results.md says how many)
STEPPING = "biped_stepping"
CALIBRATION_SCENARIO = "biped_excitation"  # the closed-loop calibration's excitation log (realistic, seed 0)
# the stepping sweep's push: lateral, 150 ms, once per run; its onset drawn by the seed uniformly over one stepping
# period from PUSH_FIRST_S (the pattern's first period after its 1 s ramp: the shift over the right foot, right
# single support, the full shift over the left foot, left single support), so each magnitude meets every phase
PUSH_DURATION_S = 0.15
PUSH_FIRST_S = 1.0
PUSH_ONSET_WINDOW_S = 3.0
_END_MARGIN_S = 0.05  # past the survival window, so the window's last frame is in the log


@dataclass(frozen=True)
class Matrix:
    """How much the evaluation runs: seeds per experiment (scenario) and profile, the stepping sweep's push
    magnitudes (N; 0 is the no-push control) and directions (+1: +y, the robot's left; -1: -y), and the quadruped
    runs' length (s, at most the scenario's)."""

    seeds: Mapping[str, Mapping[str, int]]
    push_magnitudes_N: tuple[float, ...] = (0.0, 50.0, 100.0, 150.0, 200.0, 250.0)
    push_directions: tuple[int, ...] = (-1, 1)
    quadruped_s: float = 20.0
    figure_push: tuple[float, int] = (150.0, -1)  # the stepping run drawn as Fig. 9 (seed 0, realistic)

    def n_seeds(self, scenario: str, profile: str) -> int:
        return int(self.seeds.get(scenario, {}).get(profile, 0))


#: ``make evaluate``'s matrix, sized by the 8-minute budget on 2 cores (measured costs: the README's Results): the
#: realistic headline gets the seeds; the ideal plant (an upper bound, less variable) one or two; knee sparing (a
#: ratio of torques on a squat without contact changes, not a chaotic outcome) one. The stepping sweep runs 0 (the
#: control), 50, 150 and 250 N in both directions: with 3 seeds and 2 controllers 42 runs (each magnitude costs 12 runs
#: and about 30 s of the wall time). The quadruped walks 5 s of its 20 s crawl (its first five swings after the 0.5 s
#: settle): its 2 kHz plant and the terrain reflexes make it the costliest robot per simulated second (1.5-3 CPU s),
#: and at 10 s its 24 logs alone took 537 of the 982 recording CPU seconds
FULL = Matrix(seeds={
    "biped_stand": {"realistic": 1, "ideal": 1},
    "biped_squat_slow": {"realistic": 3, "ideal": 1},
    "biped_squat_fast": {"realistic": 5, "ideal": 2},
    "biped_knee_sparing": {"realistic": 1, "ideal": 1},
    CALIBRATION_SCENARIO: {"realistic": 1},
    STEPPING: {"realistic": 3, "ideal": 1},
    "quadruped_flat": {"realistic": 3, "ideal": 1},
    "quadruped_obstacles": {"realistic": 3, "ideal": 1},
    "quadruped_rockboard": {"realistic": 3, "ideal": 1},
}, push_magnitudes_N=(0.0, 50.0, 150.0, 250.0), quadruped_s=5.0)

QUICK = Matrix(seeds={name: {"realistic": 1, "ideal": int(name != CALIBRATION_SCENARIO)} for name in FULL.seeds},
               push_magnitudes_N=(0.0, 150.0, 250.0), quadruped_s=3.0)


@dataclass(frozen=True)
class Run:
    """One log the evaluation records (see the module docstring)."""

    scenario: str
    controller: str
    duration_s: float
    mass_scale: float = 1.0
    profile: str = "realistic"
    seed: int | None = 0
    push_N: float | None = None  # the stepping sweep: the push's magnitude (0: no push), None: the scenario's
    push_dir: int = 0
    figure: bool = field(default=False, compare=False)  # the (scenario, controller)'s headline log: the plain stem
    study: bool = field(default=False, compare=False)  # replayed in full (jumps, table) for the replay studies

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise InputError(f"profile must be one of {PROFILES}, got {self.profile!r}")

    @property
    def variant(self) -> str:
        """The sweep point's part of the stem (``push-y150``, ``push0``) or ``""``."""
        if self.push_N is None:
            return ""
        if self.push_N == 0:
            return "push0"
        return f"push{'+' if self.push_dir > 0 else '-'}y{self.push_N:g}"

    @property
    def stem(self) -> str:
        """``<scenario>_<controller>`` for the headline log (what the figures and notebooks read), the model-error
        runs ``..._mass<scale>``, every other ``<scenario>_<controller>[_<variant>]_<profile>_s<seed>``."""
        base = f"{self.scenario}_{self.controller}"
        if self.mass_scale != 1.0:
            return f"{base}_mass{self.mass_scale:g}"
        if self.figure:
            return base
        seed = "nominal" if self.seed is None else f"s{self.seed}"
        return "_".join(p for p in (base, self.variant, self.profile, seed) if p)

    def scenario_value(self) -> Scenario:
        """The scenario this run records: the profile, the seed (terrain, variation, noise, model error) and the
        sweep's push applied to the registry's."""
        sc = SCENARIOS[self.scenario].with_plant(self.profile)
        if self.seed is not None:
            variation = SEEDED_VARIATION
            if self.push_N is not None:
                variation = replace(variation, push_onset_s=PUSH_ONSET_WINDOW_S)
            sc = sc.with_overrides(seed=self.seed, variation=variation)
        if self.push_N is not None:
            push = None if self.push_N == 0 else PushSchedule(
                force_N=(0.0, self.push_dir * self.push_N, 0.0), duration_s=PUSH_DURATION_S, period_s=1e6,
                first_s=PUSH_FIRST_S, alternate=False)
            sc = sc.with_overrides(pushes=push)
        return sc

    def to_json(self) -> dict[str, object]:
        return {"scenario": self.scenario, "controller": self.controller, "duration_s": self.duration_s,
                "mass_scale": self.mass_scale, "profile": self.profile, "seed": self.seed, "push_N": self.push_N,
                "push_dir": self.push_dir}


def run_duration_s(sc: Scenario, duration_scale: float) -> float:
    """How long ``sc`` runs at ``duration_scale``: scaled, but long enough for its claim (module docstring)."""
    if not (math.isfinite(duration_scale) and 0 < duration_scale <= 1):
        raise InputError(f"duration_scale must be in (0, 1], got {duration_scale!r}")
    if duration_scale == 1.0 or sc.name == "biped_squat_fast":
        return sc.duration_s
    floor = MIN_RUN_S
    if sc.pushes is not None:
        floor = max(floor, sc.pushes.first_s + sc.pushes.duration_s + PUSH_SURVIVAL_S + 0.35)
    if sc.robot == "quadruped":
        floor = max(floor, 3.0)  # settle and the first step of the crawl
    return round(min(sc.duration_s, max(sc.duration_s * duration_scale, floor)), 3)


def sweep_duration_s(seed: int) -> float:
    """A stepping sweep run's length: to :data:`PUSH_SURVIVAL_S` after the end of the push this seed places (the
    no-push control of the same seed runs as long)."""
    delay = replace(SEEDED_VARIATION, push_onset_s=PUSH_ONSET_WINDOW_S).push_delay_s(seed)
    return round(PUSH_FIRST_S + delay + PUSH_DURATION_S + PUSH_SURVIVAL_S + _END_MARGIN_S, 3)


def _stepping_runs(matrix: Matrix, profile: str, n: int) -> list[Run]:
    runs = []
    for c in SCENARIOS[STEPPING].controllers:
        for seed in range(n):
            d = sweep_duration_s(seed)
            for mag in matrix.push_magnitudes_N:
                for direction in (matrix.push_directions if mag > 0 else (0,)):
                    head = seed == 0 and (mag, direction) == matrix.figure_push
                    runs.append(Run(STEPPING, c, d, profile=profile, seed=seed, push_N=mag, push_dir=direction,
                                    figure=head and profile == "realistic", study=head))
    return runs


def plan_runs(duration_scale: float = 1.0, scenarios: Sequence[str] | None = None,
              matrix: Matrix | None = None) -> list[Run]:
    """Every scenario x controller x profile x seed of ``matrix`` (default :data:`FULL`; only ``scenarios`` if
    given), the stepping sweep, then the model-error runs."""
    matrix = FULL if matrix is None else matrix
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    runs: list[Run] = []
    for name in names:
        sc = SCENARIOS[name]
        for profile in PROFILES:
            n = matrix.n_seeds(name, profile)
            if name == STEPPING:
                runs += _stepping_runs(matrix, profile, n)
                continue
            d = run_duration_s(sc, duration_scale)
            if sc.robot == "quadruped":
                d = min(d, matrix.quadruped_s)
            runs += [Run(name, c, d, profile=profile, seed=seed, figure=profile == "realistic" and seed == 0,
                         study=seed == 0) for c in sc.controllers for seed in range(n)]
    if MODEL_ERROR_SCENARIO in names:
        runs += model_error_runs(duration_scale)
    return runs


def model_error_runs(duration_scale: float) -> list[Run]:
    """The model-error study's runs: the slow squat with PD+FF at every mass scale of :data:`MASS_SCALES` on the
    ideal plant with seed 0 (the uniform mass scale is the only error; the reference is the ideal seed-0 run of
    the plan, :func:`nominal_model_run`)."""
    d = run_duration_s(SCENARIOS[MODEL_ERROR_SCENARIO], duration_scale)
    return [Run(MODEL_ERROR_SCENARIO, MODEL_ERROR_CONTROLLER, d, s, profile="ideal", seed=0, study=True)
            for s in MASS_SCALES]


def nominal_model_run(duration_scale: float) -> Run:
    """The model-error study's reference: the slow squat with PD+FF and the true masses, ideal plant, seed 0."""
    return Run(MODEL_ERROR_SCENARIO, MODEL_ERROR_CONTROLLER, run_duration_s(SCENARIOS[MODEL_ERROR_SCENARIO],
                                                                             duration_scale), profile="ideal", seed=0)
