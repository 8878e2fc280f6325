"""The state of a robot from its log's measurements, streamed: base pose and velocity, contacts, accelerations.

:class:`StateEstimator` turns the :class:`~pipeline.io.ros.source.MeasuredFrames` of a robot's log into the
:class:`~pipeline.io.source.FrameBatch` es the replay steps take (``q``, ``v``, ``tau``, ``contact_active`` and the
estimated acceleration ``qdd``), in two stages over a rolling buffer:

- stage A, per frame once the samples ``h`` (the smoothing half-width) after it are in: joint velocities (the
  log's, or the derivative of the smoothed positions), the base orientation (the pose's, else the IMU's) and
  angular velocity (the log's twist, else the IMU's gyro, else the derivative of the poses), the contacts
  (:mod:`.contacts`: the log's flags, else its foot forces, else the kinematics; or a user's file), and the base
  linear velocity (the twist, else the derivative of the poses, else the leg kinematics of the stance feet:
  ``v = -R^T mean_stance(J_f [0, omega, qd])``, the standard kinematic-inertial estimate, with the position
  integrated from it and its height set so the lowest stance foot is at z = 0);
- stage B, once stage A is done ``h`` after the frame: ``qdd``, the zero-phase smoothing derivative
  (:func:`~.differentiate.local_polynomial_derivatives`, biweight local polynomial on the uneven stamps) of the
  joint positions (order 2) and of the base velocities (order 1; of the poses, order 2, where the velocity came
  from them). Never a raw finite difference of measured velocities.

Every derivative is evaluated with its neighbours' samples as context and times taken from one origin, so a log
streamed in batches of any size gives the same numbers as the whole log at once. Frames whose window holds too
few samples (a gap in the log) are dropped and counted.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from ..dynamics.estimators import generalized_contact_force, project_contact_forces
from ..dynamics.svd import contact_decomposition
from ..errors import InputError, LogFormatError
from ..io.ros.source import MeasuredFrames, RosLogSetup
from ..io.source import FrameBatch, LogContext
from ..robot.model import RobotModel
from ..robot.urdf import FootSpec
from .contacts import ContactThresholds, force_contacts, kinematic_contacts, switch_events
from .differentiate import base_motion_from_poses, cutoff_constant, local_polynomial_derivatives

__all__ = ["CONTACT_DETECTION", "StateEstimator", "StateOptions"]

CONTACT_DETECTION = ("auto", "flags", "force", "dynamics", "kinematic")
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_GRAVITY = 9.81


@dataclass(frozen=True)
class StateOptions:
    """How to estimate: ``cutoff_hz`` (-3 dB of the smoothing, the window follows) and ``degree`` of the local
    polynomial; ``contact_detection``: ``auto`` (per foot, the first the log allows: its contact flags, its force
    sensor, the kinematics), or one of them for every foot; ``thresholds`` of the detection."""

    cutoff_hz: float = 20.0
    degree: int = 3
    contact_detection: str = "auto"
    thresholds: ContactThresholds = field(default_factory=ContactThresholds)

    def __post_init__(self) -> None:
        if isinstance(self.cutoff_hz, bool) or not (isinstance(self.cutoff_hz, int | float)
                                                    and math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise InputError(f"--cutoff-hz must be a positive number, got {self.cutoff_hz!r}")
        if not (isinstance(self.degree, int) and 2 <= self.degree <= 5):
            raise InputError(f"the smoothing degree must be 2..5, got {self.degree!r}")
        if self.contact_detection not in CONTACT_DETECTION:
            raise InputError(f"contact detection must be one of {', '.join(CONTACT_DETECTION)}, got "
                             f"{self.contact_detection!r}")

    @property
    def half_width_s(self) -> float:
        return cutoff_constant(self.degree) / self.cutoff_hz


class _Kinematics:
    """Per frame, by Pinocchio: each foot's lowest-point height and velocity relative to the base (world-aligned),
    and each foot's rotation (its sensor's force to the world)."""

    def __init__(self, model: RobotModel, feet: tuple[FootSpec, ...], spec_feet: Mapping[str, tuple[str, ...]]):
        self.model = model
        pm = model.model
        self.data = pm.createData()
        self.points = [[pm.getFrameId(p) for p in spec_feet[f.name]] for f in feet]
        self.frames = [pm.getFrameId(f.name + "_frame") for f in feet]

    def __call__(self, quat: np.ndarray, qj: np.ndarray, omega: np.ndarray, vj: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        F, nf = len(qj), len(self.frames)
        pm, data = self.model.model, self.data
        height = np.empty((F, nf))
        vel = np.empty((F, nf, 3))
        rot = np.empty((F, nf, 3, 3))
        q = np.zeros(pm.nq)
        v = np.zeros(pm.nv)
        for k in range(F):
            q[3:7] = quat[k]
            q[7:] = qj[k]
            v[3:6] = omega[k]
            v[6:] = vj[k]
            pin.forwardKinematics(pm, data, q, v)
            pin.updateFramePlacements(pm, data)
            for i, (pts, fid) in enumerate(zip(self.points, self.frames, strict=True)):
                height[k, i] = min(data.oMf[p].translation[2] for p in pts)
                vel[k, i] = pin.getFrameVelocity(pm, data, fid, _LWA).linear
                rot[k, i] = data.oMf[fid].rotation
        return height, vel, rot


def _rotate_inverse(quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``R(quat)^T vec`` for ``(F, 4)`` xyzw and ``(F, 3)``."""
    u = -quat[:, :3]
    w = quat[:, 3:4]
    t = 2.0 * np.cross(u, vec)
    return vec + w * t + np.cross(u, t)


class StateEstimator:
    """See the module docstring. ``contacts_file``: ``(t_ns (K,), flags (K, n_feet))`` from a user's file."""

    def __init__(self, context: LogContext, model: RobotModel, setup: RosLogSetup, feet: tuple[FootSpec, ...],
                 options: StateOptions, contacts_file: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.ctx, self.model, self.setup, self.feet, self.options = context, model, setup, feet, options
        self.h_s = options.half_width_s
        self.h_ns = round(self.h_s * 1e9)
        self.kin = _Kinematics(model, feet, context.robot.feet)
        self.weight_N = model.total_mass_kg * _GRAVITY
        self.contacts_file = contacts_file
        self.events: list[tuple[int, str, dict[str, Any]]] = []
        self.dropped_frames = 0
        self._t0: int | None = None
        self._state = np.zeros(len(feet), dtype=bool)  # contacts before the next stage-A frame
        self._dyn_state = np.ones(len(feet), dtype=bool)  # forces from the efforts: before the next stage-B frame
        self._last_contacts: np.ndarray | None = None
        self._pos = np.zeros(3)  # integrated base position (IMU-only base)
        self._last_world_v: tuple[int, np.ndarray] | None = None
        self.contact_source: dict[str, str] = {}
        self.velocity_source = ""
        self.angular_source = ""

    # ------------------------------------------------------------------ sources of each quantity
    def _choose(self, mf: MeasuredFrames) -> None:
        s = self.setup
        pose = s.roles.get("base_pose")
        twist = s.roles.get("base_twist")
        imu = s.roles.get("imu")
        if mf.base_angular is not None and twist is not None:
            self.angular_source = f"twist {twist.name}"
        elif imu is not None and mf.imu_gyro is not None:
            self.angular_source = f"gyro {imu.name}"
        else:
            self.angular_source = "derivative of the poses"
        if mf.base_linear is not None and twist is not None:
            self.velocity_source = f"twist {twist.name}"
        elif pose is not None:
            self.velocity_source = f"derivative of the poses {pose.name}"
        else:
            self.velocity_source = "leg kinematics of the stance feet"
        mode = self.options.contact_detection
        for i, foot in enumerate(self.feet):
            flags = mf.contact_flags is not None and not np.isnan(mf.contact_flags[0, i])
            force = mf.wrench is not None and not np.isnan(mf.wrench[0, i, 0])
            if self.contacts_file is not None:
                src = "file"
            elif mode == "flags" or (mode == "auto" and flags):
                src = "flags"
            elif mode == "force" or (mode == "auto" and force):
                src = "force"
            elif mode == "dynamics" or (mode == "auto" and mf.tau is not None):
                src = "dynamics"
            else:
                src = "kinematic"
            if src == "dynamics" and mf.tau is None:
                raise LogFormatError(f"{self.ctx.source}: contact detection 'dynamics' needs joint efforts, which "
                                     "the log's joint states lack")
            if (src == "flags" and not flags) or (src == "force" and not force):
                raise LogFormatError(f"{self.ctx.source}: contact detection {src!r} for foot {foot.name!r}: the log "
                                     f"has no {'contact flag' if src == 'flags' else 'force'} topic for it")
            role = s.roles.get(f"{'contact' if src == 'flags' else 'wrench'}:{foot.name}")
            self.contact_source[foot.name] = {"file": "contacts file", "kinematic": "kinematics",
                                              "dynamics": "forces from the joint efforts"}.get(
                src, f"{src} {role.name if role else ''}".strip())

    def run(self, batches: Iterator[MeasuredFrames]) -> Iterator[FrameBatch]:
        """The frame batches (one per incoming batch once the lookahead is in; the rest at the end)."""
        buf: _Buffer | None = None
        for mf in batches:
            if not mf.n_frames:
                continue
            if buf is None:
                self._choose(mf)
                self._t0 = int(mf.t_ns[0])
                buf = _Buffer()
            buf.append(mf)
            out = self._advance(buf, ended=False)
            if out is not None:
                yield out
        if buf is not None:
            out = self._advance(buf, ended=True)
            if out is not None:
                yield out

    def _t_s(self, t_ns: np.ndarray) -> np.ndarray:
        assert self._t0 is not None
        return (t_ns - self._t0).astype(float) * 1e-9

    def _advance(self, buf: _Buffer, ended: bool) -> FrameBatch | None:
        t = buf.t
        a_end = len(t) if ended else int(np.searchsorted(t, t[-1] - self.h_ns, side="right"))
        if a_end > buf.a_done:
            self._stage_a(buf, buf.a_done, a_end)
            buf.a_done = a_end
        if buf.a_done == 0:
            return None
        b_end = buf.a_done if ended else int(np.searchsorted(t, t[buf.a_done - 1] - self.h_ns, side="right"))
        if b_end <= buf.b_done:
            return None
        out = self._stage_b(buf, buf.b_done, b_end)
        buf.b_done = b_end
        buf.trim(int(np.searchsorted(t, t[b_end - 1] - self.h_ns, side="left")) if b_end < len(t) else b_end)
        return out

    # ------------------------------------------------------------------ stage A
    def _stage_a(self, b: _Buffer, a0: int, a1: int) -> None:
        at = np.arange(a0, a1)
        t_s = self._t_s(b.t)
        h, deg = self.h_s, self.options.degree
        m = b.m
        vj = m["v"][a0:a1] if "v" in m else local_polynomial_derivatives(t_s, m["q"], h, deg, (1,), at)[0]
        if "base_quat" in m:
            quat = m["base_quat"][a0:a1]
        else:
            quat = m["imu_quat"][a0:a1]
            if np.isnan(quat).any():
                raise LogFormatError(f"{self.ctx.source}: the IMU gives no orientation (orientation_covariance[0] = "
                                     "-1) and the log has no base pose: the base orientation is unknown")
        motion = None
        if self.angular_source.startswith("derivative") or self.velocity_source.startswith("derivative"):
            motion = base_motion_from_poses(t_s, m["base_position"], m["base_quat"], h, deg, at)
        if self.angular_source.startswith("twist"):
            omega = m["base_angular"][a0:a1]
        elif self.angular_source.startswith("gyro"):
            omega = m["imu_gyro"][a0:a1]
        else:
            assert motion is not None
            omega = motion.angular_radps
        height, vel, rot = self.kin(quat, m["q"][a0:a1], np.nan_to_num(omega), np.nan_to_num(vj))
        contacts = self._contacts(b, a0, a1, height, vel, rot)
        if self.velocity_source.startswith("twist"):
            lin = m["base_linear"][a0:a1]
        elif motion is not None and self.velocity_source.startswith("derivative"):
            lin = motion.linear_mps
        else:
            lin = self._leg_odometry(quat, vel, contacts)
        pos = m["base_position"][a0:a1] if "base_position" in m else self._integrate(b.t[a0:a1], quat, lin,
                                                                                     height, contacts)
        b.set_a(a0, a1, vj=vj, quat=quat, omega=omega, lin=lin, pos=pos, contacts=contacts)

    def _contacts(self, b: _Buffer, a0: int, a1: int, height: np.ndarray, vel: np.ndarray,
                  rot: np.ndarray) -> np.ndarray:
        F, th = a1 - a0, self.options.thresholds
        out = np.zeros((F, len(self.feet)), dtype=bool)
        kin = kinematic_contacts(height, vel, self._state, th)
        m = b.m
        for i, foot in enumerate(self.feet):
            src = self.contact_source[foot.name]
            if src in ("kinematics", "forces from the joint efforts"):  # the latter refined in stage B
                out[:, i] = kin[:, i]
            elif src == "contacts file":
                assert self.contacts_file is not None
                ft, flags = self.contacts_file
                j = np.searchsorted(ft, b.t[a0:a1], side="right") - 1
                out[:, i] = np.where(j >= 0, flags[np.maximum(j, 0), i] > 0.5, False)
            elif src.startswith("flags"):
                out[:, i] = m["contact_flags"][a0:a1, i] > 0.5
            else:
                f_world = np.einsum("fij,fj->fi", rot[:, i], m["wrench"][a0:a1, i, :3])
                out[:, i] = force_contacts(f_world[:, 2:3], self.weight_N, self._state[i:i + 1], th)[:, 0]
        self._state = out[-1].copy()
        return out

    def _leg_odometry(self, quat: np.ndarray, vel: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """``v = -R^T mean_stance(u_f)`` (base frame); the last estimate is held through frames without stance."""
        n = contacts.sum(axis=1)
        mean = np.einsum("fi,fic->fc", contacts.astype(float), vel) / np.maximum(n, 1)[:, None]
        lin = -_rotate_inverse(quat, mean)
        for k in np.flatnonzero(n == 0):
            lin[k] = lin[k - 1] if k else 0.0
        return lin

    def _integrate(self, t_ns: np.ndarray, quat: np.ndarray, lin: np.ndarray, height: np.ndarray,
                   contacts: np.ndarray) -> np.ndarray:
        """Base position: x, y integrated from the world velocity (trapezoid), z with the lowest stance foot at 0."""
        conj = quat * np.array([-1.0, -1.0, -1.0, 1.0])
        w = _rotate_inverse(conj, lin)  # R v
        prev = self._last_world_v
        t_prev = int(t_ns[0]) if prev is None else prev[0]
        w_prev = w[0] if prev is None else prev[1]
        dt = np.diff(np.concatenate([[t_prev], t_ns])).astype(float) * 1e-9
        steps = 0.5 * (w + np.vstack([w_prev, w[:-1]])) * dt[:, None]
        pos = self._pos + np.cumsum(steps, axis=0)
        stance_h = np.where(contacts, height, np.inf).min(axis=1)
        pos[:, 2] = np.where(np.isfinite(stance_h), -stance_h, pos[:, 2])
        self._pos = pos[-1].copy()
        self._last_world_v = (int(t_ns[-1]), w[-1].copy())
        return pos

    # ------------------------------------------------------------------ stage B
    def _stage_b(self, b: _Buffer, b0: int, b1: int) -> FrameBatch | None:
        at = np.arange(b0, b1)
        t_s = self._t_s(b.t)
        h, deg = self.h_s, self.options.degree
        m, a = b.m, b.a
        qdd_j = local_polynomial_derivatives(t_s, m["q"], h, deg, (2,), at)[0]
        lin_acc = ang_acc = None
        if self.velocity_source.startswith("derivative") or self.angular_source.startswith("derivative"):
            motion = base_motion_from_poses(t_s, m["base_position"], m["base_quat"], h, deg, at)
            lin_acc = motion.linear_acc_mps2 if self.velocity_source.startswith("derivative") else None
            ang_acc = motion.angular_acc_radps2 if self.angular_source.startswith("derivative") else None
        t_a = t_s[: b.a_done]  # stage A is done for these frames
        if lin_acc is None:
            lin_acc = local_polynomial_derivatives(t_a, a["lin"], h, deg, (1,), at)[0]
        if ang_acc is None:
            ang_acc = local_polynomial_derivatives(t_a, a["omega"], h, deg, (1,), at)[0]
        q = np.concatenate([a["pos"][b0:b1], a["quat"][b0:b1], m["q"][b0:b1]], axis=1)
        v = np.concatenate([a["lin"][b0:b1], a["omega"][b0:b1], a["vj"][b0:b1]], axis=1)
        qdd = np.concatenate([lin_acc, ang_acc, qdd_j], axis=1)
        tau = m["tau"][b0:b1] if "tau" in m else None
        ok = np.isfinite(qdd).all(axis=1) & np.isfinite(v).all(axis=1) & np.isfinite(q).all(axis=1)
        if tau is not None:
            ok &= np.isfinite(tau).all(axis=1)
        self.dropped_frames += int((~ok).sum())
        if not ok.any():
            return None
        idx = np.flatnonzero(ok)
        t, q, v, qdd = b.t[b0:b1][idx].astype(np.int64), q[idx], v[idx], qdd[idx]
        tau = None if tau is None else tau[idx]
        contacts = a["contacts"][b0:b1][idx].copy()
        dyn = [i for i, f in enumerate(self.feet) if self.contact_source[f.name].startswith("forces from")]
        if dyn:
            assert tau is not None
            fz = self._dynamic_normal_forces(q, v, qdd, tau)
            contacts[:, dyn] = force_contacts(fz[:, dyn], self.weight_N, self._dyn_state[dyn],
                                              self.options.thresholds)
            self._dyn_state = contacts[-1].copy()
        self.events += switch_events(t, contacts, self._last_contacts, tuple(f.name for f in self.feet))
        self._last_contacts = contacts[-1].copy()
        return FrameBatch(t_ns=t, q=q, v=v, tau=tau, contact_active=contacts, qdd=qdd)

    def _dynamic_normal_forces(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``(F, n_feet)`` world-z force on each foot by eq 17 with every foot in contact and the measured torque:
        a foot in the air gets none (``M qdd + h - S^T tau`` lies in the span of the stance feet's rows)."""
        names = [f.contact_name for f in self.feet]
        fd = self.model.batch_dynamics(q, v, names)
        lam = project_contact_forces(contact_decomposition(fd.J_c), generalized_contact_force(fd.M, fd.h, qdd, tau))
        rows = np.cumsum([0] + [self.model.contacts[n].rows for n in names])[:-1]
        return lam[:, rows + 2]


class _Buffer:
    """The rolling window of measured frames (``m``) and their stage-A values (``a``); ``a_done``, ``b_done``:
    frames done by each stage (indices into the window)."""

    def __init__(self) -> None:
        self.t = np.zeros(0, np.int64)
        self.m: dict[str, np.ndarray] = {}
        self.a: dict[str, np.ndarray] = {}
        self.a_done = 0
        self.b_done = 0

    def append(self, mf: MeasuredFrames) -> None:
        self.t = np.concatenate([self.t, mf.t_ns])
        for name in ("q", "v", "tau", "base_position", "base_quat", "base_linear", "base_angular", "imu_quat",
                     "imu_gyro", "wrench", "contact_flags"):
            x = getattr(mf, name)
            if x is not None:
                self.m[name] = x if name not in self.m else np.concatenate([self.m[name], x])

    def set_a(self, a0: int, a1: int, **values: np.ndarray) -> None:
        for k, v in values.items():
            if k not in self.a:
                self.a[k] = np.zeros((0, *v.shape[1:]), dtype=v.dtype)
            assert len(self.a[k]) == a0
            self.a[k] = np.concatenate([self.a[k], v])

    def trim(self, keep_from: int) -> None:
        if keep_from <= 0:
            return
        self.t = self.t[keep_from:]
        self.m = {k: v[keep_from:] for k, v in self.m.items()}
        self.a = {k: v[keep_from:] for k, v in self.a.items()}
        self.a_done -= keep_from
        self.b_done -= keep_from
