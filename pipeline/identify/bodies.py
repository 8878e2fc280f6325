"""The inertial parameters being identified: one 10-vector per body, its prior, metric and consistent parametrization.

A *body* is what one Pinocchio joint moves (the free-flyer's: the base), named by its URDF link (the joint's child
link). Its standard parameters, in Pinocchio's order (``Inertia.toDynamicParameters``, the columns of
``computeJointTorqueRegressor``), in the joint frame::

    pi = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]     kg, kg m, kg m^2 (I about the frame origin)

so that ``Y(q, v, qdd) pi = M(q) qdd + h(q, v)`` (Atkeson, An & Hollerbach 1986). Links rigidly attached to the
body (fixed joints, locked joints) are merged into it by Pinocchio; their share (``Body.fixed``, from the URDF's
own ``<inertial>`` elements) is kept as the URDF has it, and only the body's own link (``Body.own``) is identified.

**Physical consistency** (Wensing, Kim & Slotine 2018): ``pi`` is the parameter vector of some mass distribution
exactly when its *pseudo-inertia* ``J(pi) = [[Sigma, h], [h^T, m]]`` (``Sigma = tr(I)/2 I_3 - I``, ``h = m c``) is
positive definite: positive mass, positive-definite rotational inertia at the CoM, triangle inequalities. ``J`` is
linear in ``pi``, so consistency is a linear matrix inequality (:mod:`.solve`).

**Metric.** A deviation ``dpi`` from the prior is measured by ``z = G dpi``, the independent entries of
``L0^-1 J(dpi) L0^-T`` (``J0 = L0 L0^T``, off-diagonal entries times sqrt 2), so ``|z|^2 = tr(J0^-1 J(dpi) J0^-1
J(dpi))``: the affine-invariant metric of the pseudo-inertias at the prior (the second-order term of the entropic
divergence of Lee & Park 2018), free of units and of the choice of body frame; ``|z| = 0.1`` is a change of about 10 %
of the body's own mass distribution.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import ModelError

__all__ = ["PARAMETER_NAMES", "Body", "body_list", "metric", "pseudo_inertia", "urdf_inertials"]

PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
_IU = np.triu_indices(4)
_SYM_WEIGHT = np.where(_IU[0] == _IU[1], 1.0, math.sqrt(2.0))


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` pseudo-inertia ``J(pi)`` of ``(..., 10)`` standard parameters (linear in ``pi``)."""
    pi = np.asarray(pi, dtype=float)
    m, h = pi[..., 0], pi[..., 1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = (pi[..., 4 + i] for i in range(6))
    I = np.stack([np.stack([Ixx, Ixy, Ixz], -1), np.stack([Ixy, Iyy, Iyz], -1), np.stack([Ixz, Iyz, Izz], -1)], -2)
    tr = (Ixx + Iyy + Izz)[..., None, None]
    J = np.zeros((*pi.shape[:-1], 4, 4))
    J[..., :3, :3] = 0.5 * tr * np.eye(3) - I
    J[..., :3, 3] = h
    J[..., 3, :3] = h
    J[..., 3, 3] = m
    return J


def _pseudo_basis() -> np.ndarray:
    """``(4, 4, 10)``: ``J(e_i)`` for the unit parameter vectors."""
    return np.moveaxis(pseudo_inertia(np.eye(10)), 0, -1)


_J_BASIS = _pseudo_basis()


def metric(prior: np.ndarray) -> np.ndarray:
    """``(10, 10)`` ``G`` with ``|G dpi|^2 = tr(J0^-1 J(dpi) J0^-1 J(dpi))`` at the prior ``J0 = J(prior)`` (module
    docstring); :class:`ModelError` if the prior is not physically consistent."""
    J0 = pseudo_inertia(prior)
    try:
        L = np.linalg.cholesky(J0)
    except np.linalg.LinAlgError:
        raise ModelError("a prior body is not physically consistent (its pseudo-inertia is not positive "
                         "definite)") from None
    Li = np.linalg.inv(L)
    M = np.einsum("ab,bcn,dc->adn", Li, _J_BASIS, Li)  # (4, 4, 10): L^-1 J(e_i) L^-T
    return M[_IU[0], _IU[1], :] * _SYM_WEIGHT[:, None]


@dataclass(frozen=True)
class Body:
    """One body of the model (see the module docstring): its link, Pinocchio joint, and parameters (joint frame).

    ``prior (10,)``: the body's parameters in the prior model (links rigidly attached included); ``fixed (10,)``: the
    share of the links rigidly attached to it (``fixed_links``), as their URDF ``<inertial>`` elements say;
    ``own = prior - fixed``, the link's own parameters. ``free``: identified (its own prior is physically consistent;
    a massless link is not: it keeps its prior)."""

    name: str
    joint: int
    prior: np.ndarray
    fixed: np.ndarray
    fixed_links: tuple[str, ...] = ()
    placement: pin.SE3 = field(default_factory=pin.SE3.Identity)  # the link's frame in the joint's frame

    @property
    def own(self) -> np.ndarray:
        return self.prior - self.fixed

    @property
    def free(self) -> bool:
        return bool(self.own[0] > 0 and np.linalg.eigvalsh(pseudo_inertia(self.own))[0] > 0)


def urdf_inertials(xml: str) -> dict[str, pin.Inertia]:
    """Every link's ``<inertial>`` of a URDF as a Pinocchio inertia in the link frame (links without one: none)."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ModelError(f"URDF is not valid XML: {err}") from err
    out: dict[str, pin.Inertia] = {}
    for link in root.findall("link"):
        el = link.find("inertial")
        if el is None:
            continue
        name = str(link.get("name"))
        try:
            origin = el.find("origin")
            xyz = np.array([float(x) for x in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
            rpy = np.array([float(x) for x in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()])
            mass_el, inertia_el = el.find("mass"), el.find("inertia")
            mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            ixx, ixy, ixz, iyy, iyz, izz = (float(inertia_el.get(k, "0")) if inertia_el is not None else 0.0
                                            for k in keys)
        except ValueError as err:
            raise ModelError(f"URDF link {name!r}: <inertial> is not numbers: {err}") from err
        if xyz.shape != (3,) or rpy.shape != (3,):
            raise ModelError(f"URDF link {name!r}: <inertial> origin needs 3 numbers in xyz and rpy")
        R = pin.rpy.rpyToMatrix(*rpy)
        I_c = R @ np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) @ R.T
        out[name] = pin.Inertia(mass, xyz, I_c)
    return out


def body_list(model: pin.Model, xml: str) -> tuple[Body, ...]:
    """The bodies of ``model`` (joint order; the first is the base) with their priors (``model.inertias``) and the
    URDF ``xml``'s share of the links merged into each (see :class:`Body`)."""
    inertials = urdf_inertials(xml)
    main: dict[int, tuple[str, pin.SE3]] = {}
    fixed: dict[int, list[tuple[str, pin.SE3]]] = {}
    for f in model.frames:
        if f.type != pin.FrameType.BODY or f.parentJoint < 1:
            continue
        j = int(f.parentJoint)
        if j not in main:
            main[j] = (f.name, f.placement)
        else:
            fixed.setdefault(j, []).append((f.name, f.placement))
    out = []
    for j in range(1, model.njoints):
        if j not in main:
            raise ModelError(f"joint {model.names[j]!r} moves no link of the URDF")
        share = np.zeros(10)
        for name, placement in fixed.get(j, []):
            if name in inertials:
                share += placement.act(inertials[name]).toDynamicParameters()
        out.append(Body(main[j][0], j, np.array(model.inertias[j].toDynamicParameters()), share,
                        tuple(n for n, _ in fixed.get(j, [])), main[j][1]))
    return tuple(out)
