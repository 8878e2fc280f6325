"""Floating-base dynamics on arrays (Mistry, Buchli & Schaal 2010), batched over leading frame axes.

- :mod:`.decomposition`: the eq 15-17 entry point :func:`inverse_dynamics` and :func:`contact_forces`;
- :mod:`.svd`: the rank-revealing SVD path, the projector from any valid ``Q``;
- :mod:`.grouped`: the certified grouped fast path of batched calls;
- :mod:`.canonical`: the paper's QR with ``diag(R) > 0``, the raw Householder QR, the canonical basis;
- :mod:`.baselines`: the eq 6/8 contact-force-feedback baseline;
- :mod:`.bounded`: eq 15 within torque bounds and contact-force limits (a small QP where eq 15 is not);
- :mod:`.checks`: continuity of ``Q``, ``P``, ``tau``, ``lambda`` between frames, constraint consistency;
- :mod:`.estimators`: contact forces from a log without force sensors (forward difference, smoothing, momentum);
- :mod:`.feasibility`: unilateral force, friction cone, centre of pressure, limits as margins;
- :mod:`.projection`: the closest feasible contact wrenches (a second-order cone program).
"""

from .baselines import constrained_contact_forces, force_feedback_id, force_feedback_id_from_previous
from .bounded import BoundedResult, ForceLimits, bounded_inverse_dynamics, point_cone_rows, wrench_cone_rows
from .canonical import canonical_basis, canonical_qr, householder_q, householder_qr
from .checks import JUMP_CLASSES, JumpThresholds, classify_jumps, constraint_consistency, frame_jumps
from .decomposition import InverseDynamicsResult, contact_forces, inverse_dynamics
from .grouped import ContactFactorization, contact_singular_values, factorize_contacts
from .svd import DEFAULT_RANK_RTOL, ContactDecomposition, contact_decomposition, projector

__all__ = [
    "DEFAULT_RANK_RTOL",
    "JUMP_CLASSES",
    "BoundedResult",
    "ContactDecomposition",
    "ContactFactorization",
    "ForceLimits",
    "InverseDynamicsResult",
    "JumpThresholds",
    "bounded_inverse_dynamics",
    "canonical_basis",
    "canonical_qr",
    "classify_jumps",
    "constrained_contact_forces",
    "constraint_consistency",
    "contact_decomposition",
    "contact_forces",
    "contact_singular_values",
    "factorize_contacts",
    "force_feedback_id",
    "force_feedback_id_from_previous",
    "frame_jumps",
    "householder_q",
    "householder_qr",
    "inverse_dynamics",
    "point_cone_rows",
    "projector",
    "wrench_cone_rows",
]
