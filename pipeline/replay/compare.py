"""``fbid compare-estimators``: the contact-force estimators side by side on logs with ground truth, under noise.

For each log, noise level and seed, the log's frames are replayed with seeded Gaussian noise added to what a
robot measures (:class:`NoiseLevel`: joint positions ``q`` in rad, joint velocities ``v`` in rad/s, applied
torques ``tau`` in N m; independent per sample and joint, the base state left exact), and every selected
estimator's per-foot force error against the simulator's truth is reduced to its RMS over frames (the replay
summary's ``contact_force_error_rms_N``). :func:`compare_estimators` returns one row per (log, level, seed,
estimator); :func:`aggregate` the median and range over seeds; :func:`markdown` and :func:`figure` present it.

The noise of one quantity is drawn from its own stream (``SeedSequence([seed, level])``, one child per
quantity), so it does not depend on the replay's batch size.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ..errors import InputError, MissingChannelError
from ..io.fbid_source import FbidLogSource
from ..io.files import write_atomic, write_text_atomic
from ..io.reader import Event
from ..io.source import FrameBatch, LogContext
from .config import ReplayConfig
from .run import replay
from .window import slice_batch

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["DEFAULT_LEVELS", "NoiseLevel", "NoisySource", "aggregate", "compare_estimators", "figure", "markdown",
           "write_comparison"]


@dataclass(frozen=True)
class NoiseLevel:
    """Standard deviations of white Gaussian noise on the joints: ``q_rad``, ``v_radps``, ``tau_Nm``."""

    q_rad: float = 0.0
    v_radps: float = 0.0
    tau_Nm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("q_rad", "v_radps", "tau_Nm"):
            x = getattr(self, name)
            if not (isinstance(x, int | float) and math.isfinite(x) and x >= 0):
                raise InputError(f"noise {name} must be a number >= 0, got {x!r}")

    @property
    def label(self) -> str:
        parts = [f"{k}={getattr(self, a):g}" for k, a in (("q", "q_rad"), ("v", "v_radps"), ("tau", "tau_Nm"))
                 if getattr(self, a)]
        return ",".join(parts) or "none"

    @property
    def is_zero(self) -> bool:
        return not (self.q_rad or self.v_radps or self.tau_Nm)

    @classmethod
    def parse(cls, text: str) -> NoiseLevel:
        """``"q=1e-4,v=5e-3,tau=0.5"`` (any subset; ``"none"`` or ``"0"``: no noise)."""
        if text.strip() in ("none", "0", ""):
            return cls()
        keys = {"q": "q_rad", "v": "v_radps", "tau": "tau_Nm"}
        values: dict[str, float] = {}
        for item in text.split(","):
            m = re.fullmatch(r"\s*(\w+)\s*=\s*([^\s]+)\s*", item)
            if m is None or m.group(1) not in keys:
                raise InputError(f"--noise {text!r}: each item must be q=SIGMA_RAD, v=SIGMA_RADPS or tau=SIGMA_NM")
            try:
                values[keys[m.group(1)]] = float(m.group(2))
            except ValueError:
                raise InputError(f"--noise {text!r}: {m.group(2)!r} is not a number") from None
        return cls(**values)


#: The default sweep: velocity noise from none to worse than real encoders, then torque noise on top.
DEFAULT_LEVELS = (NoiseLevel(), NoiseLevel(v_radps=1e-3), NoiseLevel(v_radps=5e-3), NoiseLevel(v_radps=2e-2),
                  NoiseLevel(q_rad=1e-4, v_radps=5e-3, tau_Nm=0.5))


class NoisySource:
    """A :class:`~pipeline.io.source.FrameSource` that adds seeded noise to another source's joint ``q``, ``v``
    and ``tau`` (the truth and everything else unchanged)."""

    def __init__(self, source: Any, level: NoiseLevel, seed: int, level_index: int = 0,
                 max_frames: int | None = None) -> None:
        self.source = source
        self.level = level
        self.max_frames = max_frames
        self.context: LogContext = source.context
        self.damage: list[str] = source.damage
        children = np.random.SeedSequence([int(seed), int(level_index)]).spawn(3)
        self._rng = [np.random.default_rng(c) for c in children]

    @property
    def has_truth(self) -> bool:
        return bool(getattr(self.source, "has_truth", False))

    @property
    def frame_count(self) -> int | None:
        return self.source.frame_count

    def batches(self, batch_frames: int) -> Iterator[FrameBatch]:
        lv = self.level
        left = self.max_frames
        for b in self.source.batches(batch_frames):
            if left is not None:
                if left <= 0:
                    return
                b = slice_batch(b, slice(0, left))
                left -= b.n_frames
            q, v = b.q.copy(), b.v.copy()
            tau = None if b.tau is None else b.tau.copy()
            if lv.q_rad:
                q[:, 7:] += self._rng[0].normal(scale=lv.q_rad, size=q[:, 7:].shape)
            if lv.v_radps:
                v[:, 6:] += self._rng[1].normal(scale=lv.v_radps, size=v[:, 6:].shape)
            if lv.tau_Nm and tau is not None:
                tau += self._rng[2].normal(scale=lv.tau_Nm, size=tau.shape)
            yield replace(b, q=q, v=v, tau=tau)

    def events(self) -> list[Event]:
        return self.source.events()

    def close(self) -> None:
        self.source.close()

    def __enter__(self) -> NoisySource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def compare_estimators(logs: Sequence[str | Path], levels: Sequence[NoiseLevel] = DEFAULT_LEVELS, seeds: int = 3,
                       config: ReplayConfig | None = None, max_frames: int | None = None) -> pd.DataFrame:
    """One row per (log, noise level, seed, estimator): ``rms_N`` (per-foot force error vs truth, RMS over
    frames), ``us_per_frame`` (the estimator's own time), ``frames``. A level without noise runs once (seed 0);
    ``max_frames``: only the first frames of each log.

    :class:`MissingChannelError` for a log without ground truth (nothing to compare against).
    """
    if seeds < 1:
        raise InputError(f"--seeds must be >= 1, got {seeds}")
    cfg = replace(config or ReplayConfig(), jumps=False, feasibility=False)
    rows: list[dict[str, Any]] = []
    for log in logs:
        path = Path(log)
        with FbidLogSource(path) as src:
            if not src.has_truth:
                raise MissingChannelError(f"{path}: compare-estimators needs ground-truth contact forces "
                                          "(/fbid/contact_truth, a simulator's log); this log has none")
        for k, level in enumerate(levels):
            for seed in range(1 if level.is_zero else seeds):
                with FbidLogSource(path) as src:
                    s = replay(NoisySource(src, level, seed, k, max_frames), cfg)
                for name, rms in s["contact_force_error_rms_N"].items():
                    if name == "est":
                        continue
                    rows.append({"log": path.stem, "noise": level.label, "level": k, "q_rad": level.q_rad,
                                 "v_radps": level.v_radps, "tau_Nm": level.tau_Nm, "seed": seed, "estimator": name,
                                 "rms_N": rms, "us_per_frame": s["estimator_us_per_frame"].get(name),
                                 "frames": s["frames"]})
    return pd.DataFrame(rows)


def aggregate(rows: pd.DataFrame) -> pd.DataFrame:
    """Median, min and max of ``rms_N`` over seeds, and the median time per frame, per (log, level, estimator)."""
    g = rows.groupby(["log", "level", "noise", "estimator"], sort=False)
    out = g.agg(rms_N=("rms_N", "median"), rms_min_N=("rms_N", "min"), rms_max_N=("rms_N", "max"),
                seeds=("seed", "count"), us_per_frame=("us_per_frame", "median"), v_radps=("v_radps", "first"))
    return out.reset_index()


def markdown(agg: pd.DataFrame) -> str:
    """One table per log: estimators as rows, noise levels as columns, median (min-max over seeds) in N."""
    lines: list[str] = []
    for log, part in agg.groupby("log", sort=False):
        levels = list(dict.fromkeys(part["noise"]))
        lines += [f"**{log}**: per-foot contact-force RMS error vs truth (N), median over seeds (range)", "",
                  "| estimator | " + " | ".join(levels) + " | time per frame (us) |",
                  "|---|" + "---|" * (len(levels) + 1)]
        for est, rows in part.groupby("estimator", sort=False):
            cells = []
            for lv in levels:
                r = rows[rows["noise"] == lv]
                if r.empty or pd.isna(r["rms_N"].iloc[0]):
                    cells.append("n/a")
                    continue
                med, lo, hi = (float(r[c].iloc[0]) for c in ("rms_N", "rms_min_N", "rms_max_N"))
                cells.append(f"{med:.3g}" + (f" ({lo:.3g}-{hi:.3g})" if int(r["seeds"].iloc[0]) > 1 else ""))
            us = rows["us_per_frame"].median()
            lines.append(f"| {est} | " + " | ".join(cells) + f" | {us:.0f} |")
        lines.append("")
    return "\n".join(lines)


def figure(agg: pd.DataFrame) -> Figure:
    """Error vs noise level (log scale), one line per estimator, one panel per log."""
    from matplotlib.figure import Figure

    logs = list(dict.fromkeys(agg["log"]))
    fig = Figure(figsize=(6.5 * len(logs), 4.5), layout="constrained")
    axes = fig.subplots(1, len(logs), squeeze=False)[0]
    for ax, log in zip(axes, logs, strict=True):
        part = agg[agg["log"] == log]
        levels = list(dict.fromkeys(part["noise"]))
        x = np.arange(len(levels))
        for est, rows in part.groupby("estimator", sort=False):
            med = [rows.loc[rows["noise"] == lv, "rms_N"].iloc[0] if (rows["noise"] == lv).any() else np.nan
                   for lv in levels]
            lo = [rows.loc[rows["noise"] == lv, "rms_min_N"].iloc[0] if (rows["noise"] == lv).any() else np.nan
                  for lv in levels]
            hi = [rows.loc[rows["noise"] == lv, "rms_max_N"].iloc[0] if (rows["noise"] == lv).any() else np.nan
                  for lv in levels]
            line = ax.plot(x, med, marker="o", label=est)[0]
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
        ax.set_yscale("log")
        ax.set_xticks(x, levels, rotation=20, ha="right", fontsize=8)
        ax.set_xlabel("noise (q rad, v rad/s, tau N m; per joint and sample)")
        ax.set_ylabel("per-foot force RMS error vs truth (N)")
        ax.set_title(log, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def write_comparison(rows: pd.DataFrame, out_dir: str | Path, stem: str = "estimators") -> dict[str, Path]:
    """``<stem>.parquet`` (the rows), ``<stem>.md`` and ``<stem>.png`` in ``out_dir`` (each written as ``.part``
    and renamed); returns their paths."""
    out = Path(out_dir)
    agg = aggregate(rows)
    text, fig = markdown(agg), figure(agg)
    paths = {"table": out / f"{stem}.parquet", "markdown": out / f"{stem}.md", "figure": out / f"{stem}.png"}
    write_atomic(paths["table"], lambda part: rows.to_parquet(part, index=False))
    write_atomic(paths["figure"], lambda part: fig.savefig(part, dpi=110, format="png"))
    write_text_atomic(paths["markdown"], text + "\n")
    return paths
