"""Violation episodes from runs of violating frames: the same events as the frame-by-frame walk they replace, on
batches with episodes across their boundaries, NaN values, ties and empty batches."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from pipeline.replay.feasibility import LIMIT_CHECKS, FeasibilityEpisodes, check_values
from pipeline.replay.result import Feasibility

FEET = ["l_foot", "r_foot"]
JOINTS = ["hip", "knee", "ankle"]


class _FrameByFrame(FeasibilityEpisodes):
    """The walk over frames the vectorized add replaced, and the tuple-and-dict events the arrays of
    :class:`FeasibilityEvents` replaced (the reference)."""

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        self.events: list[Any] = []

    def _close(self, key: str) -> None:
        ep = self.open.pop(key)
        check, _, src = key.partition(":")
        detail: dict[str, Any] = {"end_t_ns": ep.end_ns, "frames": ep.frames, "worst": ep.worst}
        detail["joint" if check in LIMIT_CHECKS else "foot"] = ep.where
        if src:
            detail["source"] = src
        self.events.append((ep.start_ns, f"infeasible:{check}", detail))

    def finish(self) -> Any:
        for key in list(self.open):
            self._close(key)
        return sorted(self.events, key=lambda e: e[0])

    def add(self, t_ns: np.ndarray, f: Feasibility) -> None:
        from pipeline.replay.feasibility import _Open

        for key, bad in f.violated.items():
            self.frames[key] = self.frames.get(key, 0) + int(bad.sum())
            if not bad.any() and key not in self.open:
                continue
            values, index, names, larger = check_values(self.ctx, f, key)
            for i in range(len(t_ns)):
                ep = self.open.get(key)
                if bad[i]:
                    val, name = float(values[i]), names[int(index[i])]
                    if ep is None:
                        self.open[key] = _Open(int(t_ns[i]), int(t_ns[i]), 1, val, name)
                    else:
                        ep.end_ns, ep.frames = int(t_ns[i]), ep.frames + 1
                        if (val > ep.worst) if larger else (val < ep.worst):
                            ep.worst, ep.where = val, name
                elif ep is not None:
                    self._close(key)


def _batch(rng: np.random.Generator, F: int) -> Feasibility:
    def runs(p: float) -> np.ndarray:  # violations in runs (a Markov chain), so episodes span frames and batches
        out = np.zeros(F, dtype=bool)
        state = rng.random() < p
        for i in range(F):
            state = (rng.random() < 0.8) if state else (rng.random() < p)
            out[i] = state
        return out

    def values(lo: float, hi: float) -> np.ndarray:
        v = np.round(rng.uniform(lo, hi, F), 1)  # rounded: ties
        v[rng.random(F) < 0.15] = np.nan
        return v

    margins = {("cone", "est"): values(-5.0, 1.0), ("cop", "pred"): values(-0.05, 0.01)}
    where = {k: rng.integers(0, len(FEET), F) for k in margins}
    violated: dict[str, np.ndarray] = {"cone:est": runs(0.2), "cop:pred": runs(0.05)}
    violated.update({k: runs(0.1) for k in LIMIT_CHECKS})
    return Feasibility(margins, where, values(0.5, 1.5), rng.integers(0, len(JOINTS), F), values(0.5, 1.5),
                       rng.integers(0, len(JOINTS), F), violated)


def _events(cls: type[FeasibilityEpisodes], seed: int) -> tuple[list[Any], dict[str, int]]:
    ctx: Any = SimpleNamespace(feet=FEET, profile=SimpleNamespace(joint_names=JOINTS))
    episodes = cls(ctx)
    rng = np.random.default_rng(seed)
    t0 = 0
    for F in (50, 1, 0, 37, 200, 3, 64):
        episodes.add(np.arange(t0, t0 + F) * 2_000_000, _batch(rng, F))
        t0 += F
    return episodes.finish(), episodes.frames


def _same(a: list[Any], b: list[Any]) -> bool:
    def norm(e: Any) -> Any:
        t, kind, d = e
        return t, kind, {k: ("nan" if isinstance(v, float) and np.isnan(v) else v) for k, v in d.items()}

    return [norm(e) for e in a] == [norm(e) for e in b]


def test_episodes_equal_the_frame_by_frame_walk() -> None:
    n_events = 0
    for seed in range(20):
        ours, ours_frames = _events(FeasibilityEpisodes, seed)
        ref, ref_frames = _events(_FrameByFrame, seed)
        assert _same(list(ours), ref), seed
        assert _same(list(ours[2:9]), ref[2:9]) and (not ref or _same([ours[-1]], [ref[-1]])), seed
        assert [list(map(type, e[2].values())) for e in ours] == [list(map(type, e[2].values())) for e in ref]
        assert ours[:0] == [] and (ours == ref) == (list(ours) == ref)
        assert repr(ours) == f"FeasibilityEvents({len(ref)} events)"
        assert ours_frames == ref_frames
        n_events += len(ref)
    assert n_events > 200  # the batches made many episodes, some across boundaries, with NaN and tied worsts
