"""What recording costs: a scenario simulated into a sink that drops everything, then into the MCAP recorder, best of
``--repeats``; the difference per control frame is the recording (log writing, the standard messages and their
kinematics). CPU time of this process (``time.process_time``), so that other jobs on the machine disturb it less
than wall time; ``python -m sims.run.bench [SCENARIO CONTROLLER ...] --duration S --repeats N``."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline import LogWriter

from ..scenarios import get_scenario
from .runner import prepare, simulate
from .sinks import McapSink

__all__ = ["recording_cost"]


class _NullSink:
    wants_predicted_forces = False

    def frame(self, *args: Any) -> None:
        return None

    def truth(self, *args: Any) -> None:
        return None

    def event(self, *args: Any) -> None:
        return None


def recording_cost(scenario: str, controller: str, duration_s: float, repeats: int = 3) -> dict[str, float]:
    """``{frames, null_s, mcap_s, recording_us_per_frame, recording_share, bytes_per_frame, realtime_factor,
    realtime_factor_unrecorded}``, best of ``repeats`` (the two alternate, so a burst of load hits both); the real-time
    factors are the simulated time over the CPU time of the recorded and of the unrecorded run."""
    best = {"null": float("inf"), "mcap": float("inf")}
    frames, size, dt_ns = 0, 0, 0
    for _ in range(repeats):
        for kind in ("null", "mcap"):
            setup = prepare(get_scenario(scenario), controller, duration_s=duration_s)
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "bench.mcap"
                t0 = time.process_time()
                if kind == "null":
                    result = simulate(setup, _NullSink())
                else:
                    with LogWriter(path, setup.header) as writer:
                        result = simulate(setup, McapSink(writer))
                    size = path.stat().st_size
                best[kind] = min(best[kind], time.process_time() - t0)
                frames, dt_ns = result.frames, setup.header.control_dt_ns
    cost = best["mcap"] - best["null"]
    return {"frames": float(frames), "null_s": best["null"], "mcap_s": best["mcap"],
            "recording_us_per_frame": 1e6 * cost / frames, "recording_share": cost / best["mcap"],
            "bytes_per_frame": size / frames, "realtime_factor": frames * dt_ns * 1e-9 / best["mcap"],
            "realtime_factor_unrecorded": frames * dt_ns * 1e-9 / best["null"]}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sims.run.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*", default=["biped_squat_slow", "pdff", "biped_squat_slow", "pd", "quadruped_flat",
                                               "pdff"], help="SCENARIO CONTROLLER pairs")
    p.add_argument("--duration", type=float, default=3.0, metavar="S")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    if len(args.runs) % 2:
        p.error("give SCENARIO CONTROLLER pairs")
    for scenario, controller in zip(args.runs[::2], args.runs[1::2], strict=True):
        r = recording_cost(scenario, controller, args.duration, args.repeats)
        print(f"{scenario}/{controller}: {r['frames']:.0f} frames, {r['frames'] / r['null_s']:.0f} frames/s without a "
              f"log, {r['frames'] / r['mcap_s']:.0f} with; recording {r['recording_us_per_frame']:.0f} us/frame = "
              f"{100 * r['recording_share']:.1f} % of the run; {r['bytes_per_frame']:.0f} B/frame; "
              f"{r['realtime_factor']:.2f}x real time recorded, {r['realtime_factor_unrecorded']:.2f}x unrecorded "
              "(simulated s per CPU s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
