"""``fbid``: replay and inspect MCAP logs.

    fbid replay LOG.mcap [--rrd OUT.rrd] [--table OUT.parquet] [--summary OUT.json] [--spawn]
                         [--weights JOINT=W ...] [--model-mass-scale F] [--contacts log|truth]
    fbid inspect LOG.mcap
    fbid batch GLOB_OR_DIR... --out DIR [--engine process|ray] [--workers N] [--ray-address ADDR]
                         [--weights JOINT=W ...] [--model-mass-scale F] [--contacts log|truth] [--rrd] [--force]
    fbid compare-estimators LOG... --out DIR [--noise q=S,v=S,tau=S ...] [--seeds N] [replay options]

Replay options include ``--force-estimator NAME ...``, ``--force-cutoff-hz HZ`` and ``--mu MU``.

Three layers: ``main`` parses and validates the arguments, builds a frozen :class:`ReplayConfig`,
calls one library function, and turns the project's own errors into one line on stderr and an
exit code (2 bad input, 3 robot model, 4 log format, 5 output not writable, 130 interrupted, 141 the
output pipe closed; ``fbid batch``: 1 if some logs failed; see :mod:`pipeline.errors`). A damaged but
readable log prints one ``fbid: warning: ...`` line per :class:`~pipeline.errors.LogDamageWarning`.
Library code never prints.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from . import batch, compare, inspect, replay
from .common import guarded_main, one_line_errors

__all__ = ["main"]

COMMANDS = {"replay": replay, "inspect": inspect, "batch": batch, "compare-estimators": compare}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fbid",
        description="Floating-base inverse dynamics by orthogonal decomposition (Mistry, Buchli & Schaal 2010): "
        "replay MCAP logs, recompute ID torques and contact forces, check the numerics.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS.values():
        command.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return guarded_main("fbid", lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    return one_line_errors("fbid", "interrupted; no output was written", lambda: COMMANDS[args.command].run(args))
