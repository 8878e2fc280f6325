"""Named scenarios: every parameter of an experiment in one value (:class:`Scenario`).

- :mod:`~sims.scenarios.scenario`: the scenario type, pushes, fall criteria, terrain, control rates;
- :mod:`~sims.scenarios.biped`: the biped's squats, knee sparing and stepping (Section IV A-D);
- :mod:`~sims.scenarios.quadruped`: the quadruped's crawl over unperceived terrain (Section IV E);
- :mod:`~sims.scenarios.registry`: both merged into :data:`SCENARIOS`.
"""

from .biped import BIPED_SCENARIOS
from .quadruped import QUADRUPED_SCENARIOS
from .registry import SCENARIOS, get_scenario
from .scenario import (
    CONTROL_DT_NS,
    NO_VARIATION,
    SEEDED_VARIATION,
    SIM_DT_NS,
    FallCriteria,
    MotionSource,
    PlannedSource,
    PushSchedule,
    Scenario,
    TerrainSpec,
    Variation,
)

__all__ = ["BIPED_SCENARIOS", "CONTROL_DT_NS", "NO_VARIATION", "QUADRUPED_SCENARIOS", "SCENARIOS", "SEEDED_VARIATION",
           "SIM_DT_NS", "FallCriteria", "MotionSource", "PlannedSource", "PushSchedule", "Scenario", "TerrainSpec",
           "Variation", "get_scenario"]
