"""The robot's TF tree as robot_state_publisher publishes it, from Pinocchio's model: what RViz and Foxglove draw a
URDF from.

robot_state_publisher puts the transform of every moving joint (parent link -> child link at the joint's
position) on ``/tf`` and every fixed joint on ``/tf_static``; a floating base adds ``world -> base link``.
:class:`TransformTree` gives the same, batched over frames:

- :meth:`TransformTree.moving` ``(F, 1 + k, 3)`` translations and ``(F, 1 + k, 4)`` quaternions ``x y z w``:
  ``world -> base link`` (``q[0:3]``, ``q[3:7]``) and then each of the ``k`` moving joints, Pinocchio order;
- :attr:`TransformTree.static`: each fixed joint of the URDF, plus the extra frames given (the feet's wrench frames,
  which are operational frames of the model and not URDF links).

A moving joint ``j`` between links ``p`` and ``c``: with Pinocchio's frame placement ``X_p`` (link ``p`` in its
parent joint's frame: not the identity behind a fixed joint) and joint placement ``L_j`` (joint ``j`` in its
parent joint's frame; link ``c`` is at joint ``j``'s frame), ``p -> c`` is ``X_p^-1 L_j M_j(theta)`` where ``M_j``
is the rotation by ``theta`` about the joint axis (revolute) or the translation ``theta * axis`` (prismatic): the
constants come from the model once, only ``M_j`` is evaluated per frame (numpy over frames and joints; a few
microseconds per frame).
Rotations compose as unit quaternions (``x y z w``, geometry_msgs' order, Pinocchio's ``coeffs()`` order).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from .model import RobotModel, _parser_messages

__all__ = ["StaticTransform", "TransformTree", "quat_multiply", "quat_rotate"]

WORLD_FRAME = "world"  # the parent of the base link (pipeline.io.schema.WORLD_FRAME names the same frame)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions ``(..., 4)`` in ``x y z w`` order (broadcast)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, axis=-1, keepdims=True)],
                          axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q) v`` for unit quaternions ``(..., 4)`` (``x y z w``) and vectors ``(..., 3)`` (broadcast)."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _se3(placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """(translation (3,), quaternion x y z w (4,)) of a Pinocchio placement."""
    quat = pin.Quaternion(placement.rotation).normalized()
    return np.array(placement.translation, dtype=float), np.array(quat.coeffs(), dtype=float)


@dataclass(frozen=True)
class StaticTransform:
    """A transform that never changes: ``parent -> child``, translation (m) and quaternion ``x y z w``."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


class TransformTree:
    """``/tf`` and ``/tf_static`` of a robot (see the module docstring). Build it with :meth:`from_model`.

    ``parents``/``children``: the frames of each transform of :meth:`moving`, the base first (``world``, base
    link); ``joint_names``: the moving joint of each later one; ``static``: the fixed transforms.
    """

    def __init__(self, parents: Sequence[str], children: Sequence[str], joint_names: Sequence[str],
                 q_index: np.ndarray, axis: np.ndarray, revolute: np.ndarray, a_t: np.ndarray, a_q: np.ndarray,
                 static: Sequence[StaticTransform], nq: int) -> None:
        self.parents = tuple(parents)
        self.children = tuple(children)
        self.joint_names = tuple(joint_names)
        self.static = tuple(static)
        self.nq = nq
        self.mass_kg = 0.0  # the robot's mass (URDF inertias): the length scale of its force arrows
        self._index = q_index  # (k,) column of q
        contiguous = len(q_index) and np.array_equal(q_index, np.arange(q_index[0], q_index[0] + len(q_index)))
        self._slice = slice(int(q_index[0]), int(q_index[0]) + len(q_index)) if contiguous else None
        self._revolute = revolute  # (k,) bool
        self._axis = axis  # (k, 3) unit axis in joint frame
        self._a_t, self._a_q = a_t, a_q  # (k, 3), (k, 4): parent link -> joint frame at theta = 0
        self._prismatic = bool(np.any(~revolute))
        self._half = np.where(revolute, 0.5, 0.0)  # theta -> half angle (0: a prismatic joint does not rotate)
        # q_A (x) [axis sin(h), cos(h)] = cos(h) q_A + sin(h) [wA axis + vA x axis, -vA . axis]
        va, wa = a_q[:, :3], a_q[:, 3]
        self._pd = np.concatenate([wa[:, None] * axis + np.cross(va, axis), -np.sum(va * axis, axis=1)[:, None]],
                                  axis=1)
        self._a_axis = quat_rotate(a_q, axis)  # prismatic: the axis in the parent link's frame

    @property
    def base_link(self) -> str:
        return self.children[0]

    @classmethod
    def from_urdf(cls, urdf_xml: str, extra_frames: Mapping[str, tuple[str, Sequence[float]]] = {},
                  world_frame: str = WORLD_FRAME) -> TransformTree:
        """The tree of a URDF (kinematics only: a log writer needs no inertias); see :meth:`from_model`."""
        with _parser_messages() as messages:
            try:
                pm = pin.buildModelFromXML(urdf_xml, pin.JointModelFreeFlyer())
            except (RuntimeError, ValueError) as err:
                first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                raise ModelError(f"URDF could not be parsed: {first}") from err
        errors = [m.removeprefix("Error:").strip() for m in messages if m.startswith("Error:")]
        if errors:
            raise ModelError(f"URDF could not be parsed: {errors[0]}")
        return cls.from_model(pm, extra_frames, world_frame)

    @classmethod
    def from_model(cls, model: RobotModel | pin.Model, extra_frames: Mapping[str, tuple[str, Sequence[float]]] = {},
                   world_frame: str = WORLD_FRAME) -> TransformTree:
        """The tree of ``model``'s URDF (a :class:`RobotModel` or its Pinocchio model); ``extra_frames``
        ``{frame: (link, offset_m)}`` become static children of their links (axes of the link)."""
        pm: pin.Model = model.model if isinstance(model, RobotModel) else model
        data = pm.createData()
        pin.forwardKinematics(pm, data, pin.neutral(pm))  # fills each joint's motion subspace S
        self_mass = float(sum(pm.inertias[i].mass for i in range(1, pm.njoints)))
        frames = pm.frames
        base = next(f for f in frames if f.type == pin.FrameType.BODY and f.parentJoint == 1
                    and frames[f.parentFrame].type == pin.FrameType.JOINT)
        parents, children, joints, index, axes, revolute = [world_frame], [base.name], [], [], [], []
        a_t, a_q = [], []
        static: list[StaticTransform] = []
        for f in frames:
            if f.type != pin.FrameType.BODY or f.name == base.name:
                continue
            via = frames[f.parentFrame]  # the JOINT or FIXED_JOINT frame of the URDF joint above this link
            parent = frames[via.parentFrame]
            if parent.type != pin.FrameType.BODY:
                raise ModelError(f"URDF joint {via.name!r}: its parent frame {parent.name!r} is not a link")
            if via.type == pin.FrameType.FIXED_JOINT:
                t, quat = _se3(parent.placement.inverse() * f.placement)
                static.append(StaticTransform(parent.name, f.name, tuple(t.tolist()), tuple(quat.tolist())))
                continue
            j = f.parentJoint
            S = np.array(data.joints[j].S, dtype=float).reshape(6)  # [linear; angular] in the joint frame
            rot = float(np.linalg.norm(S[3:])) > 0.0
            axis = S[3:] if rot else S[:3]
            if not f.placement.isIdentity():  # never from a URDF: a child link is its joint's frame
                raise ModelError(f"link {f.name!r} is not at the frame of its joint {pm.names[j]!r}")
            t, quat = _se3(parent.placement.inverse() * pm.jointPlacements[j])
            parents.append(parent.name)
            children.append(f.name)
            joints.append(pm.names[j])
            index.append(pm.joints[j].idx_q)
            axes.append(axis / np.linalg.norm(axis))
            revolute.append(rot)
            a_t.append(t)
            a_q.append(quat)
        links = {f.name for f in frames if f.type == pin.FrameType.BODY}
        for name, (link, offset) in extra_frames.items():
            if link not in links:
                raise ModelError(f"frame {name!r}: its link {link!r} is not a link of the URDF")
            if name in links:
                continue  # already a link of the tree
            off = tuple(float(x) for x in offset)
            static.append(StaticTransform(link, name, (off[0], off[1], off[2]), (0.0, 0.0, 0.0, 1.0)))

        def arr(rows: list[np.ndarray], width: int) -> np.ndarray:
            return np.array(rows, dtype=float).reshape(-1, width)

        tree = cls(parents, children, joints, np.array(index, dtype=int), arr(axes, 3), np.array(revolute, bool),
                   arr(a_t, 3), arr(a_q, 4), static, pm.nq)
        tree.mass_kg = self_mass
        return tree

    def moving(self, q: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """``(translation (F, 1 + k, 3), rotation (F, 1 + k, 4))`` of ``world -> base`` and each moving joint's
        ``parent -> child`` at ``q (F, nq)``; a single ``q (nq,)`` gives ``(1 + k, 3)``, ``(1 + k, 4)``. ``out``:
        arrays of those shapes to fill (the recorder reuses one pair per frame)."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.nq,) or q.ndim > 2:
            raise InputError(f"q has shape {q.shape}, expected (F, {self.nq}) or ({self.nq},)")
        k = len(self.joint_names)
        if out is None:
            out = (np.empty((*q.shape[:-1], 1 + k, 3)), np.empty((*q.shape[:-1], 1 + k, 4)))
        out_t, out_q = out
        theta = q[..., self._slice] if self._slice is not None else q[..., self._index]  # (..., k)
        half = theta * self._half
        s, c = np.sin(half)[..., None], np.cos(half)[..., None]
        rot = out_q[..., 1:, :]
        np.multiply(c, self._a_q, out=rot)
        rot += s * self._pd  # q_A (x) q_theta
        trans = out_t[..., 1:, :]
        trans[...] = self._a_t
        if self._prismatic:
            trans += np.where(self._half == 0.0, theta, 0.0)[..., None] * self._a_axis
        out_t[..., 0, :] = q[..., 0:3]
        out_q[..., 0, :] = q[..., 3:7]
        return out_t, out_q
