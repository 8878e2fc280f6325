"""What every command line of the project shares (``fbid`` and ``fbid-sim``): exit codes, the replay options, the
progress bar, warnings as one line each, a quiet closed pipe.

Exit codes (see :mod:`pipeline.errors`): 0 success, 1 ``fbid batch`` with failed logs, 2 bad input, 3 robot
model, 4 log format, 5 output not writable, 130 interrupted, 141 the output pipe closed.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..errors import FbidError, InputError, LogDamageWarning
from ..io.ros.roles import parse_topic_overrides
from ..replay.config import DEFAULT_FORCE_ESTIMATORS, ReplayConfig
from ..robot.urdf import FootSpec
from ..state.estimate import CONTACT_DETECTION, StateOptions
from ..state.source import SOURCES, RobotLogOptions

__all__ = [
    "EXIT_BATCH_FAILED",
    "EXIT_BROKEN_PIPE",
    "EXIT_INTERRUPTED",
    "guarded_main",
    "one_line_errors",
    "progress_bar",
    "replay_config",
    "replay_options",
    "robot_log_options",
    "silence_stdout",
    "warning_lines",
]

EXIT_INTERRUPTED = 130
EXIT_BATCH_FAILED = 1
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a C tool killed by the closed pipe reports


@contextlib.contextmanager
def warning_lines(prog: str) -> Iterator[None]:
    """Print every :class:`LogDamageWarning` as one line ``<prog>: warning: <message>`` on stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", LogDamageWarning)
        shown: Callable[..., None] = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
            if issubclass(category, LogDamageWarning):
                print(f"{prog}: warning: {message}", file=sys.stderr)
            else:
                shown(message, category, *args, **kwargs)

        warnings.showwarning = show
        yield


def silence_stdout() -> None:
    """After a BrokenPipeError (``fbid inspect LOG | head -1``): point stdout at /dev/null so the interpreter's
    final flush does not fail again and print a traceback."""
    # stdout may have no file descriptor (pytest's capture): then there is nothing to redirect
    with contextlib.suppress(OSError, ValueError, io.UnsupportedOperation):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def guarded_main(prog: str, run: Callable[[], int]) -> int:
    """``run()`` with damage warnings as one line each; a closed output pipe is quiet (exit 141)."""
    with warning_lines(prog):
        try:
            code = run()
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
            return code
        except BrokenPipeError:
            silence_stdout()
            return EXIT_BROKEN_PIPE


def one_line_errors(prog: str, interrupted: str, command: Callable[[], int]) -> int:
    """``command()``, with the project's errors as one line ``<prog>: <message>`` on stderr (their exit code) and
    Ctrl-C as ``<prog>: <interrupted>`` (130)."""
    try:
        return int(command())
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except FbidError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return err.exit_code


@contextlib.contextmanager
def progress_bar(enabled: bool, unit: str, desc: str, *, total: float | None = None,
                 bar_format: str | None = None) -> Iterator[Callable[[float, float | None], None] | None]:
    """A tqdm bar on stderr as a ``progress(done, total)`` callback (None when disabled or stderr is no
    terminal: a bar in a log file is noise); ``total`` fixes the total up front (the callback's is then
    ignored); closed when the block ends."""
    if not (enabled and sys.stderr.isatty()):
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, file=sys.stderr, leave=False, desc=desc, bar_format=bar_format)

    def progress(done: float, of: float | None = None) -> None:
        if total is None:
            bar.total = of
        bar.n = done if bar.total is None else min(done, bar.total)
        bar.refresh()

    try:
        yield progress
    finally:
        bar.close()


def _weights(items: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InputError(f"--weights takes JOINT=W pairs, got {item!r}")
        try:
            w = float(value)
        except ValueError:
            raise InputError(f"--weights {item!r}: {value!r} is not a number") from None
        out[name] = w
    return out


def replay_options() -> argparse.ArgumentParser:
    """The replay options ``fbid replay`` and ``fbid batch`` both take (a parent parser)."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("replay options")
    g.add_argument("--weights", nargs="+", default=None, metavar="JOINT=W",
                   help="eq-16 joint weights (a small weight spares that joint: it minimises sum tau_i^2/w_i); "
                   "default: the weights recorded in the log, W = I if none; '--weights none' forces W = I")
    g.add_argument("--model-mass-scale", type=float, default=None, metavar="F",
                   help="replay with the model's link masses times F (default: the log controller's own model)")
    g.add_argument("--contacts", choices=("log", "truth"), default="log",
                   help="contact set per frame: the controller's belief (log, default) or the points with "
                   "ground-truth normal force above 1 N (truth)")
    g.add_argument("--force-estimator", nargs="+", default=None, metavar="NAME", dest="force_estimators",
                   help="contact-force estimators to run, the first being the replay's estimate 'est': eq17-diff "
                   "(eq 17, forward difference), eq17-smooth (eq 17, zero-phase smoothing differentiator), momentum "
                   "(generalized-momentum balance), eq6 (constrained dynamics), feasible (the first other one "
                   "projected onto friction cones and soles); 'pred' (the controller's belief) is always computed; "
                   f"default: {' '.join(DEFAULT_FORCE_ESTIMATORS)}")
    g.add_argument("--force-cutoff-hz", type=float, default=20.0, metavar="HZ",
                   help="bandwidth (-3 dB) of eq17-smooth and momentum (default 20 Hz)")
    g.add_argument("--mu", type=float, default=None, metavar="MU",
                   help="friction coefficient of the feasibility checks and of 'feasible' (default: the robot "
                   "profile's, else the log's ground's; none known: the cone check is skipped)")
    g.add_argument("--batch-frames", type=int, default=2048, metavar="N",
                   help="frames processed per batch (memory is bounded by this, not by the log length)")
    g.add_argument("--quiet", action="store_true", help="no progress bar, no report (failures are still listed)")
    r = p.add_argument_group("robot logs (ROS 2 MCAP, rosbag2 folders, ROS 1 bags)")
    r.add_argument("--source", choices=SOURCES, default="auto",
                   help="auto: an fbid log if the file has fbid's metadata, else a ROS log; ros: read even an fbid "
                   "log by its standard topics only")
    r.add_argument("--profile", type=Path, metavar="FILE.toml",
                   help="the robot profile kept beside the URDF: feet, soles, friction, limits, locked joints")
    r.add_argument("--urdf", type=Path, metavar="FILE", help="the URDF (default: the log's /robot_description)")
    r.add_argument("--feet", nargs="+", default=None, metavar="FRAME[:point|:6d]",
                   help="contact frames (URDF links): point = a 3-D force at the frame origin, 6d = the full wrench "
                   "(flat feet); replaces the profile's feet")
    r.add_argument("--lock", nargs="+", default=None, metavar="JOINT=VALUE",
                   help="value of a URDF joint the log lacks (default 0; rad or m)")
    r.add_argument("--topic", nargs="+", default=None, metavar="ROLE=NAME",
                   help="choose a topic: joint_states, base_pose, base_twist, imu, robot_description, wrench:<foot>, "
                   "contact:<foot>")
    r.add_argument("--contact-detection", choices=CONTACT_DETECTION, default="auto",
                   help="which feet touch: auto (the log's flags, else its force topics, else the forces the joint "
                   "efforts imply, else kinematics), or one of them")
    r.add_argument("--contacts-file", type=Path, metavar="FILE.csv",
                   help="contact flags by time (t_s or t_ns, one 0/1 column per foot)")
    r.add_argument("--cutoff-hz", type=float, default=20.0, metavar="HZ",
                   help="bandwidth of the zero-phase smoothing differentiator (default 20)")
    r.add_argument("--resample-hz", type=float, default=None, metavar="HZ",
                   help="frames on a fixed-rate grid instead of the joint-state stamps")
    return p


def _pairs(option: str, items: Sequence[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"{option} takes NAME=NUMBER pairs, got {item!r}") from None
        if not sep or not name:
            raise InputError(f"{option} takes NAME=NUMBER pairs, got {item!r}")
    return out


def robot_log_options(args: argparse.Namespace) -> RobotLogOptions:
    """The :class:`RobotLogOptions` of the robot-log options given."""
    return RobotLogOptions(
        source=args.source, profile=args.profile, urdf=args.urdf,
        feet=tuple(FootSpec.parse(f) for f in args.feet or ()), lock=_pairs("--lock", args.lock),
        topics=parse_topic_overrides(args.topic or ()),
        state=StateOptions(cutoff_hz=args.cutoff_hz, contact_detection=args.contact_detection),
        contacts_file=args.contacts_file, resample_hz=args.resample_hz,
    )


def replay_config(args: argparse.Namespace) -> ReplayConfig:
    """The frozen :class:`ReplayConfig` of the :func:`replay_options` given."""
    weights = None
    if args.weights is not None:
        weights = {} if args.weights == ["none"] else _weights(args.weights)
    estimators = DEFAULT_FORCE_ESTIMATORS if args.force_estimators is None else tuple(args.force_estimators)
    return ReplayConfig(weights=weights, model_mass_scale=args.model_mass_scale, contacts=args.contacts,
                        batch_frames=args.batch_frames, robot=robot_log_options(args),
                        force_estimators=estimators, force_cutoff_hz=args.force_cutoff_hz, mu=args.mu)
