"""``fbid compare-estimators LOG...``: the contact-force estimators against ground truth under seeded noise."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..replay.compare import DEFAULT_LEVELS, NoiseLevel, aggregate, compare_estimators, markdown, write_comparison
from .common import replay_config, replay_options

__all__ = ["add_parser", "run"]


def add_parser(sub: Any) -> None:
    c = sub.add_parser(
        "compare-estimators",
        parents=[replay_options()],
        help="compare the contact-force estimators against ground truth at several noise levels",
        description="Replays each LOG (an fbid simulation log: it needs ground-truth contact forces) with seeded "
        "Gaussian noise on the joint positions (q, rad), velocities (v, rad/s) and applied torques (tau, N m), "
        "per sample and joint, and reports each estimator's per-foot contact-force RMS error against the truth "
        "(median and range over seeds) and its time per frame. Writes DIR/estimators.md, DIR/estimators.parquet "
        "(one row per log, level, seed and estimator) and DIR/estimators.png (error vs noise, log scale).",
    )
    c.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="fbid logs with ground truth")
    c.add_argument("--noise", nargs="+", default=None, metavar="q=S,v=S,tau=S",
                   help="noise levels, one per argument (any subset of q, v, tau; 'none' for no noise); default: "
                   + " ".join(lv.label for lv in DEFAULT_LEVELS))
    c.add_argument("--seeds", type=int, default=3, metavar="N", help="seeds per noisy level (default 3)")
    c.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")


def run(args: argparse.Namespace) -> int:
    levels = DEFAULT_LEVELS if args.noise is None else tuple(NoiseLevel.parse(t) for t in args.noise)
    rows = compare_estimators(args.logs, levels, args.seeds, replay_config(args))
    paths = write_comparison(rows, args.out)
    if not args.quiet:
        print(markdown(aggregate(rows)))
        print(f"wrote {paths['markdown']}, {paths['table']}, {paths['figure']}")
    return 0
