"""The ground contact models: their parameters, and the paper's spring-damper (penalty) ground.

- ``penalty`` (default, the paper's): a spring-damper at every contact point of the spec (the 4 sole
  corners of each biped foot, the quadruped's point feet) with Coulomb friction. The normal force is
  ``f_n = max(0, k d - b d_dot)`` for penetration ``d`` below the terrain height; tangentially a
  stiction spring-damper anchored where the point touched down, ``f_t = -k_t (p - anchor) - b_t v_t``,
  limited to ``mu f_n`` (the anchor slides when the limit is reached). :class:`PenaltyGround` computes
  the forces; the plant applies them to DART as external forces at the points (the feet collide with
  nothing, so no collision detection runs).
- ``rigid``: DART's own contact (a static ground box, the feet's collision boxes, its LCP solver), set
  up by :class:`sims.plant.Plant`.

Terrain (penalty ground): a box is a solid block, not a height map: a point that enters a box's
footprint *below its top* came through a side face and meets a wall (a horizontal spring-damper
normal to the face it crossed, with regularised Coulomb friction along the wall), not the top:
counting its depth below the top would fire a spring force of ``k`` times up to 4 cm at once (about
4 m g for the quadruped). Only a point that was above the top while inside the footprint gets the
top's normal force. See :meth:`PenaltyGround.terrain_contact`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.errors import InputError

from .terrain import Terrain

__all__ = ["GRAVITY", "GroundParams", "PenaltyGround"]

GRAVITY = 9.81  # m/s^2

Force3 = tuple[float, float, float]


@dataclass(frozen=True)
class GroundParams:
    """Ground contact model. Stiffness and damping are per contact point."""

    model: str = "penalty"  # "penalty" | "rigid"
    stiffness_N_per_m: float = 3.0e4
    damping_Ns_per_m: float = 300.0
    tangential_stiffness_N_per_m: float = 3.0e4
    tangential_damping_Ns_per_m: float = 300.0
    friction: float = 1.0

    def __post_init__(self) -> None:
        if self.model not in ("penalty", "rigid"):
            raise InputError(f"ground model must be 'penalty' or 'rigid', got {self.model!r}")
        for name in ("stiffness_N_per_m", "damping_Ns_per_m", "tangential_stiffness_N_per_m",
                     "tangential_damping_Ns_per_m", "friction"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise InputError(f"ground {name} must be finite and >= 0, got {val!r}")

    @classmethod
    def for_robot(cls, mass_kg: float, n_points: int, sink_m: float = 0.002, zeta: float = 0.5,
                  friction: float = 1.0, model: str = "penalty") -> GroundParams:
        """Stiffness so the robot standing on all its points sinks ``sink_m``; damping for ``zeta``.

        ``zeta`` is the damping ratio of the whole robot bouncing on all its points.
        """
        k = mass_kg * GRAVITY / (n_points * sink_m)
        b = 2 * zeta * math.sqrt(k * n_points * mass_kg) / n_points
        return cls(model, k, b, k, b, friction)


class PenaltyGround:
    """Spring-damper normal force and stiction/Coulomb tangential force at ``n_points`` contact points.

    State per point: the stiction anchor (x, y) where it touched down (NaN when not touching), and the
    boxes whose footprint it is in (on the top, or behind the side face it came through).
    """

    WALL_V_REG_MPS = 0.01  # box side walls: Coulomb friction is viscous below this sliding speed

    def __init__(self, params: GroundParams, terrain: Terrain, n_points: int,
                 max_wall_viscous_Ns_per_m: float = math.inf) -> None:
        """``max_wall_viscous_Ns_per_m``: the cap ``c_max`` of the wall friction's viscous slope (N s/m).

        The plant integrates the ground's forces explicitly (computed from the state before each step),
        and a damper ``c`` on a point of effective mass ``m`` is stable only for ``c dt / m < 2``; the
        regularised wall friction's slope ``mu f_n / V_REG`` is 100x that for a 26 g quadruped foot at
        0.5 ms (measured: a period-2 oscillation, the wall force alternating +-60 N every step). The plant
        sets the cap to ``m_min / dt`` (:func:`sims.plant.plant.lightest_point_mass_kg`).
        """
        self.params = params
        self.terrain = terrain
        self.max_wall_viscous = max_wall_viscous_Ns_per_m
        self._anchor = [[math.nan, math.nan] for _ in range(n_points)]  # stiction anchors (x, y), NaN = none
        # per point, the boxes whose footprint it is in: True = on the top (it was above the top while
        # inside the footprint), else the side face it came through: (normal x, normal y, face offset)
        self._box_state: list[dict[int, bool | tuple[float, float, float]]] = [{} for _ in range(n_points)]

    def reset(self, positions: list[list[float]]) -> None:
        """Forget every anchor; a point that starts inside a box's footprint stands on its top."""
        for a in self._anchor:
            a[0] = a[1] = math.nan
        self._box_state = [dict.fromkeys(self.terrain.boxes_at(p[0], p[1]), True) for p in positions]

    def forces(self, positions: list[list[float]], velocities: list[list[float]]) -> tuple[list[Force3], list[bool]]:
        """World force on the robot (N) and contact flag at every point, from world positions (m) and
        velocities (m/s) of the points; updates the anchors and box states.

        Scalar Python per point on lists (the anchors too): for 4-8 points it is several times faster
        than numpy's small-array calls or element access (measured ~25 vs ~110 us per step for the
        biped). The arithmetic is the same as a numpy formulation's, operation by operation.
        """
        g = self.params
        k, b = g.stiffness_N_per_m, g.damping_Ns_per_m
        kt, bt, mu = g.tangential_stiffness_N_per_m, g.tangential_damping_Ns_per_m, g.friction
        rough = bool(self.terrain.boxes)
        anchor = self._anchor  # per point [x, y], NaN when not anchored
        nan = math.nan
        zero = (0.0, 0.0, 0.0)
        force: list[Force3] = [zero] * len(positions)
        in_contact = [False] * len(positions)
        for i, ((x, y, z), (vx, vy, vz)) in enumerate(zip(positions, velocities, strict=True)):
            top = 0.0
            base = zero
            if rough:
                top, wall = self.terrain_contact(i, x, y, z, vx, vy, vz, k, b, mu)
                if wall is not None:
                    force[i] = base = wall
                    in_contact[i] = True
            depth = top - z
            a = anchor[i]
            if depth <= 0.0:
                a[0] = a[1] = nan
                continue
            in_contact[i] = True
            fn = k * depth - b * vz
            if math.isnan(a[0]) or fn <= 0.0:
                # touch-down (or below the surface but moving up fast, no force): anchor here
                a[0], a[1] = x, y
            if fn <= 0.0:
                continue
            ax, ay = a
            fx = -kt * (x - ax) - bt * vx
            fy = -kt * (y - ay) - bt * vy
            limit = mu * fn
            norm = math.hypot(fx, fy)
            if norm > limit:
                fx, fy = fx * limit / norm, fy * limit / norm
                # slide the anchor so the spring alone would give the limited force
                a[0] = x + (fx + bt * vx) / kt
                a[1] = y + (fy + bt * vy) / kt
            force[i] = (base[0] + fx, base[1] + fy, base[2] + fn)
        return force, in_contact

    def terrain_contact(self, i: int, x: float, y: float, z: float, vx: float, vy: float, vz: float,
                        k: float, b: float, mu: float) -> tuple[float, Force3 | None]:
        """Boxes at point ``i``: the height of the top it stands on, and the wall force (world, N) or None.

        Per point and box whose footprint contains it: once the point has been above the box's top
        while inside the footprint, the top is its ground; a point that entered the footprint below the
        top came through the side face nearest to it at entry and meets that face as a wall:
        ``f = n max(0, k d - b (v . n)) + friction``, ``d`` the horizontal depth behind the face,
        ``n`` its outward normal, the friction ``-c v_t`` along the wall with
        ``c = min(mu f_n / max(|v_t|, V_REG), c_max)`` (regularised Coulomb: below ``V_REG`` it is
        viscous, so a foot pressed on a wall creeps down it slowly rather than sticking; ``c_max`` is
        the steepest viscous slope the plant's explicit step integrates stably, see :class:`PenaltyGround`).
        A point that leaves the footprint forgets the box.
        """
        state = self._box_state[i]
        inside = self.terrain.boxes_at(x, y)
        for j in [j for j in state if j not in inside]:
            del state[j]
        top = 0.0
        fx = fy = fz = 0.0
        touching = False
        for j in inside:
            bx = self.terrain.boxes[j]
            if z >= bx.height:
                state[j] = True
                continue
            s = state.get(j)
            if s is None:  # entered through a side: the face nearest to the point now
                hx, hy = bx.size_x / 2, bx.size_y / 2
                faces = ((x - (bx.x - hx), -1.0, 0.0), ((bx.x + hx) - x, 1.0, 0.0),
                         (y - (bx.y - hy), 0.0, -1.0), ((bx.y + hy) - y, 0.0, 1.0))
                _, nx, ny = min(faces)
                s = state[j] = (nx, ny, nx * (bx.x + nx * hx) + ny * (bx.y + ny * hy))
            if s is True:
                top = max(top, bx.height)
                continue
            nx, ny, c = s  # type: ignore[misc]
            depth = c - (nx * x + ny * y)
            fn = k * depth - b * (nx * vx + ny * vy)
            if depth <= 0.0 or fn <= 0.0:
                continue
            touching = True
            # velocity along the wall (vertical and along the face), regularised Coulomb friction
            vn = nx * vx + ny * vy
            tx, ty, tz = vx - vn * nx, vy - vn * ny, vz
            scale = min(mu * fn / max(math.sqrt(tx * tx + ty * ty + tz * tz), self.WALL_V_REG_MPS),
                        self.max_wall_viscous)
            fx += fn * nx - scale * tx
            fy += fn * ny - scale * ty
            fz += -scale * tz
        return top, ((fx, fy, fz) if touching else None)
