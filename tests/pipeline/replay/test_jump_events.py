"""The replay's jump events kept as arrays (:class:`JumpEvents`): read back, they are the tuples the per-event loop
they replace built, for batches with NaN and infinite jumps, no events, slices and the concatenation of batches."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.replay.result import JUMP_NAMES, JumpEvents, Jumps

CLASSES = np.array(["", "contact_switch", "rank_change", "q_only", "unexplained"], dtype=object)


def _per_event(t_ns: np.ndarray, jumps: Jumps) -> list[tuple[int, str, dict[str, Any]]]:
    """The loop the arrays replaced (the reference)."""
    events = []
    for i in (int(x) for x in np.flatnonzero(jumps.classes != "")):
        events.append((int(t_ns[i]), str(jumps.classes[i]), {
            "jump_Q_raw": float(np.nan_to_num(jumps.Q_raw[i])),
            "jump_Q_canonical": float(np.nan_to_num(jumps.Q_canonical[i])),
            "jump_P": float(np.nan_to_num(jumps.P[i])), "jump_tau_Nm": float(np.nan_to_num(jumps.tau_Nm[i])),
            "jump_lambda_N": float(np.nan_to_num(jumps.lambda_N[i]))}))
    return events


def _batch(rng: np.random.Generator, frames: int, t0: int) -> tuple[np.ndarray, Jumps]:
    values = [rng.standard_normal(frames) * 10 ** rng.uniform(-3, 3) for _ in JUMP_NAMES]
    for v in values:
        v[rng.random(frames) < 0.2] = np.nan
        v[rng.random(frames) < 0.05] = np.inf
    classes = CLASSES[rng.integers(0, len(CLASSES), frames) * (rng.random(frames) < 0.3)]
    return t0 + 2_000_000 * np.arange(frames), Jumps(*values, classes)


def test_jump_events_read_back_as_the_per_event_tuples() -> None:
    rng = np.random.default_rng(7)
    parts, reference = [], []
    for b, frames in enumerate((50, 0, 1, 37, 200)):
        t_ns, jumps = _batch(rng, frames, b * 10**9)
        events = JumpEvents.of(t_ns, jumps)
        expected = _per_event(t_ns, jumps)
        assert list(events) == expected and len(events) == len(expected)
        for got, want in zip(list(events), expected, strict=True):  # the same types, not only equal values
            assert [type(x) for x in got] == [type(x) for x in want]
            assert all(type(v) is float for v in got[2].values())
        parts.append(events)
        reference += expected
    assert len(reference) > 50 and {c for _, c, _ in reference} == set(CLASSES[1:])
    assert any(d["jump_P"] == np.finfo(float).max for _, _, d in reference)  # inf -> the largest float, as before
    whole = JumpEvents.concat(parts)
    assert list(whole) == reference
    assert list(whole[:10]) == reference[:10] and list(whole[40:1000]) == reference[40:1000]
    assert whole[3] == reference[3] and whole[-1] == reference[-1]
    assert list(JumpEvents.concat([])) == [] and len(JumpEvents.empty()) == 0
    assert whole == reference and whole[:5] == JumpEvents.concat(parts)[:5] and whole != reference[:-1]
    assert JumpEvents.empty() == [] and not JumpEvents.empty() and repr(whole) == f"JumpEvents({len(reference)} events)"
