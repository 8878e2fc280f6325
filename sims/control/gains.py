"""PD gains from the robot's inertia (any robot spec), and the eq 19-20 balance gains.

:meth:`Gains.design` gives per-joint ``kp = omega^2 I_load`` and ``kd = 2 zeta omega I_load`` with the
joint's loaded inertia, capped by the zero-order-hold stability limit of the unloaded inertia;
:class:`BalanceGains` are the base x-y task's (eq 19) and the optional base orientation rows'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline import RobotModel, RobotSpec
from pipeline.errors import InputError

__all__ = ["BalanceGains", "Gains"]

_LOCKED = 1e-9  # constrained / free inverse inertia below this: the stance locks the joint (rounding level: 1e-16)


@dataclass(frozen=True)
class Gains:
    """Per-joint PD gains ``kp`` (N m/rad) and ``kd`` (N m s/rad), in the model's joint order; ``kp_swing``,
    ``kd_swing``: those of a joint whose foot is in the air (default: the same), see :meth:`design`."""

    kp: np.ndarray
    kd: np.ndarray
    kp_swing: np.ndarray | None = None
    kd_swing: np.ndarray | None = None

    def __post_init__(self) -> None:
        kp, kd = np.asarray(self.kp, float), np.asarray(self.kd, float)
        kps = kp if self.kp_swing is None else np.asarray(self.kp_swing, float)
        kds = kd if self.kd_swing is None else np.asarray(self.kd_swing, float)
        if not (kp.shape == kd.shape == kps.shape == kds.shape) or kp.ndim != 1 or any(
                np.any(g < 0) for g in (kp, kd, kps, kds)):
            raise InputError("gains must be non-negative vectors of the same length")
        for name, val in (("kp", kp), ("kd", kd), ("kp_swing", kps), ("kd_swing", kds)):
            object.__setattr__(self, name, val)

    @property
    def scheduled(self) -> bool:
        """True when a joint's gains depend on whether its foot is in stance."""
        assert self.kp_swing is not None and self.kd_swing is not None
        return not (np.array_equal(self.kp, self.kp_swing) and np.array_equal(self.kd, self.kd_swing))

    def select(self, swinging: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(kp, kd)`` with the swing gains where ``swinging (n,)`` is True."""
        assert self.kp_swing is not None and self.kd_swing is not None
        return np.where(swinging, self.kp_swing, self.kp), np.where(swinging, self.kd_swing, self.kd)

    @classmethod
    def design(
        cls,
        spec: RobotSpec,
        model: RobotModel,
        q: np.ndarray,
        omega_rad_s: float,
        zeta: float = 1.0,
        control_dt: float = 0.002,
        kp_cap: float = 0.25,
        kd_cap: float = 0.5,
        actuator_lag_s: float = 0.0,
        lag_capped_stance: bool = False,
    ) -> Gains:
        """Per-joint gains from the robot's inertia: ``kp = omega^2 I_load``, ``kd = 2 zeta omega I_load``.

        Two inertias per joint, both ``1 / (constrained inverse inertia)_jj`` (the joint's own
        inertia with every other joint free):

        - ``I_load``: standing on all feet (6-D frames where the spec has them): what the joint
          moves while it tracks under load;
        - ``I_free``: the robot in the air: an unloaded (swing) foot's tiny inertia, the case that
          limits stability of a zero-order hold at ``control_dt``: measured here, a diagonal PD goes
          unstable at ``kd dt / I_free`` of order 1 (the 500 Hz hip oscillates at the Nyquist rate).

        The gains are capped at ``kp <= kp_cap I_free / T^2`` and ``kd <= kd_cap I_free / T`` with the loop's
        delay ``T``: the zero-order hold's ``dt`` for ``kp``, ``kd`` (as measured above), and for the swing gains
        ``kp_swing``, ``kd_swing`` also what the actuators add (``T = dt + actuator_lag_s``: a realism profile's
        transport delay and first-order time constant ``1 / (2 pi f)``, :meth:`loop_lag_s`). A slower actuator
        cannot hold an unloaded foot at the same gains (measured: the quadruped's stiff PD with 2 ms delay and a
        100 Hz lag oscillates between its torque limits), while a stance leg's joints move the body, an inertia
        ``I_load`` tens to hundreds of times ``I_free`` (:meth:`inertias`; biped ankles 160-240x, quadruped legs
        40-400x), at which the
        zero-order-hold caps are far from any limit. Ideal actuators (``actuator_lag_s = 0``): one set of gains.

        ``lag_capped_stance``: the stance gains capped at ``T = dt + actuator_lag_s`` too (a robot whose loaded legs
        still ring with the lag: the quadruped's, measured in :mod:`sims.scenarios.quadruped`).
        """
        i_free, i_load = cls.inertias(spec, model, q)

        def capped(T: float) -> tuple[np.ndarray, np.ndarray]:
            return (np.minimum(omega_rad_s**2 * i_load, kp_cap * i_free / T**2),
                    np.minimum(2.0 * zeta * omega_rad_s * i_load, kd_cap * i_free / T))

        kp, kd = capped(control_dt)
        kp_swing, kd_swing = capped(control_dt + actuator_lag_s) if actuator_lag_s > 0 else (kp, kd)
        if lag_capped_stance:
            kp, kd = kp_swing, kd_swing
        return cls(kp=kp, kd=kd, kp_swing=kp_swing, kd_swing=kd_swing)

    @staticmethod
    def inertias(spec: RobotSpec, model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(I_free (n,), I_load (n,))`` of :meth:`design` (kg m^2; ``inf`` where the stance locks the joint)."""
        M = model.mass_matrix(q)
        Minv = np.linalg.inv(M)
        i_free = 1.0 / np.diag(Minv)[6:]
        mode = "6d" if spec.foot_frames else "point"
        J = model.contact_jacobian(q, spec.stance_contacts(list(spec.feet), mode))
        A = Minv - Minv @ J.T @ np.linalg.pinv(J @ Minv @ J.T) @ J @ Minv
        dA, dM = np.diag(A)[6:], np.diag(Minv)[6:]
        # a joint the stance locks (the quadruped's point feet) has a loaded inertia without bound: rounding then
        # leaves a diagonal of either sign near 0, where only the caps apply
        return i_free, np.where(dA > _LOCKED * dM, 1.0 / np.where(dA > _LOCKED * dM, dA, 1.0), np.inf)

    @staticmethod
    def loop_lag_s(delay_s: float, bandwidth_hz: float) -> float:
        """What an actuator adds to the loop's delay: its transport delay plus its first-order time constant
        ``1 / (2 pi f)`` (0 for an infinite bandwidth)."""
        return delay_s + (1.0 / (2.0 * np.pi * bandwidth_hz) if bandwidth_hz > 0 else 0.0)

    def scaled(self, factor: float) -> Gains:
        assert self.kp_swing is not None and self.kd_swing is not None
        return Gains(self.kp * factor, self.kd * np.sqrt(factor), self.kp_swing * factor,
                     self.kd_swing * np.sqrt(factor))

    def to_json(self, joint_names: tuple[str, ...]) -> dict[str, dict[str, float]]:
        out = {
            "kp_Nm_per_rad": dict(zip(joint_names, self.kp.tolist(), strict=True)),
            "kd_Nms_per_rad": dict(zip(joint_names, self.kd.tolist(), strict=True)),
        }
        if self.scheduled:
            assert self.kp_swing is not None and self.kd_swing is not None
            out["kp_swing_Nm_per_rad"] = dict(zip(joint_names, self.kp_swing.tolist(), strict=True))
            out["kd_swing_Nms_per_rad"] = dict(zip(joint_names, self.kd_swing.tolist(), strict=True))
        return out


@dataclass(frozen=True)
class BalanceGains:
    """eq 19: base x-y task gains (1/s^2, 1/s) and base orientation gains (1/s^2, 1/s; 0 = off).

    With ``orientation_kp`` or ``orientation_kd`` set, the base's angular acceleration (base frame)
    ``wdot = orientation_kp log(R^T) - orientation_kd omega`` joins the x-y rows on top of ``J_C``: the
    pelvis is held upright (the plan's orientation) instead of being left to the posture null space.
    """

    kp: float = 100.0
    kd: float = 20.0
    orientation_kp: float = 0.0
    orientation_kd: float = 0.0

    def to_json(self) -> dict[str, float]:
        return {"kp": self.kp, "kd": self.kd, "orientation_kp": self.orientation_kp,
                "orientation_kd": self.orientation_kd}
