"""Controllers: PD only, and the paper's feedforward ID + PD (eq 18), with eq 19-20 balance.

Every controller uses the ``pipeline`` model and math (never DART's dynamics), so a replay of its
log recomputes the logged feedforward torque exactly. One controller serves every robot (robots are
data): the stance set comes from the motion, the gains from the robot's inertia.

- eq 18: ``tau = ID(q, qd, qdd_d) + Kp (q_d - q) + Kd (qd_d - qd)`` with ID from eq 15 (and eq 16
  weights when given);
- ``qdd_d`` is planned in the null space of the contacts: the base acceleration is solved so that
  ``J_C qdd + Jdot_C qd = 0`` holds with the desired joint accelerations, then any remaining
  inconsistency is projected out. The drift ``Jdot_C qd`` is evaluated at the measured ``qd``
  (``drift_velocity="measured"``, the default) or at the planned velocity made consistent with the
  contacts (``"planned"``: joints ``qd_d``, base ``-J_b^+ J_j qd_d``), which keeps the measured
  velocity out of the feedforward's acceleration: measured on the quadruped's rock board, the
  measured-velocity drift gives the front-left knee's feedforward a velocity gain
  ``|d tau_ff / d qd|`` up to 0.10 N m s/rad, 3.5x its PD damping (0.030, at the zero-order-hold
  cap), and passes the feet's contact oscillation into the feedforward (see ``sims.scenarios.quadruped``);
- eq 19-20 (balance): a base x-y task ``xdd = xdd_d + Kp_x (x_d - x) + Kd_x (xd_d - xd)`` with
  ``J_C`` stacked on the task Jacobian, the desired posture acceleration in the null space:
  ``qdd = qdd_ref + J_aug^+ (b_aug - J_aug qdd_ref)``; optionally the base orientation (held upright)
  as three more task rows (:class:`BalanceGains`). The PD tracks the plan (``q_des``, ``qd_des``);
- within limits (``ControllerConfig.limits``, :mod:`.limits`): the feedforward is eq 15 where eq 15 plus the
  feedback is within the joints' torque limits and the eq-17 forces within the contact-force limits, else
  :func:`pipeline.bounded_inverse_dynamics` redistributes it among the joints (``ControlOutput.id_status``); the
  command ``tau_ff + tau_fb`` is then within the torque limits in every frame. PD only is not limited (its
  command is clamped by the actuators, :class:`~sims.plant.actuators.ActuatorModel`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from pipeline import DEFAULT_RANK_RTOL, BodyInertia, RobotProfile, RobotSpec, bounded_inverse_dynamics, inverse_dynamics
from pipeline.dynamics.grouped import frame_basis
from pipeline.errors import InputError

from .gains import BalanceGains, Gains
from .limits import ContactForceLimits, ControlLimits

__all__ = ["CONTROLLERS", "DRIFT_VELOCITIES", "ControlOutput", "Controller", "ControllerConfig", "Reference"]

CONTROLLERS = ("pd", "pdff")
DRIFT_VELOCITIES = ("measured", "planned")


class Reference(NamedTuple):
    """What a motion asks for at one control instant."""

    q_des: np.ndarray  # (n,) rad
    v_des: np.ndarray  # (n,) rad/s
    a_des: np.ndarray  # (n,) rad/s^2
    stance: tuple[str, ...]  # feet in contact (the controller's contact belief)
    base_xy: np.ndarray | None = None  # (3, 2): desired base x-y position, velocity, acceleration (world)


class ControlOutput(NamedTuple):
    tau: np.ndarray  # (n,) applied torque, N m
    tau_ff: np.ndarray  # (n,) feedforward (eq 15), zero for PD only
    tau_fb: np.ndarray  # (n,) PD feedback
    qdd_des: np.ndarray  # (nv,) desired accelerations given to the ID
    contacts: tuple[str, ...]  # contact names used by the ID (points or foot frames)
    contact_forces: np.ndarray  # (m,) eq-17 prediction for those contacts
    reference: Reference  # what the PD tracked (the motion's, or the integrated eq 19-20 reference)
    id_status: str = "eq15"  # pipeline.bounded_inverse_dynamics' status ("eq15": the feedforward is eq 15's)


@dataclass(frozen=True)
class ControllerConfig:
    mode: str  # "pd" | "pdff"
    gains: Gains
    weights: np.ndarray | None = None  # eq 16 joint weights (small = spared), model joint order
    contact_mode: str = "6d"  # "6d" foot frames or "point" sole corners
    mass_scale: float = 1.0  # model error: the controller's link masses x this
    body_inertias: dict[str, BodyInertia] | None = None  # model error: per-body parameters (pipeline.robot.inertias)
    limits: ControlLimits | None = None  # torque and contact-force limits of the feedforward (None: eq 15 as is)
    balance: BalanceGains | None = None
    control_dt: float = 0.002
    # balance only: the PD reference integrated from qdd_d and pulled to the plan with this time constant
    # (0: off, the PD tracks the plan). Off by default: measured on biped_stepping, the integrated
    # reference drifts from the plan (the base tilted 0.2 rad by 7 s with base gains 10/6) and makes
    # any stiffer eq-19 gain unstable (50/14: fall at 3.7 s with 0.5 s, none in 10 s with 0)
    reference_leak_s: float = 0.0
    # where eq 15's contact drift Jdot_C qd is evaluated: "measured" qd, or "planned" (qd_d with the base
    # velocity consistent with the contacts; see the module docstring)
    drift_velocity: str = "measured"
    # balance only: the PD tracks the plan plus the joint motion that corrects the eq-19 task's base errors at the
    # position level (the balance task reaching a PD-only controller through its reference; see compute)
    balance_reference: bool = False
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in CONTROLLERS:
            raise InputError(f"controller must be one of {CONTROLLERS}, got {self.mode!r}")
        if self.drift_velocity not in DRIFT_VELOCITIES:
            raise InputError(f"drift_velocity must be one of {DRIFT_VELOCITIES}, got {self.drift_velocity!r}")


class Controller:
    """eq 18 (or PD only) for any robot spec."""

    def __init__(self, spec: RobotSpec, config: ControllerConfig) -> None:
        self.spec = spec
        self.config = config
        self.model = spec.model(mass_scale=config.mass_scale, body_inertias=config.body_inertias)
        n = self.model.n_joints
        self.force_limits = None
        if config.limits is not None and config.limits.contact_limits:
            self.force_limits = ContactForceLimits(RobotProfile.from_spec(spec, self.model), config.limits)
        if config.gains.kp.shape != (n,):
            raise InputError(f"gains have {config.gains.kp.shape[0]} entries, the robot has {n} joints")
        self._stance_cache: dict[tuple[str, ...], list[str]] = {}
        self._gains_cache: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}
        self._foot_joints = _foot_joints(spec, self.model) if config.gains.scheduled else {}
        self._q_ref: np.ndarray | None = None
        self._v_ref: np.ndarray | None = None

    def gains_for(self, stance: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """``(kp, kd)`` of this stance: the swing gains on the joints of the feet not in it (:class:`Gains`)."""
        g = self.config.gains
        if not g.scheduled:
            return g.kp, g.kd
        out = self._gains_cache.get(stance)
        if out is None:
            swinging = np.zeros(self.model.n_joints, dtype=bool)
            for foot, mask in self._foot_joints.items():
                if foot not in stance:
                    swinging |= mask
            out = self._gains_cache[stance] = g.select(swinging)
        return out

    def contacts_for(self, stance: tuple[str, ...]) -> list[str]:
        names = self._stance_cache.get(stance)
        if names is None:
            names = self.spec.stance_contacts(stance, self.config.contact_mode)
            self._stance_cache[stance] = names
        return names

    def _balance_rows(self, q: np.ndarray, v: np.ndarray, ref: Reference) -> tuple[list[np.ndarray], ...]:
        """The eq-19 base task rows on top of ``J_C`` (x-y, then the orientation's when configured): Jacobians,
        acceleration targets (minus the rows' drift), position errors and velocity errors."""
        nv = self.model.nv
        g = self.config.balance
        assert g is not None and ref.base_xy is not None
        R = _base_rotation(q)
        omega, v_lin = v[3:6], v[0:3]
        x, xd = q[0:2], (R @ v_lin)[0:2]
        Jt = np.zeros((2, nv))
        Jt[:, 0:3] = R[0:2, :]
        drift = (R @ _cross(omega, v_lin))[0:2]
        e_x, e_v = ref.base_xy[0] - x, ref.base_xy[1] - xd
        rows, targets, e_pos, e_vel = [Jt], [ref.base_xy[2] + g.kp * e_x + g.kd * e_v - drift], [e_x], [e_v]
        if g.orientation_kp > 0 or g.orientation_kd > 0:
            # base orientation held upright (the plan's): angular acceleration in the base frame
            Jr = np.zeros((3, nv))
            Jr[:, 3:6] = np.eye(3)
            e_r = pin.log3(R.T)
            rows.append(Jr)
            targets.append(g.orientation_kp * e_r - g.orientation_kd * omega)
            e_pos.append(e_r)
            e_vel.append(-omega)
        return rows, targets, e_pos, e_vel

    def desired_accelerations(self, q: np.ndarray, v: np.ndarray, ref: Reference, fd) -> np.ndarray:
        """``qdd_d`` consistent with the contacts (and the eq-19 base task when configured)."""
        return self._accelerations_and_reference(q, v, ref, fd)[0]

    def _accelerations_and_reference(self, q: np.ndarray, v: np.ndarray, ref: Reference,
                                     fd) -> tuple[np.ndarray, Reference]:
        """``qdd_d`` (:meth:`desired_accelerations`) and the PD's reference: the motion's, or with
        ``balance_reference`` the motion's plus the joint motion that moves the base by the task's position and
        velocity errors with the contacts kept (``J_aug^+ [0; e]``: the eq-19 task at the position level)."""
        nv = self.model.nv
        J, d = fd.J_c, fd.Jdot_v
        qdd = np.zeros(nv)
        qdd[6:] = ref.a_des
        if J.shape[0]:
            Jb = J[:, :6]
            JbtJb = Jb.T @ Jb + _DAMP_6
            if self.config.drift_velocity == "planned":
                d = self._planned_drift(q, ref, fd, JbtJb)
            # base acceleration so that J_b qdd_b = -(Jdot v + J_j a_des)  (damped least squares)
            rhs = -(d + J[:, 6:] @ ref.a_des)
            qdd[:6] = np.linalg.solve(JbtJb, Jb.T @ rhs)
        rows, targets = [J], [-d]
        e_pos: list[np.ndarray] = []
        e_vel: list[np.ndarray] = []
        if self.config.balance is not None and ref.base_xy is not None:
            task_rows, task_targets, e_pos, e_vel = self._balance_rows(q, v, ref)
            rows += task_rows
            targets += task_targets
        Ja = rows[0] if len(rows) == 1 else np.vstack(rows)  # (J alone: the same values as its copy)
        if not Ja.shape[0]:
            return qdd, ref
        ba = targets[0] if len(targets) == 1 else np.concatenate(targets)
        if not (self.config.balance_reference and e_pos):
            return qdd + _pinv_apply(Ja, ba - Ja @ qdd), ref
        zeros = np.zeros(J.shape[0])
        # the three right-hand sides through one factorization: qdd's correction, the reference's dq and dv
        rhs = np.column_stack([ba - Ja @ qdd, np.concatenate([zeros, *e_pos]), np.concatenate([zeros, *e_vel])])
        sol = _pinv_apply(Ja, rhs)
        return qdd + sol[:, 0], ref._replace(q_des=ref.q_des + sol[6:, 1], v_des=ref.v_des + sol[6:, 2])

    def _planned_drift(self, q: np.ndarray, ref: Reference, fd, JbtJb: np.ndarray) -> np.ndarray:
        """``Jdot_C(q, v_p) v_p`` (m, ) at the planned velocity consistent with the contacts:
        ``v_p = [v_b; qd_d]`` with ``v_b = argmin |J_b v_b + J_j qd_d|`` (so ``J_C v_p = 0`` where the
        contacts allow it; m/s^2)."""
        J = fd.J_c
        v_p = np.empty(self.model.nv)
        v_p[6:] = ref.v_des
        v_p[:6] = -np.linalg.solve(JbtJb, J[:, :6].T @ (J[:, 6:] @ ref.v_des))
        return self.model.contact_drift(q, v_p, self.contacts_for(ref.stance))

    def compute(self, q: np.ndarray, v: np.ndarray, ref: Reference, *, predict_forces: bool = True) -> ControlOutput:
        """eq 18 at one state. ``predict_forces=False``: a PD-only controller skips the inverse dynamics,
        which it needs only for ``contact_forces`` (then NaN); the torques are the same."""
        names = self.contacts_for(ref.stance)
        fd = self.model.frame_dynamics(q, v, names)
        qdd, ref = self._accelerations_and_reference(q, v, ref, fd)
        kp, kd = self.gains_for(ref.stance)
        if self.config.balance is not None and ref.base_xy is not None and self.config.reference_leak_s > 0:
            ref = self._integrated_reference(ref, qdd)
        tau_fb = kp * (ref.q_des - q[7:]) + kd * (ref.v_des - v[6:])
        if self.config.mode == "pd" and not predict_forces:
            tau_ff = np.zeros_like(tau_fb)
            forces = np.full(fd.J_c.shape[0], np.nan)
        elif self.config.mode == "pdff" and self.config.limits is not None:
            return self._within_limits(fd, names, qdd, tau_fb, ref)
        else:
            res = inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, self.config.weights)
            tau_ff = res.tau if self.config.mode == "pdff" else np.zeros_like(tau_fb)
            forces = res.contact_forces
        return ControlOutput(tau_ff + tau_fb, tau_ff, tau_fb, qdd, tuple(names), forces, ref)

    def _within_limits(self, fd, names: list[str], qdd: np.ndarray, tau_fb: np.ndarray,
                       ref: Reference) -> ControlOutput:
        """The feedforward within the limits (:func:`pipeline.bounded_inverse_dynamics`): ``tau_ff + tau_fb`` in
        ``+-effort`` and the eq-17 forces in the contact-force limits where possible."""
        lim = self.config.limits
        assert lim is not None
        force_limits = None if self.force_limits is None else self.force_limits(self.model, names)
        res = bounded_inverse_dynamics(fd.M, fd.h, fd.J_c, qdd, -lim.effort_Nm - tau_fb, lim.effort_Nm - tau_fb,
                                       self.config.weights, force_limits)
        return ControlOutput(res.tau + tau_fb, res.tau, tau_fb, qdd, tuple(names), res.contact_forces, ref,
                             res.status)

    def _integrated_reference(self, ref: Reference, qdd: np.ndarray) -> Reference:
        """The PD reference for eq 19-20: the planned joints moved by the task's acceleration changes
        (only with ``reference_leak_s > 0``; off by default, see :class:`ControllerConfig`).

        The balance task changes the joint accelerations of ``qdd_d`` away from the plan; a PD around
        the plan would fight that. The reference is therefore integrated from ``qdd_d`` (zero-order
        hold at the control period) and pulled back to the plan with time constant
        ``reference_leak_s``, so the feedforward and the feedback ask for the same motion.
        """
        dt = self.config.control_dt
        if self._q_ref is None or self._v_ref is None:
            self._q_ref, self._v_ref = ref.q_des.copy(), ref.v_des.copy()
            return ref
        beta = min(1.0, dt / self.config.reference_leak_s)
        v_ref = self._v_ref + dt * qdd[6:]
        q_ref = self._q_ref + dt * v_ref
        q_ref += beta * (ref.q_des - q_ref)
        v_ref += beta * (ref.v_des - v_ref)
        self._q_ref, self._v_ref = q_ref, v_ref
        return ref._replace(q_des=q_ref, v_des=v_ref)


_DAMP_6 = 1e-12 * np.eye(6)  # damping of the base acceleration's least squares
_DAMP_6.flags.writeable = False


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors by scalar math (the same products and differences; ~20x faster)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _pinv_apply(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^+ b`` (``b``: a vector or columns) with the rank that eq 15 takes (``np.linalg.lstsq``'s with ``rcond =
    DEFAULT_RANK_RTOL``): from the certified rank-revealing QR of ``A^T = B C`` (:func:`pipeline.dynamics.grouped.
    frame_basis`, one compiled call: ``A^+ = B (C^+)^T``; for ``A = J_C`` the same call eq 15 then reuses), else by
    ``lstsq`` (an SVD, ~3x the cost for the 24 x 22 two-feet point Jacobian)."""
    fb = frame_basis(A, DEFAULT_RANK_RTOL)
    if fb is not None:
        return fb.QT[: fb.k].T @ (fb.L.T @ b)
    return np.linalg.lstsq(A, b, rcond=DEFAULT_RANK_RTOL)[0]


def _foot_joints(spec: RobotSpec, model) -> dict[str, np.ndarray]:
    """Per foot, which joints ``(n,) bool`` carry it: the joints from the base to its contact points' link."""
    pm = model.model
    out = {}
    for foot, points in spec.feet.items():
        mask = np.zeros(model.n_joints, dtype=bool)
        for p in points:
            for j in pm.supports[pm.frames[pm.getFrameId(p)].parentJoint]:
                if j >= 2:  # (0: the universe, 1: the free flyer)
                    mask[model.joint_index(pm.names[j])] = True
        out[foot] = mask
    return out


def _base_rotation(q: np.ndarray) -> np.ndarray:
    """World-from-base rotation (3, 3) of a Pinocchio configuration (quaternion x, y, z, w in q[3:7])."""
    x, y, z, w = q[3:7].tolist()
    return pin.Quaternion(w, x, y, z).toRotationMatrix()
