"""``fbid replay LOG``: recompute and check one log, write its table, summary, Rerun recording and results MCAP, and
stream it live to Rerun viewers while it is computed."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from ..replay.run import run_replay
from ..replay.summary import format_summary
from ..viz import DEFAULT_GRPC_PORT, DEFAULT_URL, DEFAULT_WEB_PORT
from .common import progress_bar, replay_config, replay_options

__all__ = ["add_parser", "run"]



def add_parser(sub: Any) -> None:
    r = sub.add_parser(
        "replay",
        parents=[replay_options()],
        help="recompute ID torques and contact forces of a log, check them, write table / summary / Rerun / MCAP",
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
    r.add_argument("--mcap", type=Path, metavar="OUT.mcap", help="write the results as standard ROS 2 messages "
                   "(JointState efforts, WrenchStamped per foot and force source, Log lines, /tf) under "
                   "/fbid/replay/, stamped like the log: open it together with LOG in Foxglove or PlotJuggler")
    live = r.add_argument_group("live Rerun (each batch streamed as soon as it is computed; combine with --rrd)")
    live.add_argument("--connect", nargs="?", const=DEFAULT_URL, default=None, metavar="URL",
                      help=f"stream to a running Rerun viewer (default {DEFAULT_URL}; start one with 'rerun')")
    live.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream into it")
    live.add_argument("--serve-web", action="store_true", help="serve a web viewer from this process (for a "
                      "headless machine), print its URL, and keep serving after the replay until Ctrl-C")
    live.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, metavar="PORT",
                      help=f"port of the viewer --spawn starts or of the server --serve-web hosts (default "
                      f"{DEFAULT_GRPC_PORT})")
    live.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, metavar="PORT",
                      help=f"port of the --serve-web web page (default {DEFAULT_WEB_PORT})")


def _open_live(args: argparse.Namespace) -> Any:
    if not (args.connect or args.spawn or args.serve_web):
        return None
    from ..viz.live import LiveTargets, LiveViewer  # only a live replay imports rerun here

    viewer = LiveViewer.open(LiveTargets(connect=args.connect, spawn=args.spawn, serve_web=args.serve_web,
                                         grpc_port=args.grpc_port, web_port=args.web_port))
    if viewer is not None and viewer.web_url:
        print(f"fbid: serving a web viewer at {viewer.web_url} (from another machine: this machine's address "
              f"instead of 127.0.0.1, or forward ports {args.web_port} and {args.grpc_port})", flush=True)
    return viewer


def _serve_until_interrupted(viewer: Any) -> None:
    """Keep the served viewer up until SIGINT or SIGTERM (handled here even where the shell made SIGINT ignored, as
    for a background job)."""
    print(f"fbid: the replay is done; the web viewer keeps serving it at {viewer.web_url}; Ctrl-C ends it",
          file=sys.stderr, flush=True)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(args: argparse.Namespace) -> int:
    config = replay_config(args)
    viewer = _open_live(args)
    try:
        with progress_bar(not args.quiet, "frames", args.log.name) as progress:
            summary = run_replay(args.log, config, table=args.table, summary=args.summary, rrd=args.rrd,
                                 mcap=args.mcap, progress=progress, live=viewer)
        if not args.quiet:
            print(format_summary(summary), flush=True)
        if viewer is not None and viewer.serving:
            _serve_until_interrupted(viewer)
    finally:
        if viewer is not None:
            viewer.shutdown()
    return 0


