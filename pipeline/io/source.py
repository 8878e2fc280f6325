"""What every log source hands the replay: the per-log :class:`LogContext` and batches of frames, :class:`FrameBatch`.

The frame path (DESIGN.md section 8)::

    source (fbid log | later: ROS 2 MCAP, rosbag2, ROS 1 bag)  -> LogContext + FrameBatch ... + events
      -> replay steps (pipeline.replay.steps)                   -> FrameResult (arrays with names)
      -> sinks (Parquet table, summary, Rerun; later MCAP)      one pass over the file

A source only decodes: it never computes. Every source yields the same :class:`FrameBatch`, with ``None`` for
what its log lacks (no efforts: no ``tau``; no controller: no ``qdd_des``, ``tau_ff``, ``contact_active``; no
simulator: no ``truth_*``). Values a source hands on are finite and within :data:`MAX_ABS_VALUE`; a source
refuses others with :func:`check_values` (one line naming the field, time and element).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from ..errors import InputError
from ..robot.profile import RobotProfile
from ..robot.spec import FRAME_SUFFIX, RobotSpec
from .reader import Event
from .schema import NamedSizes

__all__ = ["MAX_ABS_VALUE", "FrameBatch", "FrameSource", "LogContext", "check_values"]

# Values the replay accepts: finite and within +-1e100. No physical quantity in SI units comes near, and
# products of two such values (M qdd, squared norms) stay far from float64 overflow (1.8e308).
MAX_ABS_VALUE = 1e100


@dataclass(frozen=True)
class LogContext(NamedSizes):
    """What a log is about, for any source: the robot, the names that index the arrays, rates, labels.

    ``joint_names`` orders the last ``n`` entries of ``v`` (and ``q``'s last ``n``); ``contact_names`` the
    columns of ``FrameBatch.contact_active`` (contacts of ``robot``: points or ``<foot>_frame``);
    ``truth_point_names`` the points of ``truth_*`` (contact points of ``robot``). ``has_feedforward``: the log's
    ``tau_ff`` is an inverse-dynamics feedforward the replay should reproduce. ``controller_parameters``: what the
    log says about its controller (``weights`` by joint, ``model_mass_scale``), untrusted. ``profile``: the robot's
    limits and feet (:class:`~pipeline.robot.profile.RobotProfile`) when a source knows them better than the robot
    spec and URDF do; otherwise the replay derives them from ``robot`` with ``friction_coefficient``.
    """

    source: str  # the log's path as given (for messages)
    robot: RobotSpec
    joint_names: tuple[str, ...]
    contact_names: tuple[str, ...] = ()
    truth_point_names: tuple[str, ...] = ()
    base_link: str = ""
    scenario: str = ""
    controller: str = ""
    seed: int | None = None
    control_dt_ns: int | None = None
    has_feedforward: bool = False
    controller_parameters: Mapping[str, Any] = field(default_factory=dict)
    friction_coefficient: float | None = None  # the ground's Coulomb mu, if the log says it
    profile: RobotProfile | None = None  # limits and feet given explicitly (a profile file); None: from the robot

    @property
    def robot_name(self) -> str:
        return self.robot.name

    @property
    def feet(self) -> tuple[str, ...]:
        """Foot names of the robot spec: the order of the per-foot force arrays."""
        return tuple(self.robot.feet)

    def foot_of(self) -> dict[str, int]:
        """Index of the foot each contact point and foot frame belongs to."""
        out: dict[str, int] = {}
        for i, (foot, points) in enumerate(self.robot.feet.items()):
            for p in points:
                out[p] = i
            out[foot + FRAME_SUFFIX] = i
        return out


@dataclass(frozen=True)
class FrameBatch:
    """Consecutive frames of a log (``F`` frames), Pinocchio order; ``None``: the log does not have it.

    Shapes: ``t_ns (F,)`` int64 ns; ``q (F, nq)`` base xyz (world, m), quaternion xyzw, joints (rad);
    ``v (F, nv)`` base linear, angular (base frame), joints; ``qdd_des (F, nv)``; ``q_des, v_des, tau_ff, tau_fb,
    tau (F, n)`` (torques N m); ``contact_active (F, n_contacts)`` bool; ground truth aligned to the frames (NaN,
    False where no truth message has the frame's stamp): ``truth_force (F, P, 3)`` N on the robot (world),
    ``truth_position (F, P, 3)`` m (world), ``truth_in_contact (F, P)`` bool. ``wrench``: reserved for measured
    foot wrenches. ``qdd (F, nv)``: the acceleration estimated from the measurements (a robot's log, by
    :mod:`pipeline.state`), which the replay's inverse dynamics uses where the log has no ``qdd_des``.
    """

    t_ns: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray | None = None
    qdd_des: np.ndarray | None = None
    q_des: np.ndarray | None = None
    v_des: np.ndarray | None = None
    tau_ff: np.ndarray | None = None
    tau_fb: np.ndarray | None = None
    contact_active: np.ndarray | None = None
    truth_force: np.ndarray | None = None
    truth_position: np.ndarray | None = None
    truth_in_contact: np.ndarray | None = None
    wrench: np.ndarray | None = None
    qdd: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def has_truth(self) -> bool:
        return self.truth_force is not None


class FrameSource(Protocol):
    """A log opened for the replay (a context manager). One pass: :meth:`batches` then :meth:`events`."""

    context: LogContext
    damage: list[str]  # the LogDamageWarning messages issued (what of the log was lost)

    @property
    def frame_count(self) -> int | None:
        """Frames in the log if known before reading them (None: unknown, e.g. no summary)."""
        ...

    def batches(self, batch_frames: int) -> Iterator[FrameBatch]:
        """The frames in time order, ``batch_frames`` per batch (the last one shorter)."""
        ...

    def events(self) -> list[Event]:
        """The log's events in time order (after :meth:`batches` is exhausted: gathered on the same pass)."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...


def check_values(source: str, topic: str, t_ns: np.ndarray, fields: Mapping[str, np.ndarray],
                 element: Callable[[str, int], str]) -> None:
    """:class:`InputError` naming the field, frame and element of the first NaN, Inf or out-of-range value."""
    for name, a in fields.items():
        flat = a.reshape(len(a), -1)
        bad = ~(np.abs(flat) <= MAX_ABS_VALUE)  # NaN compares False
        if bad.any():
            i, j = (int(k[0]) for k in np.nonzero(bad))
            raise InputError(
                f"{source}: {topic} {name} is {flat[i, j]} at t_ns={int(t_ns[i])} ({element(name, j)}); the replay "
                f"needs finite values within +-{MAX_ABS_VALUE:g}"
            )
