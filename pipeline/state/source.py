"""A robot's ROS log as a :class:`~pipeline.io.source.FrameSource`: the decoding of :mod:`pipeline.io.ros` and the
estimation of :mod:`.estimate` composed, with the options that say how (:class:`RobotLogOptions`).

Everything after this source is the code that replays fbid's own logs: the same steps, columns, summary and sinks.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType
from typing import Any

from ..errors import InputError
from ..io.reader import Event
from ..io.ros.contacts_file import read_contacts_file
from ..io.ros.source import RosLog
from ..io.source import FrameBatch, LogContext, check_values
from ..robot.profile_file import load_profile_file
from ..robot.urdf import FootSpec
from .contacts import ContactThresholds
from .estimate import StateEstimator, StateOptions

__all__ = ["SOURCES", "RobotLogOptions", "RobotLogSource"]

SOURCES = ("auto", "fbid", "ros")


@dataclass(frozen=True)
class RobotLogOptions:
    """How to read a robot's log (``fbid replay`` options; the profile file fills what they leave out).

    - ``source``: ``auto`` (an fbid log if it has fbid's metadata, else a ROS log), ``fbid`` or ``ros`` (read
      even an fbid log by its standard topics only);
    - ``profile``: a robot profile file (TOML, :mod:`pipeline.robot.profile_file`); ``urdf``: a URDF file
      instead of the log's; ``feet``: the feet (``--feet``, replaces the profile's); ``lock``: values of URDF
      joints the log lacks (with the profile's); ``topics``: ``--topic ROLE=NAME``;
    - ``state``: the estimation's options; ``contacts_file``: a CSV of contact flags; ``resample_hz``: frames on a
      fixed-rate grid instead of the joint-state stamps.
    """

    source: str = "auto"
    profile: Path | None = None
    urdf: Path | None = None
    feet: tuple[FootSpec, ...] = ()
    lock: Mapping[str, float] = field(default_factory=dict)
    topics: Mapping[str, str] = field(default_factory=dict)
    state: StateOptions = field(default_factory=StateOptions)
    contacts_file: Path | None = None
    resample_hz: float | None = None

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise InputError(f"--source must be one of {', '.join(SOURCES)}, got {self.source!r}")
        if self.resample_hz is not None and not (math.isfinite(self.resample_hz) and self.resample_hz > 0):
            raise InputError(f"--resample-hz must be a positive number, got {self.resample_hz!r}")

    def to_json(self) -> dict[str, Any]:
        """The options as plain JSON values (``fbid batch`` compares them to skip up-to-date outputs)."""
        return {
            "source": self.source, "profile": None if self.profile is None else str(self.profile),
            "urdf": None if self.urdf is None else str(self.urdf),
            "feet": [[f.name, f.frame, f.kind] for f in self.feet], "lock": dict(self.lock),
            "topics": dict(self.topics), "cutoff_hz": self.state.cutoff_hz, "degree": self.state.degree,
            "contact_detection": self.state.contact_detection, "thresholds": self.state.thresholds.__dict__,
            "contacts_file": None if self.contacts_file is None else str(self.contacts_file),
            "resample_hz": self.resample_hz,
        }


class RobotLogSource:
    """A robot's ROS log, replayable (a :class:`~pipeline.io.source.FrameSource`; a context manager)."""

    has_truth = False

    def __init__(self, path: str | os.PathLike[str], options: RobotLogOptions = RobotLogOptions()) -> None:
        prof = load_profile_file(options.profile) if options.profile is not None else None
        feet = options.feet or (prof.feet if prof else ())
        urdf = options.urdf or (prof.urdf if prof else None)
        lock = {**(prof.lock if prof else {}), **options.lock}
        state = options.state
        if prof is not None and prof.contacts:
            state = replace(state, thresholds=ContactThresholds.from_mapping({**state.thresholds.__dict__,
                                                                              **prof.contacts}))
        self.log = RosLog(path, feet=feet, urdf=urdf, lock=lock, topics=options.topics,
                          resample_hz=options.resample_hz,
                          friction_coefficient=prof.friction_coefficient if prof else None,
                          effort_limit_Nm=prof.effort_limit_Nm if prof else None,
                          velocity_limit_radps=prof.velocity_limit_radps if prof else None)
        try:
            self.context: LogContext = self.log.context
            self.damage: list[str] = []
            cf = None
            if options.contacts_file is not None:
                cf = read_contacts_file(options.contacts_file, [f.name for f in feet])
            self.estimator = StateEstimator(self.context, self.log.model, self.log.setup, tuple(feet), state, cf)
            self.options = options
            self.profile_file = prof
        except BaseException:
            self.log.close()
            raise

    @property
    def frame_count(self) -> int | None:
        return self.log.frame_count

    def batches(self, batch_frames: int) -> Iterator[FrameBatch]:
        joints = self.context.joint_names
        for b in self.estimator.run(self.log.batches(batch_frames)):
            assert b.qdd is not None
            fields = {"q": b.q, "v": b.v, "qdd": b.qdd}
            if b.tau is not None:
                fields["tau"] = b.tau
            check_values(self.context.source, "the estimated state", b.t_ns, fields,
                         lambda name, j: _element(name, j, joints))
            yield b

    def events(self) -> list[Event]:
        return [Event(t, kind, detail) for t, kind, detail in self.estimator.events]

    def info(self) -> dict[str, Any]:
        """What the replay of this log used (the summary's ``robot_log``)."""
        s, est = self.log.setup, self.estimator
        return {
            "format": s.kind,
            "topics": {role: t.name for role, t in s.roles.chosen.items()},
            "urdf": s.urdf_source,
            "profile": None if self.options.profile is None else str(self.options.profile),
            "log_joints": list(s.log_joints),
            "locked_joints": dict(s.locked),
            "continuous_joints_as_revolute": list(s.continuous),
            "meshes_ignored": s.meshes_removed,
            "efforts": s.has_effort,
            "joint_velocities": "log" if s.has_velocity else "derivative of the positions",
            "base": {
                "orientation": "pose" if s.base == "pose" else "imu",
                "linear_velocity": est.velocity_source,
                "angular_velocity": est.angular_source,
            },
            "contacts": dict(est.contact_source),
            "smoothing": {"cutoff_hz": est.options.cutoff_hz, "degree": est.options.degree,
                          "half_width_s": est.h_s},
            "resample_hz": self.options.resample_hz,
            "frames_dropped": int(getattr(self.log, "dropped_frames", 0)) + est.dropped_frames,
        }

    def close(self) -> None:
        self.log.close()

    def __enter__(self) -> RobotLogSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _element(name: str, j: int, joints: tuple[str, ...]) -> str:
    base = ("base x", "base y", "base z", "quaternion x", "quaternion y", "quaternion z", "quaternion w") \
        if name == "q" else ("base vx", "base vy", "base vz", "base wx", "base wy", "base wz")
    if name == "tau":
        return f"joint {joints[j]!r}"
    return base[j] if j < len(base) else f"joint {joints[j - len(base)]!r}"

