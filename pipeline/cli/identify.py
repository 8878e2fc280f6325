"""``fbid identify LOG... --out calibrated.urdf``: the robot's inertial parameters from its logs (no force sensing)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..identify.calibrate import calibrate
from ..identify.run import ACCELERATIONS, IdentifyConfig
from ..identify.solve import IDENTIFIED_STD
from .common import replay_config, replay_options

__all__ = ["add_parser", "format_result", "run"]


def add_parser(sub: Any) -> None:
    r = sub.add_parser(
        "identify",
        parents=[replay_options()],
        help="identify the robot's inertial parameters (and joint friction) from logs: a calibrated URDF and a report",
        description="Stacks the joint-torque regressor over the logs' frames, projected onto the constraint-free "
        "equations of eq 15 (S_u Q^T Y pi = S_u Q^T S^T tau: no contact forces, no force sensors), finds the "
        "parameter combinations the data identify, and solves for physically consistent parameters (positive-"
        "definite pseudo-inertias) with the prior (the log's model, or --urdf) kept where the data say nothing. "
        "Writes the URDF with the identified <inertial> elements (everything else untouched), and with --report a "
        "report: the parameters changed with their uncertainty, what is not identifiable and why, the torque "
        "residual before and after on held-out frames (the last --holdout of each log, by time). The replay "
        "options read the logs as 'fbid replay' does (--urdf: the prior; --feet, --profile: a robot's ROS log).",
    )
    r.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="fbid logs or robot logs (ROS 2 MCAP, rosbag2, "
                   "ROS 1 bag) of one robot")
    r.add_argument("--out", type=Path, required=True, metavar="CALIBRATED.urdf", help="the calibrated URDF")
    r.add_argument("--report", type=Path, metavar="REPORT.md", help="write the report (Markdown)")
    r.add_argument("--summary", type=Path, metavar="SUMMARY.json", help="write every number of the report (JSON)")
    r.add_argument("--holdout", type=float, default=0.3, metavar="F",
                   help="the last fraction F of each log's frames is held out for the residual check (default 0.3)")
    r.add_argument("--no-friction", action="store_true",
                   help="no joint friction regressors (default: Coulomb + viscous per joint)")
    r.add_argument("--acceleration", choices=ACCELERATIONS, default="forward",
                   help="an fbid log's accelerations: the forward difference of its velocities (default; exact for a "
                        "noise-free simulation) or 'smooth', the zero-phase smoothing derivative at --force-cutoff-hz "
                        "with the velocities and torques smoothed alike (a log of noisy sensors)")
    r.add_argument("--stiction-radps", type=float, default=0.0, metavar="V",
                   help="joints slower than V rad/s are taken as in stiction: their torque (held by friction anywhere "
                        "within its Coulomb bound) is removed from that frame's equations like a contact force "
                        "(default 0: none)")
    r.add_argument("--identified-std", type=float, default=IDENTIFIED_STD, metavar="S",
                   help="a direction is identified when its estimate's deviation is below S (default "
                        f"{IDENTIFIED_STD:g}: 1 %% of a body's mass distribution)")


def format_result(s: dict[str, Any], out: Path) -> str:
    """The few lines ``fbid identify`` prints."""
    i, r = s["identifiability"], s["residual_Nm"]["test"]
    red = s["held_out_reduction"]
    held = (f"held-out residual {r['prior']:.4g} -> {r['identified']:.4g} N m RMS ({red:.3g}x)" if red is not None
            else "no held-out frames")
    return (f"identified {i['identified']} parameter combinations ({i['not_excited']} not excited, "
            f"{i['hidden_by_contact']} hidden by contact, {i['structural']} structural); {held}\nwrote {out}")


def run(args: argparse.Namespace) -> int:
    config = IdentifyConfig(holdout=args.holdout, friction=not args.no_friction, replay=replay_config(args),
                            acceleration=args.acceleration, stick_radps=args.stiction_radps,
                            identified_std=args.identified_std)
    say = None if args.quiet else (lambda msg: print(f"fbid identify: {msg}", file=sys.stderr))
    _, s = calibrate(args.logs, config, args.out, report=args.report, summary_path=args.summary, progress=say)
    if not args.quiet:
        print(format_result(s, args.out))
    return 0
