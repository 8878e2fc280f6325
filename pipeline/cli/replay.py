"""``fbid replay LOG``: recompute and check one log, write its table, summary and Rerun recording."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..replay.run import run_replay
from ..replay.summary import format_summary
from .common import progress_bar, replay_config, replay_options

__all__ = ["add_parser", "run"]


def add_parser(sub: Any) -> None:
    r = sub.add_parser(
        "replay",
        parents=[replay_options()],
        help="recompute ID torques and contact forces of a log, check them, write table / summary / Rerun",
        description="Replays every control frame of LOG: eq-15 torques (eq 16 with weights) against the logged "
        "feedforward, contact forces (predicted by eq 17 from qdd_des, and the --force-estimator estimators) "
        "against ground truth, feasibility (unilateral, friction cone, CoP in the sole, torque and velocity "
        "limits), constraint consistency, ranks and conditioning, and "
        "jumps of Q, P, tau and lambda between frames. Prints a short summary at the end.",
    )
    r.add_argument("log", type=Path, help="the MCAP log")
    r.add_argument("--rrd", type=Path, metavar="OUT.rrd", help="write a Rerun recording (robot, torques, forces, "
                   "numerics, events) with a stored layout")
    r.add_argument("--table", type=Path, metavar="OUT.parquet", help="write the per-frame table (Parquet)")
    r.add_argument("--summary", type=Path, metavar="OUT.json", help="write the summary (JSON)")
    r.add_argument("--spawn", action="store_true", help="open the Rerun viewer on the recording (needs --rrd)")


def run(args: argparse.Namespace) -> int:
    if args.spawn and args.rrd is None:
        raise InputError("--spawn needs --rrd OUT.rrd")
    config = replay_config(args)
    with progress_bar(not args.quiet, "frames", args.log.name) as progress:
        summary = run_replay(args.log, config, table=args.table, summary=args.summary, rrd=args.rrd,
                             spawn=args.spawn, progress=progress)
    if not args.quiet:
        print(format_summary(summary))
    return 0
