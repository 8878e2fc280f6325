"""``fbid-sim``: list the scenarios, run one, or record them all to MCAP logs.

    fbid-sim list
    fbid-sim run SCENARIO --controller pdff [--duration S] [--out PATH] [--force] [--connect [URL]]
                 [--plant ideal|realistic] [--realism EFFECT.FIELD=VALUE ...] [--seed N] ...
    fbid-sim record [SCENARIO ...] [--out-dir logs] [--force | --skip-existing] [--plant ...] ...

Errors are one line on stderr with a non-zero exit code: 2 bad arguments or input (an existing log
without --force included), 3 robot model, 4 log format, 5 the log cannot be written (directory
missing or unwritable, disk full), 130 interrupted: SIGINT or SIGTERM ends the run after the current
frame, with an ``interrupted`` event, and the log is closed properly (summary written) and kept;
141 the output pipe closed early.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from pipeline.cli.common import EXIT_INTERRUPTED, guarded_main, one_line_errors, progress_bar
from pipeline.errors import OutputError
from pipeline.viz import DEFAULT_URL as DEFAULT_VIEWER_URL

from .plant.realism import PROFILE_NAMES, parse_overrides
from .run import RunResult, StopSignals, prepare, record
from .scenarios import SCENARIOS, SEEDED_VARIATION, Scenario, get_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fbid-sim", description="DART simulations of the paper's experiments, "
                                "recorded to self-contained MCAP logs.")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the scenarios and their controllers")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds (default: the scenario's own duration)")
        sp.add_argument("--ground", choices=("penalty", "rigid"), default="penalty",
                        help="ground contact: the paper's spring-damper (default) or DART's rigid contact")
        sp.add_argument("--model-mass-scale", type=float, default=1.0, metavar="F",
                        help="model error: the controller's link masses times F (the plant keeps the true ones)")
        sp.add_argument("--gain-scale", type=float, default=1.0, metavar="F",
                        help="multiply the PD stiffness by F (damping by sqrt F)")
        sp.add_argument("--plant", choices=PROFILE_NAMES, default="ideal",
                        help="the plant's realism profile (sims.plant.realism): ideal (default: the controller's "
                             "model exactly) or realistic (torque saturation, friction, delay, bandwidth, sensor "
                             "noise, noisy base state, seeded model error)")
        sp.add_argument("--realism", action="append", default=[], metavar="EFFECT.FIELD=VALUE",
                        help="override one value of the profile, e.g. actuator.delay_s=0.004 or "
                             "model_error.mass_fraction=0 (repeatable; effects: actuator, friction, sensors, base, "
                             "model_error)")
        sp.add_argument("--seed", type=int, default=None, metavar="N",
                        help="one member of the evaluation's distribution: seed N draws the terrain, the physical "
                             "variation (initial posture, a few mm / mrad) and, with --plant realistic, the sensor "
                             "noise and model error; without it the scenario's nominal run (seed 0, no variation)")
        sp.add_argument("--force", action="store_true", help="overwrite an existing log")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    run = sub.add_parser("run", help="run one scenario with one controller")
    run.add_argument("scenario", help="a scenario name (see 'fbid-sim list')")
    run.add_argument("--controller", required=True, help="pd, pdff or pdff_weighted (as the scenario offers)")
    run.add_argument("--out", type=Path, default=None, metavar="PATH",
                     help="log path (default: logs/<scenario>_<controller>.mcap)")
    run.add_argument("--connect", nargs="?", const=DEFAULT_VIEWER_URL, default=None, metavar="URL",
                     help="also stream the run to a running Rerun viewer as it is simulated: robot, contact forces, "
                     f"torques (default {DEFAULT_VIEWER_URL}; start one with 'rerun')")
    common(run)

    rec = sub.add_parser("record", help="record every controller of the given (default: all) scenarios")
    rec.add_argument("scenarios", nargs="*", help="scenario names (default: all)")
    rec.add_argument("--out-dir", type=Path, default=Path("logs"), metavar="DIR")
    rec.add_argument("--skip-existing", action="store_true", help="keep logs that exist instead of failing")
    common(rec)
    return p


def _summary(r: RunResult, path: Path) -> str:
    fall = f"FELL at {r.fall_time_s:.3f} s" if r.fell else "no fall"
    switches = sum(1 for e in r.events if e[1] == "contact_switch")
    pushes = sum(1 for e in r.events if e[1] == "push_start")
    return (f"{path}: {r.scenario} / {r.controller}: {r.simulated_s:.2f} s simulated, {r.frames} frames, {fall}, "
            f"{switches} contact switches, {pushes} pushes, {r.realtime_factor:.1f}x real time")


def _scenario(name: str, args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's plant profile, overrides and seed."""
    sc = get_scenario(name).with_plant(args.plant, parse_overrides(args.realism))
    if args.seed is not None:
        sc = sc.with_overrides(seed=args.seed, variation=SEEDED_VARIATION)
    return sc


def _run_one(scenario: str, controller: str, path: Path, args: argparse.Namespace, stop: StopSignals) -> RunResult:
    sc = _scenario(scenario, args)
    setup = prepare(sc, controller, duration_s=args.duration, ground_model=args.ground,
                    mass_scale=args.model_mass_scale, gain_scale=args.gain_scale)
    if stop.signal is not None:
        raise KeyboardInterrupt  # a signal while preparing: nothing recorded yet
    with progress_bar(not args.quiet and setup.duration_s >= 2.0, "sim s", f"{scenario}/{controller}",
                      total=round(setup.duration_s, 3),
                      bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
                      ) as update:
        return record(setup, path, overwrite=args.force, progress=update, stop=stop, live=_live(args))


def _live(args: argparse.Namespace) -> object:
    """The viewer of ``--connect`` (None: not asked, or not reachable: a warning said so)."""
    if getattr(args, "connect", None) is None:
        return None
    from pipeline.viz.live import LiveTargets, LiveViewer

    return LiveViewer.open(LiveTargets(connect=args.connect))


def _interrupted(r: RunResult, path: Path) -> int:
    print(f"fbid-sim: interrupted by {r.interrupted}; {path} was closed properly and kept ({r.frames} frames, "
          "an 'interrupted' event at the end)", file=sys.stderr)
    return EXIT_INTERRUPTED


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    with StopSignals() as stop:
        return guarded_main("fbid-sim", lambda: _main(args, stop))


def _main(args: argparse.Namespace, stop: StopSignals) -> int:
    def command() -> int:
        if args.command == "list":
            return _list()
        if args.command == "run":
            path = args.out or Path("logs") / f"{args.scenario}_{args.controller}.mcap"
            result = _run_one(args.scenario, args.controller, path, args, stop)
            print(_summary(result, path), flush=True)
            return _interrupted(result, path) if result.interrupted else 0
        return _record_all(args, stop)

    return one_line_errors("fbid-sim", "interrupted; the log written so far was closed and kept", command)


def _list() -> int:
    for sc in SCENARIOS.values():
        print(f"{sc.name:22s} {sc.robot:10s} {sc.duration_s:5.1f} s  controllers: "
              f"{', '.join(sc.controllers):20s} {sc.description}")
    return 0


def _record_all(args: argparse.Namespace, stop: StopSignals) -> int:
    """``fbid-sim record``: every controller of the named (default: all) scenarios into ``--out-dir``."""
    names = args.scenarios or list(SCENARIOS)
    for name in names:
        _scenario(name, args)  # fail on a typo (a scenario, a realism override) before running anything
    try:
        args.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{args.out_dir}: cannot create the output directory: {err.strerror or err}") from err
    for name in names:
        for controller in get_scenario(name).controllers:
            path = args.out_dir / f"{name}_{controller}.mcap"
            if path.exists() and args.skip_existing and not args.force:
                print(f"{path}: exists, kept")
                continue
            if stop.signal is not None:
                raise KeyboardInterrupt
            result = _run_one(name, controller, path, args, stop)
            print(_summary(result, path), flush=True)
            if result.interrupted:
                return _interrupted(result, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
