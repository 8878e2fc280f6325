"""Every named scenario: the biped's and the quadruped's registries merged, names checked unique."""

from __future__ import annotations

from collections.abc import Mapping

from pipeline.errors import UnknownNameError

from .biped import BIPED_SCENARIOS
from .external import EXTERNAL_SCENARIOS
from .quadruped import QUADRUPED_SCENARIOS
from .scenario import Scenario

__all__ = ["SCENARIOS", "get_scenario"]


def _merge(*registries: Mapping[str, Scenario]) -> dict[str, Scenario]:
    out: dict[str, Scenario] = {}
    for registry in registries:
        for name, sc in registry.items():
            if name in out or name != sc.name:
                raise ValueError(f"scenario {name!r} is registered twice or under another name ({sc.name!r})")
            out[name] = sc
    return out


#: every scenario by name: the biped's (Section IV A-D), then the quadruped's (Section IV E)
SCENARIOS: dict[str, Scenario] = _merge(BIPED_SCENARIOS, QUADRUPED_SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """A scenario of :data:`SCENARIOS`, or of a robot we did not make (:data:`~.external.EXTERNAL_SCENARIOS`)."""
    try:
        return SCENARIOS[name]
    except KeyError:
        if name in EXTERNAL_SCENARIOS:
            return EXTERNAL_SCENARIOS[name]
        raise UnknownNameError("scenario", name, sorted(SCENARIOS) + sorted(EXTERNAL_SCENARIOS)) from None
