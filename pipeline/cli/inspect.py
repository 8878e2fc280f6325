"""``fbid inspect LOG``: what a log holds (robot, joints, contacts, channels, duration, rates, parameters)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..io.reader import open_log
from ..io.ros.inspect import inspect_ros_log
from ..replay.sources import log_kind
from ..state.source import RobotLogOptions

__all__ = ["add_parser", "inspect_log", "run"]


def add_parser(sub: Any) -> None:
    i = sub.add_parser("inspect", help="print what a log holds (fbid's logs and robots' ROS logs)")
    i.add_argument("log", type=Path, help="an fbid log, a ROS 2 MCAP file, a rosbag2 folder or a ROS 1 bag")
    i.add_argument("--json", action="store_true", help="print it as JSON")
    i.add_argument("--feet", nargs="+", default=(), metavar="NAME",
                   help="foot names, to find their wrench or contact topics (a robot's log)")


def inspect_log(path: Path) -> dict[str, Any]:
    """What ``fbid inspect`` prints: robot, joints, channels, duration, rates, scenario parameters."""
    with open_log(path) as reader:
        h = reader.header
        channels = reader.channels()
        duration = reader.duration_ns * 1e-9
        ctrl = channels.get("/fbid/control")
        rate = (ctrl.message_count - 1) / duration if ctrl and duration > 0 else None
        return {
            "log": str(path),
            "complete": reader.complete,
            "robot": h.robot_name,
            "base_link": h.base_link,
            "joints": list(h.joint_names),
            "contacts": list(h.contact_names),
            "truth_points": list(h.truth_point_names),
            "scenario": h.scenario,
            "controller": h.controller,
            "seed": h.seed,
            "duration_s": duration,
            "control_rate_hz": rate,
            "control_dt_ns": h.control_dt_ns,
            "sim_dt_ns": h.sim_dt_ns,
            "channels": {t: {"type": c.schema_name, "messages": c.message_count} for t, c in channels.items()},
            "events": [{"t_s": e.t_ns * 1e-9, "kind": e.kind} for e in reader.events()],
            "parameters": h.parameters,
        }


def _print_inspect(info: dict[str, Any]) -> None:
    print(f"{info['log']}{'' if info['complete'] else '  (incomplete: no summary section, read by linear scan)'}")
    print(f"  robot {info['robot']} (base link {info['base_link']}), {len(info['joints'])} joints: "
          f"{', '.join(info['joints'])}")
    print(f"  contacts ({len(info['contacts'])}): {', '.join(info['contacts'])}")
    print(f"  ground-truth points: {len(info['truth_points'])}")
    rate = info["control_rate_hz"]
    print(f"  scenario {info['scenario']}, controller {info['controller']}, seed {info['seed']}; "
          f"{info['duration_s']:.3f} s at {rate:.1f} Hz control" if rate else
          f"  scenario {info['scenario']}, controller {info['controller']}; {info['duration_s']:.3f} s")
    print("  channels:")
    for topic, c in info["channels"].items():
        print(f"    {topic:24s} {c['type']:32s} {c['messages']:8d} messages")
    if info["events"]:
        kinds: dict[str, int] = {}
        for e in info["events"]:
            kinds[e["kind"]] = kinds.get(e["kind"], 0) + 1
        print("  events: " + ", ".join(f"{k} x{v}" for k, v in kinds.items()))
    params = {k: v for k, v in info["parameters"].items() if k not in ("controller", "ground", "motion")}
    print("  parameters: " + json.dumps(params, sort_keys=True)[:600])


def _print_ros(info: dict[str, Any]) -> None:
    print(f"{info['log']}: a {info['format']} log, {info['duration_s']:.3f} s")
    print("  roles:")
    for role, r in info["roles"].items():
        rate = r.get("rate_hz")
        stats = "" if rate is None else (f", {rate:.1f} Hz, jitter {r['jitter_ms']:.3f} ms, {r['gaps']} gap(s)"
                                         + (f" (longest {r['longest_gap_ms']:.1f} ms)" if r["gaps"] else "")
                                         + (f", {r['backwards']} stamp(s) going backwards" if r.get("backwards")
                                            else ""))
        print(f"    {role:18s} {r['topic']} ({r['type']}, {r['messages']} messages{stats})")
    if info["missing"]:
        print("  missing: " + ", ".join(f"{m} ({' or '.join(info['role_types'][m])})" for m in info["missing"]))
    print("  topics:")
    for topic, t in info["topics"].items():
        print(f"    {topic:32s} {t['type']:40s} {t['messages']:8d} messages")


def run(args: argparse.Namespace) -> int:
    if log_kind(args.log, RobotLogOptions()) == "ros":
        info = inspect_ros_log(args.log, tuple(args.feet))
        show = _print_ros
    else:
        info = inspect_log(args.log)
        show = _print_inspect
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        show(info)
    return 0
