"""What the controller keeps within: joint torque limits, and limits on the eq-17 contact forces it asks for.

:class:`ControlLimits` is data (in the controller's config and the log's parameters): the joint effort limits
(the URDF's, model joint order) and the contact-force limits of :func:`contact_force_limits`: per flat foot its
resultant wrench in the contact wrench cone (unilateral normal force, the friction pyramid ``mu_fraction x mu /
sqrt 2`` inside the ground's Coulomb cone, the centre of pressure in the sole shrunk by ``sole_margin_m``), per
point foot the same unilateral and friction rows on its force. A flat foot modelled by sole-corner points has a
unique resultant wrench even though the per-point split of eq 17 is a minimum-norm choice: its limits act on that
resultant (the points' forces summed with their moments about the foot frame).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline import RobotModel, RobotProfile, point_cone_rows, wrench_cone_rows
from pipeline.errors import InputError

__all__ = ["ContactForceLimits", "ControlLimits", "FrameForceLimits", "shrink_polygon"]


@dataclass(frozen=True)
class ControlLimits:
    """Torque bounds ``effort_Nm (n,)`` (model joint order) and the contact-force limits' parameters: the ground's
    ``mu``, the fraction of the inscribed pyramid the controller uses, the sole margin (m) and the smallest normal
    force per foot (N). ``contact_limits=False``: torque bounds only."""

    effort_Nm: np.ndarray
    mu: float = 1.0
    mu_fraction: float = 1.0
    sole_margin_m: float = 0.01
    min_normal_N: float = 0.0
    contact_limits: bool = True

    def __post_init__(self) -> None:
        e = np.asarray(self.effort_Nm, dtype=float)
        if e.ndim != 1 or np.any(~(e > 0)):
            raise InputError("control limits: effort limits must be positive (inf: none)")
        object.__setattr__(self, "effort_Nm", e)
        if not (self.mu > 0 and 0 < self.mu_fraction <= 1 and self.sole_margin_m >= 0 and self.min_normal_N >= 0):
            raise InputError("control limits: mu > 0, 0 < mu_fraction <= 1, sole_margin_m >= 0, min_normal_N >= 0")

    @property
    def pyramid_mu(self) -> float:
        """The friction pyramid's coefficient: inside the Coulomb cone (``mu / sqrt 2``) times ``mu_fraction``."""
        return self.mu_fraction * self.mu / math.sqrt(2.0)

    def to_json(self, joint_names: Sequence[str]) -> dict[str, object]:
        return {"effort_limit_Nm": dict(zip(joint_names, self.effort_Nm.tolist(), strict=True)), "mu": self.mu,
                "mu_fraction": self.mu_fraction, "pyramid_mu": self.pyramid_mu, "sole_margin_m": self.sole_margin_m,
                "min_normal_N": self.min_normal_N, "contact_limits": self.contact_limits}


def shrink_polygon(poly: np.ndarray, margin_m: float) -> np.ndarray:
    """A convex counter-clockwise polygon ``(K, 2)`` with every edge moved ``margin_m`` inwards (a rectangle stays
    a rectangle); a polygon too small for the margin collapses to its centroid's neighbourhood, never inverts."""
    if margin_m <= 0 or len(poly) < 3:
        return poly
    c = poly.mean(axis=0)
    half = np.min(np.abs(poly - c), axis=0)
    m = min(margin_m, 0.45 * float(np.min(half)))  # (keep a positive area)
    out = []
    for i in range(len(poly)):
        p0, p1, p2 = poly[i - 1], poly[i], poly[(i + 1) % len(poly)]
        n0 = _inward(p0, p1)
        n1 = _inward(p1, p2)
        # the vertex moved along both inward normals: solve p = p1 + m n0 + t e0 = p1 + m n1 + u e1
        A = np.column_stack([p1 - p0, -(p2 - p1)])
        t = np.linalg.solve(A, m * (n1 - n0))
        out.append(p1 + m * n0 + t[0] * (p1 - p0))
    return np.array(out)


def _inward(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e = b - a
    return np.array([-e[1], e[0]]) / float(np.hypot(*e))  # left normal of a counter-clockwise edge


class ContactForceLimits:
    """``C lambda <= d`` on the eq-17 forces of a contact set (the order of ``J_C``'s rows) at the kinematics of the
    model's last :meth:`~pipeline.RobotModel.frame_dynamics` call (see the module docstring). What does not depend
    on the configuration (each foot's rows in its own frame, the sole shrunk by the margin, the columns of a
    contact set) is built once per contact set; a call costs one placement lookup and a few small products."""

    def __init__(self, profile: RobotProfile, limits: ControlLimits) -> None:
        self.profile, self.limits = profile, limits
        self._layouts: dict[tuple[str, ...], _Layout] = {}

    def _layout(self, model: RobotModel, names: tuple[str, ...]) -> _Layout:
        col, m = {}, 0
        for n in names:
            col[n] = m
            m += model.contacts[n].rows
        lim = self.limits
        query: list[str] = []
        feet: list[_FootRows] = []
        row = 0

        def at(name: str) -> int:
            query.append(name)
            return len(query) - 1

        for foot in self.profile.feet:
            pts = [p for p in foot.points if p in col]
            framed = foot.frame is not None and foot.frame in col
            if not pts and not framed:
                continue
            if foot.has_sole and foot.frame is not None:
                Cl, d = wrench_cone_rows(np.eye(3), shrink_polygon(foot.sole_polygon_m, lim.sole_margin_m),
                                         lim.pyramid_mu, lim.min_normal_N)
                cols = (np.array([col[p] for p in pts], dtype=int)[:, None] + np.arange(3)).ravel()
                feet.append(_FootRows(row, Cl, d, at(foot.frame), [at(p) for p in pts], cols,
                                      col[foot.frame] if framed else None, [col[p] for p in pts]))
                row += len(d)
            else:  # a point foot (or one without a sole): each point's force in its friction pyramid
                Cp, d = point_cone_rows(lim.pyramid_mu, lim.min_normal_N)
                for p in pts:
                    feet.append(_FootRows(row, Cp, d, None, [], col[p] + np.arange(3), None, [col[p]]))
                    row += len(d)
        d_all = np.concatenate([f.d for f in feet]) if feet else np.zeros(0)
        # the rows on the stacked per-foot wrenches (a flat foot's local [f; m], a point's world force): block-diagonal
        widths = [6 if f.frame is not None else 3 for f in feet]
        blocks = np.zeros((row, sum(widths)))
        at_w = 0
        for f, w in zip(feet, widths, strict=True):
            blocks[f.row:f.row + len(f.d), at_w:at_w + w] = f.C_local
            at_w += w
        return _Layout(m, row, tuple(query), feet, d_all, blocks)

    def __call__(self, model: RobotModel, names: Sequence[str]) -> FrameForceLimits:
        key = tuple(names)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = self._layout(model, key)
        R_all, p_all = model.contact_placements(lay.query) if lay.query else (np.zeros((0, 3, 3)), np.zeros((0, 3)))
        return FrameForceLimits(lay, R_all, p_all)


class FrameForceLimits:
    """One frame's ``C lambda <= d`` (the interface of :class:`pipeline.ForceLimits`): :meth:`violation` from each
    foot's resultant wrench, without building ``C``; ``C`` is built on first use, which only the bounded inverse
    dynamics' QPs make (eq 15 within the limits, most frames, needs only the violation: for the biped, building the
    limits went from 127 to 32 us a frame, and the check costs ~30)."""

    def __init__(self, layout: _Layout, R_all: np.ndarray, p_all: np.ndarray) -> None:
        self._lay, self._R, self._p = layout, R_all, p_all
        self.d = layout.d
        self.n_forces = layout.m

    def violation(self, forces: np.ndarray) -> float:
        """``max(C lambda - d)`` (<= 0: within the limits; 0 without rows; NaN if a force is not finite)."""
        m = self.margins(forces)
        return float(m.max()) if m.size else 0.0

    def margins(self, forces: np.ndarray) -> np.ndarray:
        """``C lambda - d`` (p,) without building ``C``: the rows of each flat foot in its own frame on its resultant
        wrench ``[R^T sum f; R^T sum (m + (p - o) x f)]`` (the sums ``C``'s columns hold), those of a point foot on
        its world force, as one block-diagonal product. All NaN if a force is not finite (also one in a column
        without rows: such a frame is never "within the limits"). The sums run in scalar arithmetic, as in
        :class:`pipeline.robot.wrench.FootWrenches`: a few points a foot, where numpy's cost per call dominates
        (measured for the biped: ~7 us, against ~100 us to build ``C``)."""
        lay = self._lay
        lam = np.asarray(forces, dtype=float).reshape(-1).tolist()
        if len(lam) != lay.m:
            raise InputError(f"force limits act on {lay.m} forces, got {len(lam)}")
        if not lay.feet:
            return np.zeros(0)
        if not math.isfinite(sum(lam)):
            return np.full(lay.rows, math.nan)
        p = self._p.tolist()
        R = self._R.tolist()
        w: list[float] = []
        for f in lay.feet:
            if f.frame is None:  # a point foot: its world force
                c = f.point_cols[0]
                w += lam[c:c + 3]
                continue
            ox, oy, oz = p[f.frame]
            fx = fy = fz = mx = my = mz = 0.0
            if f.frame_col is not None:
                fx, fy, fz, mx, my, mz = lam[f.frame_col:f.frame_col + 6]
            for k, c in zip(f.points, f.point_cols, strict=True):
                px, py, pz = p[k]
                rx, ry, rz = px - ox, py - oy, pz - oz
                gx, gy, gz = lam[c:c + 3]
                fx += gx
                fy += gy
                fz += gz
                mx += ry * gz - rz * gy
                my += rz * gx - rx * gz
                mz += rx * gy - ry * gx
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R[f.frame]
            w += [r00 * fx + r10 * fy + r20 * fz, r01 * fx + r11 * fy + r21 * fz, r02 * fx + r12 * fy + r22 * fz,
                  r00 * mx + r10 * my + r20 * mz, r01 * mx + r11 * my + r21 * mz, r02 * mx + r12 * my + r22 * mz]
        return lay.blocks @ np.array(w) - lay.d

    @functools.cached_property
    def C(self) -> np.ndarray:
        """``C (p, m)`` at the frame's placements: per foot its rows in world axes on the points' forces (a point
        force ``f`` at ``p`` adds the moment ``(p - o) x f``) and on a 6-D contact's own wrench."""
        lay = self._lay
        C = np.zeros((lay.rows, lay.m))
        for f in lay.feet:
            rows = slice(f.row, f.row + len(f.d))
            if f.frame is None:  # point rows in world axes
                C[rows, f.cols] = f.C_local
                continue
            R, o = self._R[f.frame], self._p[f.frame]
            CR, CM = f.C_local[:, :3] @ R.T, f.C_local[:, 3:] @ R.T  # rows on the world force, moment
            if f.frame_col is not None:
                C[rows, f.frame_col:f.frame_col + 3] = CR
                C[rows, f.frame_col + 3:f.frame_col + 6] = CM
            if f.points:
                r = self._p[f.points] - o  # (N, 3): a point force f adds the moment r x f = [r]x f
                rx = np.zeros((len(r), 3, 3))
                rx[:, 0, 1], rx[:, 0, 2], rx[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
                rx[:, 1, 0], rx[:, 2, 0], rx[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
                blocks = CR[None] + CM[None] @ rx  # (N, p, 3)
                C[rows, f.cols] = blocks.transpose(1, 0, 2).reshape(len(f.d), -1)
        return C


class _FootRows(NamedTuple):
    """One foot's (or point's) rows of a contact set's limits: first row, rows in its own frame (on the local
    wrench, or on a point's world force), ``d``, its frame's and points' indices into the layout's placement
    query, the points' columns (3 each, flattened), the frame's own first column (a 6-D contact) or None, and each
    point's first column."""

    row: int
    C_local: np.ndarray
    d: np.ndarray
    frame: int | None
    points: list[int]
    cols: np.ndarray
    frame_col: int | None
    point_cols: list[int]


class _Layout(NamedTuple):
    m: int
    rows: int
    query: tuple[str, ...]
    feet: list[_FootRows]
    d: np.ndarray
    blocks: np.ndarray  # (rows, sum of 6 per flat foot and 3 per point): each foot's C_local on the diagonal
