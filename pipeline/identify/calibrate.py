"""``fbid identify``'s library call: identify from logs, write the calibrated URDF, the report and the summary.

Outputs are written as ``<name>.part`` and renamed when complete (:mod:`pipeline.io.files`); nothing is written
unless the identification succeeded. An output path that is an input (a log, the prior URDF) is refused.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io.files import write_text_atomic
from .report import markdown, summary
from .run import IdentificationResult, IdentifyConfig, identify
from .urdf_out import with_inertials

__all__ = ["calibrate", "calibrated_urdf"]

_SUFFIX = {"urdf": ".urdf", "report": ".md", "summary": ".json"}


def _same(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))


def _check_outputs(outputs: dict[str, Path | None], inputs: Sequence[Path]) -> None:
    for kind, path in outputs.items():
        if path is None:
            continue
        if path.suffix != _SUFFIX[kind]:
            raise InputError(f"{path}: the {kind} file name must end in {_SUFFIX[kind]}")
        if path.is_dir():
            raise InputError(f"{path}: is a directory")
        for inp in inputs:
            if _same(path, inp):
                raise InputError(f"{path}: the {kind} output would overwrite the input {inp}")
    given = [p for p in outputs.values() if p is not None]
    if len({p.resolve() for p in given}) < len(given):
        raise InputError("two outputs have the same file name")


def calibrated_urdf(res: IdentificationResult) -> str:
    """The prior's URDF text with the identified inertials (:func:`~.urdf_out.with_inertials`)."""
    return with_inertials(res.prior.xml, res.space.bodies, res.params(res.solution.x))


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def calibrate(logs: Sequence[str | Path], config: IdentifyConfig, out: str | Path, *, report: str | Path | None = None,
              summary_path: str | Path | None = None, progress: Callable[[str], None] | None = None
              ) -> tuple[IdentificationResult, dict[str, Any]]:
    """Identify from ``logs`` and write the calibrated URDF to ``out`` (and the report, the summary JSON); returns
    the result and its summary."""
    outputs = {"urdf": Path(out), "report": None if report is None else Path(report),
               "summary": None if summary_path is None else Path(summary_path)}
    inputs = [Path(p) for p in logs]
    if config.replay.robot.urdf is not None:
        inputs.append(Path(config.replay.robot.urdf))
    _check_outputs(outputs, inputs)
    res = identify(logs, config, progress)
    s = summary(res)
    urdf_text = calibrated_urdf(res)
    write_text_atomic(Path(out), urdf_text)
    if outputs["report"] is not None:
        write_text_atomic(outputs["report"], markdown(s, str(out)))
    if outputs["summary"] is not None:
        write_text_atomic(outputs["summary"], json.dumps(_json_safe(s), indent=1) + "\n")
    return res, s
