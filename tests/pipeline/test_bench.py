"""``make bench``'s per-step table (:func:`pipeline.bench.benchmark_steps`) times every step it names: a step whose
function was renamed or moved would be missing from the profile and print 0 us, silently."""

from __future__ import annotations

from pipeline.bench import REPLAY_STEPS, benchmark_steps


def test_every_named_replay_step_is_found_in_the_profile(short_log) -> None:
    steps = benchmark_steps(short_log("biped_stand", "pdff", 0.3))
    total = steps.pop("total (replay_frames)")
    assert list(steps) == [label for label, _, _ in REPLAY_STEPS]
    missing = [label for label, us in steps.items() if not us > 0]
    assert not missing, f"not found in the replay's profile: {missing}"
    assert all(us <= total for us in steps.values())  # each is a part of the replay
