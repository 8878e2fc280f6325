"""Shared fixtures: the two bundled robots and one factory of short recorded logs (:func:`short_log`, cached for
the session). Plain helpers (the log-header builder, seeded random states) are in ``helpers.py``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

import sims.robots
from pipeline import LogWriter, RobotModel, RobotSpec


@pytest.fixture(scope="session")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``short_log(scenario="biped_stand", controller="pdff", duration_s=0.3, chunk_size=None) -> Path``: a real
    recording, made once per session for each argument set (treat it as read-only: copy it to change it)."""
    from sims.run import McapSink, prepare, simulate
    from sims.scenarios import get_scenario

    root = tmp_path_factory.mktemp("short_logs")
    cache: dict[tuple[str, str, float, int | None], Path] = {}

    def make(scenario: str = "biped_stand", controller: str = "pdff", duration_s: float = 0.3,
             chunk_size: int | None = None) -> Path:
        key = (scenario, controller, duration_s, chunk_size)
        if key not in cache:
            path = root / f"{scenario}_{controller}_{duration_s:g}s_{chunk_size or 'default'}.mcap"
            setup = prepare(get_scenario(scenario), controller, duration_s=duration_s)
            options = {} if chunk_size is None else {"chunk_size": chunk_size}
            with LogWriter(path, setup.header, **options) as w:
                simulate(setup, McapSink(w))
            cache[key] = path
        return cache[key]

    return make


@pytest.fixture(scope="session")
def biped_spec() -> RobotSpec:
    return sims.robots.load("biped")


@pytest.fixture(scope="session")
def quadruped_spec() -> RobotSpec:
    return sims.robots.load("quadruped")


@pytest.fixture(scope="session")
def biped(biped_spec: RobotSpec) -> RobotModel:
    return biped_spec.model()


@pytest.fixture(scope="session")
def quadruped(quadruped_spec: RobotSpec) -> RobotModel:
    return quadruped_spec.model()


#: The longest test files (measured with ``pytest --durations``), collected first. ``make test`` runs
#: ``--dist loadfile``: each file goes whole to the next free worker in collection order, so the longest first lets
#: the two workers finish together (the evaluation file alone is about a third of the suite's time; collected last,
#: as the alphabet has it, it starts when the other worker is nearly done). Only the order changes.
LONGEST_FIRST = (
    "tests/sims/evaluation/test_evaluation_report.py",
    "tests/sims/scenarios/test_scenarios_biped.py",
    "tests/sims/scenarios/test_scenarios_quadruped.py",
    "tests/sims/evaluation/test_calibration.py",
    "tests/pipeline/batch/test_batch.py",
    "tests/pipeline/test_robot_logs.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {path: k for k, path in enumerate(LONGEST_FIRST)}
    root = config.rootpath

    def order(item: pytest.Item) -> int:
        try:
            return rank.get(item.path.relative_to(root).as_posix(), len(rank))
        except ValueError:  # (a test outside the repository)
            return len(rank)

    items.sort(key=order)  # stable: each file keeps its own order
