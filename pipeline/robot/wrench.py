"""Per-foot wrenches in each foot's own frame: what a ``geometry_msgs/WrenchStamped`` of a foot holds.

Each foot of a robot spec has a *wrench frame* (:func:`wrench_frames`): its 6-D contact frame ``<foot>_frame`` when
the spec has one (on the sole, z along its normal), else its single contact point (a point foot), else the link
its points are on. The wrench of a foot is the resultant of the forces on it, expressed in that frame::

    f = R^T sum_i f_i                         # force (N), foot axes
    m = R^T sum_i (m_i + (p_i - o) x f_i)     # moment (N m) about the frame origin o, foot axes

with ``R``, ``o`` the frame's world rotation and origin at the frame's ``q`` (Pinocchio forward kinematics),
``f_i`` the world-frame forces at the points ``p_i`` (a contact point: its 3 rows of ``lambda``, or a ground-truth
point force; a 6-D contact frame: its 6 rows ``[f; m]``, ``m`` the moment at its origin, world axes).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from .model import Contact, RobotModel
from .spec import FRAME_SUFFIX, RobotSpec

__all__ = ["FootWrenches", "wrench_frames"]


def wrench_frames(spec: RobotSpec) -> dict[str, Contact]:
    """The wrench frame of each foot (see the module docstring), foot order of the spec."""
    contacts = {c.name: c for c in spec.contact_points}
    out: dict[str, Contact] = {}
    for foot, points in spec.feet.items():
        if foot in spec.foot_frames:
            c = spec.foot_frames[foot]
            out[foot] = Contact(foot + FRAME_SUFFIX, c.link, c.offset_m, "frame")
        elif len(points) == 1:
            out[foot] = contacts[points[0]]
        else:
            links = sorted({contacts[p].link for p in points})
            if len(links) != 1:
                raise ModelError(f"foot {foot!r}: its points are on links {links} and it has no foot frame; a "
                                 "wrench needs one frame (add foot_frames to the robot spec)")
            out[foot] = Contact(links[0], links[0], (0.0, 0.0, 0.0), "frame")
    return out


class _Plan:
    """How a contact set maps onto the feet: the foot of each contact (-1: none), its frame id, its first row in
    ``lambda`` and whether it is a 6-D frame (rows ``[f; m]``)."""

    def __init__(self, feet: list[int], fids: list[int], rows: list[int], six: list[bool]) -> None:
        self.feet, self.fids, self.rows, self.six = feet, fids, rows, six


class FootWrenches:
    """Foot wrenches of one robot (``(n_feet, 6)``: force N, moment N m, each foot's frame) from world forces.

    Owns a Pinocchio ``Data`` (not thread-safe); frame poses by one ``framesForwardKinematics`` per ``q`` (kept for
    the next call with the same ``q``: the truth and the prediction of one control frame share it). The sums run in
    scalar arithmetic: a few points per frame, where numpy's cost per call would dominate.
    """

    def __init__(self, spec: RobotSpec, model: RobotModel | None = None) -> None:
        self.model = spec.model() if model is None else model
        self.frames = wrench_frames(spec)
        self.feet = tuple(self.frames)
        pm = self.model.model
        self._pm, self._data = pm, pm.createData()
        self._frame_ids = [self._frame_id(c) for c in self.frames.values()]
        self._foot_of = {p: i for i, pts in enumerate(spec.feet.values()) for p in pts}
        for i, foot in enumerate(self.feet):
            self._foot_of[foot + FRAME_SUFFIX] = i
        self._plans: dict[tuple[str, ...], _Plan] = {}
        self._point_feet: dict[tuple[str, ...], list[int]] = {}
        self._q: np.ndarray | None = None
        self._q_given: object = None
        self._pose: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3, 3)), np.zeros((0, 3)))

    def _frame_id(self, c: Contact) -> int:
        pm = self.model.model
        if pm.existFrame(c.name):
            return int(pm.getFrameId(c.name))
        raise ModelError(f"wrench frame {c.name!r} is not a frame of the model")

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation ``(n_feet, 3, 3)`` and origin ``(n_feet, 3)`` of each wrench frame at ``q (nq,)``."""
        if q is not self._q_given and (self._q is None or not np.array_equal(q, self._q)):
            pin.framesForwardKinematics(self._pm, self._data, np.asarray(q, dtype=float))
            oMf = self._data.oMf
            self._pose = (np.array([oMf[i].rotation for i in self._frame_ids]),
                          np.array([oMf[i].translation for i in self._frame_ids]))
            self._q = np.array(q, dtype=float)
        self._q_given = q  # the same array again (the truth after the prediction of a frame): no comparison
        return self._pose

    @staticmethod
    def _express(R: np.ndarray, world: list[list[float]]) -> np.ndarray:
        """``(n_feet, 6)``: the world ``[f, m]`` of each foot (rows of ``world``) in its frame, ``[R^T f, R^T m]``."""
        return (np.array(world).reshape(-1, 2, 3) @ R).reshape(-1, 6)  # row vectors: (R^T f)^T = f^T R

    def _accumulate(self, feet: list[int], forces: list[list[float]], points: list[list[float]],
                    origins: list[list[float]], moments: list[list[float]] | None = None) -> list[list[float]]:
        """Per foot ``[sum f, sum (m + (p - o) x f)]``, world axes."""
        acc = [[0.0] * 6 for _ in self.feet]
        for i, k in enumerate(feet):
            if k < 0:
                continue
            fx, fy, fz = forces[i]
            px, py, pz = points[i]
            ox, oy, oz = origins[k]
            rx, ry, rz = px - ox, py - oy, pz - oz
            a = acc[k]
            a[0] += fx
            a[1] += fy
            a[2] += fz
            a[3] += ry * fz - rz * fy
            a[4] += rz * fx - rx * fz
            a[5] += rx * fy - ry * fx
            if moments is not None:
                mx, my, mz = moments[i]
                a[3] += mx
                a[4] += my
                a[5] += mz
        return acc

    def from_points(self, q: np.ndarray, point_names: Sequence[str], force_N: np.ndarray,
                    position_m: np.ndarray) -> np.ndarray:
        """``(n_feet, 6)`` from world forces ``force_N (P, 3)`` at world points ``position_m (P, 3)`` (ground truth:
        the points ``point_names``; points of no foot are ignored)."""
        key = tuple(point_names)
        feet = self._point_feet.get(key)
        if feet is None:
            feet = self._point_feet[key] = [self._foot_of.get(p, -1) for p in key]
        R, o = self.poses(q)
        world = self._accumulate(feet, np.asarray(force_N).tolist(), np.asarray(position_m).tolist(), o.tolist())
        return self._express(R, world)

    def _contact_plan(self, names: tuple[str, ...]) -> _Plan:
        plan = self._plans.get(names)
        if plan is None:
            unknown = [n for n in names if n not in self.model.contacts]
            if unknown:
                raise InputError(f"contacts {unknown} are not contacts of the model")
            rows, six, row = [], [], 0
            for n in names:
                rows.append(row)
                six.append(self.model.contacts[n].rows == 6)
                row += 6 if six[-1] else 3
            feet = [self._foot_of.get(n, -1) for n in names]
            fids = [int(self._pm.getFrameId(n)) for n in names]
            plan = self._plans[names] = _Plan(feet, fids, rows, six)
        return plan

    def from_contacts(self, q: np.ndarray, names: Sequence[str], lam: np.ndarray) -> np.ndarray:
        """``(n_feet, 6)`` from contact forces ``lam (m,)`` of the contacts ``names`` (eq 17's ``lambda``: 3 world
        force rows per point, 6 rows ``[f; m]`` per 6-D frame, world axes)."""
        plan = self._contact_plan(tuple(names))
        R, o = self.poses(q)
        values = np.asarray(lam, dtype=float).tolist()
        forces = [values[r : r + 3] for r in plan.rows]
        moments = [values[r + 3 : r + 6] if six else [0.0, 0.0, 0.0] for r, six in zip(plan.rows, plan.six,
                                                                                       strict=True)]
        oMf = self._data.oMf
        points = [oMf[fid].translation.tolist() for fid in plan.fids]
        return self._express(R, self._accumulate(plan.feet, forces, points, o.tolist(), moments))

    def world_forces(self, names: Sequence[str], lam: np.ndarray) -> np.ndarray:
        """``(n_feet, 3)``: the resultant world force on each foot of the contact forces ``lam`` of ``names``."""
        plan = self._contact_plan(tuple(names))
        lam = np.asarray(lam, dtype=float)
        out = np.zeros((len(self.feet), 3))
        for foot, row in zip(plan.feet, plan.rows, strict=True):
            if foot >= 0:
                out[foot] += lam[row : row + 3]
        return out

    def rotations(self, q: np.ndarray) -> np.ndarray:
        """``(F, n_feet, 3, 3)``: each wrench frame's world rotation at ``q (F, nq)``."""
        q = np.asarray(q, dtype=float)
        return np.stack([self.poses(q[k])[0] for k in range(len(q))]) if len(q) else np.zeros((0, len(self.feet), 3, 3))

    def forces_in_frames(self, q: np.ndarray, f_world: np.ndarray, rotations: np.ndarray | None = None) -> np.ndarray:
        """``(F, n_feet, 3)``: world forces per foot ``f_world (F, n_feet, 3)`` in each foot's frame at
        ``q (F, nq)`` (``rotations``: :meth:`rotations` of ``q``, computed once for several sources)."""
        R = self.rotations(q) if rotations is None else rotations
        return (np.asarray(f_world, dtype=float)[:, :, None, :] @ R)[:, :, 0, :]  # row vectors: f^T R = (R^T f)^T
