"""The ground-truth plant: a DART world at 1 kHz with the robot, gravity and a ground.

The ground is the paper's spring-damper at every contact point (:class:`~sims.plant.ground.PenaltyGround`,
on flat ground or terrain boxes, :mod:`sims.plant.terrain`) or DART's own rigid contact
(``GroundParams(model="rigid")``: a static ground box and the terrain's boxes, the feet's collision
boxes, DART's LCP solver, Bullet collision detection); with rigid contact the ground-truth force of
each DART contact is assigned to the nearest contact point of the spec.

DART facts this relies on (see :mod:`sims.plant.bridge`): sleeping is turned off (it freezes a robot at
rest); ``World.step`` clears joint and external forces, so both are set before every step.
"""

from __future__ import annotations

from collections.abc import Sequence

import dartpy as dart
import numpy as np

from pipeline import RobotModel, RobotSpec

from .bridge import DartPinocchioMap, load_skeleton
from .ground import GRAVITY, GroundParams, PenaltyGround
from .terrain import Terrain

__all__ = ["Plant", "lightest_point_mass_kg"]


def lightest_point_mass_kg(spec: RobotSpec, model: RobotModel) -> float:
    """The smallest effective mass (kg) of any contact point in the spec's nominal standing posture: the
    least eigenvalue of ``(J_p M^-1 J_p^T)^-1`` (3 x 3, the point's Cartesian inertia with the robot free,
    ``J_p`` its translational Jacobian). A ground damper ``c`` integrated explicitly with step ``dt`` is
    stable on every point for ``c < 2 m / dt`` (26 g for the quadruped's feet, sideways)."""
    q = model.neutral()
    q[2] = spec.nominal_base_height_m
    q[7:] = model.joint_vector(spec.nominal_q)
    Minv = np.linalg.inv(model.mass_matrix(q))
    masses = []
    for c in spec.contact_points:
        J = model.contact_jacobian(q, [c.name])
        masses.append(float(np.linalg.eigvalsh(np.linalg.inv(J @ Minv @ J.T)).min()))
    return min(masses)


class Plant:
    """DART world + robot + ground. State in and out in Pinocchio coordinates (via the bridge)."""

    def __init__(
        self,
        spec: RobotSpec,
        model: RobotModel,
        ground: GroundParams,
        *,
        sim_dt: float = 1e-3,
        terrain: Terrain | None = None,
        enforce_joint_limits: bool = True,
    ) -> None:
        self.spec = spec
        self.ground = ground
        self.terrain = terrain or Terrain()
        self.sim_dt = sim_dt
        self.world = dart.simulation.World()
        self.world.setGravity([0.0, 0.0, -GRAVITY])
        self.world.setTimeStep(sim_dt)
        opts = self.world.getDeactivationOptions()
        opts.mEnabled = False
        self.world.setDeactivationOptions(opts)
        self.skel = load_skeleton(spec.urdf_xml, spec.name)
        self.world.addSkeleton(self.skel)
        self.map = DartPinocchioMap(self.skel, model)
        if enforce_joint_limits:
            for j in model.joint_names:
                self.skel.getJoint(j).setLimitEnforcement(True)
        self.point_names = tuple(c.name for c in spec.contact_points)
        # contact points grouped by body: (body node, offsets (k, 3), indices into point_names)
        by_link: dict[str, list[int]] = {}
        for i, c in enumerate(spec.contact_points):
            by_link.setdefault(c.link, []).append(i)
        self._groups = [
            (self.skel.getBodyNode(link), np.array([spec.contact_points[i].offset_m for i in idx]), np.array(idx))
            for link, idx in by_link.items()
        ]
        # the same as lists, for the scalar math of every step: (body node, offsets, point indices)
        self._group_lists = [(bn, offsets.tolist(), idx.tolist()) for bn, offsets, idx in self._groups]
        P = len(self.point_names)
        self.point_mass_kg = lightest_point_mass_kg(spec, model)
        self._penalty = PenaltyGround(ground, self.terrain, P, max_wall_viscous_Ns_per_m=self.point_mass_kg / sim_dt)
        self.force = np.zeros((P, 3))  # last ground-truth force on the robot at each point, world, N
        self.position = np.zeros((P, 3))
        self.in_contact = np.zeros(P, dtype=bool)
        self._ext_base_force = np.zeros(3)
        self._pushing = False  # the base force is not zero
        self._base_body = self.skel.getRootBodyNode()
        self.steps = 0
        if ground.model == "rigid":
            self._add_rigid_ground()
        else:
            for i in range(self.skel.getNumBodyNodes()):
                self.skel.getBodyNode(i).setCollidable(False)

    # ------------------------------------------------------------------ setup
    def _add_rigid_ground(self) -> None:
        """DART's rigid contact: a 20 m x 20 m ground slab with its top at z = 0, the terrain's boxes."""
        self._add_static_box("ground", (20.0, 20.0, 0.1), (0.0, 0.0, -0.05))
        for b in self.terrain.boxes:
            self._add_static_box(f"box_{b.x:.3f}_{b.y:.3f}", (b.size_x, b.size_y, b.height), (b.x, b.y, b.height / 2))
        self.world.setCollisionDetector(dart.collision.BulletCollisionDetector())

    def _add_static_box(self, name: str, size_m: tuple[float, float, float],
                        centre_m: tuple[float, float, float]) -> None:
        """A welded box skeleton (visual, collision, the ground's friction) centred at ``centre_m``."""
        skel = dart.dynamics.Skeleton(name)
        _, body = skel.createWeldJointAndBodyNodePair()
        sn = body.createShapeNode(dart.dynamics.BoxShape(list(size_m)))
        sn.createVisualAspect()
        sn.createCollisionAspect()
        sn.createDynamicsAspect().setFrictionCoeff(self.ground.friction)
        tf = dart.math.Isometry3()
        tf.set_translation(list(centre_m))
        body.getParentJoint().setTransformFromParentBodyNode(tf)
        self.world.addSkeleton(skel)

    # ------------------------------------------------------------------ state
    @property
    def t_ns(self) -> int:
        return round(self.steps * self.sim_dt * 1e9)

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        self.map.set_dart_state(self.skel, q, v)
        self.steps = 0
        pos, _ = self._update_points()
        self._penalty.reset(pos)

    def finite(self) -> bool:
        """False once the simulation has diverged (NaN or Inf in DART's state)."""
        return bool(np.isfinite(self.skel.getPositions()).all() and np.isfinite(self.skel.getVelocities()).all())

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` in Pinocchio coordinates."""
        return self.map.to_pinocchio(self.skel)

    def finite_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`state`, or None when :meth:`finite` is False (then checked once, not again by the map)."""
        if not self.finite():
            return None
        return self.map.state_to_pinocchio(self.skel.getPositions(), self.skel.getVelocities())

    def set_joint_friction(self, coulomb_Nm: np.ndarray, viscous_Nms_per_rad: np.ndarray) -> None:
        """Joint friction (model joint order): DART's Coulomb friction (a joint friction constraint in its LCP:
        the joint sticks while the torque is below ``coulomb_Nm`` and slides against ``coulomb_Nm`` otherwise)
        and joint damping ``viscous_Nms_per_rad`` (DART's implicit damping force ``-b qd``)."""
        for name, c, b in zip(self.map.joint_names, coulomb_Nm, viscous_Nms_per_rad, strict=True):
            joint = self.skel.getJoint(name)
            joint.setCoulombFriction(0, float(c))
            joint.setDampingCoefficient(0, float(b))

    def set_base_force(self, force_world: np.ndarray | Sequence[float]) -> None:
        """An external force on the base (root body origin), world frame, held until changed (N)."""
        self._ext_base_force = np.asarray(force_world, dtype=float).copy()
        self._pushing = bool(np.any(self._ext_base_force))

    # ------------------------------------------------------------------ stepping
    def _update_points(self) -> tuple[list[list[float]], list[list[float]]]:
        """World positions and velocities of all contact points (lists: scalar math is faster here)."""
        P = len(self.point_names)
        pos: list[list[float]] = [[]] * P
        vel: list[list[float]] = [[]] * P
        for bn, offsets, idx in self._group_lists:
            T = bn.getWorldTransform().matrix().tolist()
            (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = T[0], T[1], T[2]
            wx, wy, wz = bn.getAngularVelocity().tolist()
            vx, vy, vz = bn.getLinearVelocity().tolist()
            for (ox, oy, oz), i in zip(offsets, idx, strict=True):
                rx = r00 * ox + r01 * oy + r02 * oz
                ry = r10 * ox + r11 * oy + r12 * oz
                rz = r20 * ox + r21 * oy + r22 * oz
                pos[i] = [rx + px, ry + py, rz + pz]
                # v_point = v_origin + w x r
                vel[i] = [vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx]
        self.position = np.array(pos)
        return pos, vel

    def _penalty_forces(self) -> None:
        """The penalty ground's force at every point (:class:`PenaltyGround`), applied as external forces."""
        force, in_contact = self._penalty.forces(*self._update_points())
        F = self.force = np.array(force, dtype=float).reshape(len(force), 3)
        self.in_contact = np.array(in_contact, dtype=bool)
        for (bn, offsets, _), (_, _, idx) in zip(self._groups, self._group_lists, strict=True):
            for o, i in zip(offsets, idx, strict=True):
                fx, fy, fz = force[i]
                if fz > 0.0 or fx or fy:
                    bn.addExtForce(F[i], o, False, True)

    def _rigid_forces(self) -> None:
        """Assign each DART contact's force to the nearest spec contact point of the touching body."""
        self._update_points()
        pos = self.position
        force = np.zeros_like(pos)
        result = self.world.getLastCollisionResult()
        for c in result.getContacts():
            for obj, sign in ((c.collisionObject1, 1.0), (c.collisionObject2, -1.0)):
                body = obj.getShapeFrame().getName()
                for bn, _, idx in self._groups:
                    if body.startswith(bn.getName()):
                        near = idx[np.argmin(np.linalg.norm(pos[idx] - np.asarray(c.point), axis=1))]
                        force[near] += sign * np.asarray(c.force)
        self.force = force
        self.in_contact = np.linalg.norm(force, axis=1) > 0

    def joint_forces(self, tau: np.ndarray) -> np.ndarray:
        """DART's generalized force vector of joint torques ``tau`` (model joint order, N m), for
        :meth:`step_forces` (a controller's torque is held over several steps: convert it once)."""
        return self.map.joint_torques_to_dart(tau)

    def step(self, tau: np.ndarray) -> None:
        """One simulation step with joint torques ``tau`` (model joint order, N m)."""
        self.step_forces(self.joint_forces(tau))

    def step_forces(self, forces_dart: np.ndarray) -> None:
        """One simulation step with DART generalized forces from :meth:`joint_forces`."""
        if self.ground.model == "penalty":
            self._penalty_forces()
        self.skel.setForces(forces_dart)
        if self._pushing:
            self._base_body.addExtForce(self._ext_base_force, np.zeros(3), False, True)
        self.world.step()
        self.steps += 1
        if self.ground.model == "rigid":
            self._rigid_forces()

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground-truth ``(force (P, 3), position (P, 3), in_contact (P,))`` of the last step."""
        return self.force.copy(), self.position.copy(), self.in_contact.copy()
