"""The log cache: a log is reused when it is *current*, else recorded again.

The manifest ``<logs>/evaluation.json`` holds, per log, a fingerprint of what would be recorded (the
scenario's parameters with the run's plant profile, seed, variation and push, the controller, run
duration, model mass scale, and the source of every module the recording depends on,
:data:`RECORDING_SOURCES`) and the run's simulation speed (simulated / wall-clock seconds). A log is
current when its manifest entry has the same fingerprint and the log itself opens, carries the same
scenario, controller, run duration, mass scale, profile and seed, and ends with an ``end`` event (a
killed run is recorded again).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import FbidError

from .plan import Run

__all__ = ["RECORDING_SOURCES", "Manifest", "clean_json", "code_hash", "fingerprint", "log_is_complete",
           "recording_files", "write_text"]

#: what a recording depends on: packages (every .py, .urdf and .json file below them, and the C of the compiled
#: kernels the controller calls) and modules
RECORDING_SOURCES = ("sims.plant", "sims.control", "sims.scenarios", "sims.run", "sims.robots",
                     "pipeline.robot", "pipeline.dynamics", "pipeline.io")
_SOURCE_SUFFIXES = (".py", ".urdf", ".json", ".c")


def recording_files() -> list[Path]:
    """The files of :data:`RECORDING_SOURCES` (a source that no longer exists is an error, not skipped)."""
    files: list[Path] = []
    for name in RECORDING_SOURCES:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise ModuleNotFoundError(f"recording source {name!r} does not exist: update RECORDING_SOURCES")
        origin = Path(spec.origin)
        if spec.submodule_search_locations:  # a package: every source file below it
            files += sorted(p for p in origin.parent.rglob("*") if p.suffix in _SOURCE_SUFFIXES and p.is_file()
                            and "__pycache__" not in p.parts)
        else:
            files.append(origin)
    return files


def code_hash() -> str:
    """sha256 of the recording's source files (their paths relative to the repository and their bytes)."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for f in recording_files():
        h.update(f.resolve().relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def fingerprint(run: Run, code_hash: str) -> str:
    """What a log of ``run`` would be: its scenario's parameters (profile, seed, variation, push included), the
    run (controller, duration, model scale, ...), the code."""
    blob = json.dumps({"scenario": run.scenario_value().parameters(), "run": run.to_json(), "code": code_hash},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def log_is_complete(path: Path, run: Run) -> bool:
    """The log at ``path`` opens, is of ``run`` (scenario, controller, duration, mass scale, profile, seed) and
    has its end."""
    from pipeline import open_log

    try:
        with open_log(path) as log:
            h = log.header
            ok = (h.scenario == run.scenario and h.controller == run.controller
                  and h.parameters.get("run_duration_s") == run.duration_s
                  and (h.parameters.get("controller") or {}).get("model_mass_scale") == run.mass_scale
                  and (h.parameters.get("plant") or {}).get("name") == run.profile
                  and h.seed == (0 if run.seed is None else run.seed))
            return ok and any(e.kind == "end" for e in log.events())
    except (FbidError, OSError):
        return False


def clean_json(x: Any) -> Any:
    """JSON-able with no NaN/inf (those become null)."""
    if isinstance(x, dict):
        return {str(k): clean_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_text(path: Path, text: str) -> None:
    """Write ``path`` as ``<path>.part`` and rename it: never a half-written file."""
    part = path.with_name(path.name + ".part")
    part.write_text(text)
    part.replace(path)


class Manifest:
    """``<logs>/evaluation.json``: per log stem, its fingerprint and how its recording went."""

    def __init__(self, logs_dir: Path) -> None:
        self.path = logs_dir / "evaluation.json"
        self.code = code_hash()
        try:
            self.entries: dict[str, Any] = json.loads(self.path.read_text()) if self.path.exists() else {}
        except (OSError, ValueError):
            self.entries = {}  # unreadable: every log is recorded again

    def current(self, run: Run, log: Path) -> Mapping[str, Any] | None:
        """The entry of ``run`` if its log at ``log`` is current (module docstring), else None."""
        entry = self.entries.get(run.stem)
        if (log.exists() and entry is not None and entry.get("fingerprint") == fingerprint(run, self.code)
                and log_is_complete(log, run)):
            return entry
        return None

    def store(self, run: Run, recorded: Mapping[str, Any]) -> dict[str, Any]:
        """Record ``run``'s new entry (its fingerprint, the run, ``recorded``) and save the manifest."""
        entry = {"fingerprint": fingerprint(run, self.code), **run.to_json(), **recorded}
        self.entries[run.stem] = entry
        write_text(self.path, json.dumps(clean_json(self.entries), indent=2, sort_keys=True))
        return entry
