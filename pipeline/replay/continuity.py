"""The continuity step: jumps of raw and canonical ``Q``, ``P``, ``tau`` and ``J^T lambda`` between consecutive
frames (across batches too), classified by :func:`pipeline.dynamics.checks.classify_jumps`."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics.canonical import canonical_basis, canonical_qr, householder_q
from ..dynamics.checks import JumpThresholds, classify_jumps, frame_jumps
from ..dynamics.decomposition import InverseDynamicsResult
from ..dynamics.grouped import ContactFactorization
from ..dynamics.svd import ContactDecomposition
from .result import JumpEvents, Jumps

__all__ = ["Continuity"]


class Continuity:
    """Jumps between consecutive frames; remembers the last frame of each batch for the next one."""

    def __init__(self, thresholds: JumpThresholds) -> None:
        self.thresholds = thresholds
        self.prev: dict[str, Any] = {}

    def _changes(self, keys: list[int], rank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per frame: did the contact set (its hash ``keys``) or the rank of ``J_C`` change since the frame before?"""
        F = len(keys)
        contact_changed = np.zeros(F, dtype=bool)
        rank_changed = np.zeros(F, dtype=bool)
        prev_key = self.prev.get("key")
        contact_changed[0] = prev_key is not None and prev_key != keys[0]
        contact_changed[1:] = np.array(keys[1:]) != np.array(keys[:-1])
        rank_changed[0] = "rank" in self.prev and self.prev["rank"] != rank[0]
        rank_changed[1:] = rank[1:] != rank[:-1]
        return contact_changed, rank_changed

    @staticmethod
    def _bases(J_c: np.ndarray, res: InverseDynamicsResult, dec: ContactDecomposition | ContactFactorization,
               indep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw Householder ``Q`` (where needed) and the canonical range basis of every frame."""
        # the raw-Q jump is reported for independent rows only: Q of dependent-row frames is needed only
        # before such a frame and as the last frame of the batch
        need_raw = indep.copy()
        need_raw[:-1] |= indep[1:]
        need_raw[-1] = True
        if indep.any():
            Q_raw = householder_q(J_c, need_raw, res.decomposition)
        else:  # no raw-Q jump in this batch: only the last frame's Q, for the next batch
            Q_raw = householder_q(J_c[-1:])
        if isinstance(dec, ContactFactorization):
            return Q_raw, canonical_basis(J_c, dec)  # the first rank columns of canonical_qr's Q
        rank = np.asarray(res.rank)
        Q_can, _, _ = canonical_qr(J_c, decomposition=dec) if J_c.shape[1] else (Q_raw, None, None)
        nv = J_c.shape[-1]
        return Q_raw, np.where((np.arange(nv) < rank[:, None])[:, None, :], Q_can, 0.0)

    def step(self, t_ns: np.ndarray, set_keys: list[int], J_c: np.ndarray, res: InverseDynamicsResult,
             dec: ContactDecomposition | ContactFactorization) -> tuple[Jumps, JumpEvents]:
        """The jumps of one batch (``set_keys``: a hash of each frame's contact set) and their events."""
        F = len(t_ns)
        rank = np.asarray(res.rank)
        contact_changed, rank_changed = self._changes(set_keys, rank)
        indep = rank == np.asarray(res.n_rows)
        Q_raw, Q_can_c = self._bases(J_c, res, dec, indep)
        # Q (nv x nv) does not depend on the zero padding rows (LAPACK's reflector of a zero column is
        # the identity), so frames of different batches compare directly
        prev = self.prev
        jq_raw = frame_jumps(Q_raw, prev.get("Q_raw")) if indep.any() else np.full(F, np.nan)
        # raw Householder QR of dependent rows is no decomposition of the constraint space (its
        # later columns come from rounding noise): the raw-Q jump is only defined for independent rows
        jq_raw[rank < np.asarray(res.n_rows)] = np.nan
        jumps = Jumps(jq_raw, frame_jumps(Q_can_c, prev.get("Q_can")), frame_jumps(res.P, prev.get("P")),
                      frame_jumps(res.tau, prev.get("tau")), frame_jumps(res.generalized_contact_force, prev.get("gf")),
                      np.empty(0, dtype=object))
        classes = classify_jumps(
            contact_changed, rank_changed, np.fmax(jumps.Q_raw, jumps.Q_canonical), jumps.P, jumps.tau_Nm,
            jumps.lambda_N, np.max(np.abs(res.tau), axis=1), np.max(np.abs(res.generalized_contact_force), axis=1),
            self.thresholds,
        )
        jumps = Jumps(jumps.Q_raw, jumps.Q_canonical, jumps.P, jumps.tau_Nm, jumps.lambda_N, classes)
        self.prev = {"key": set_keys[-1], "rank": rank[-1], "Q_raw": Q_raw[-1], "Q_can": Q_can_c[-1],
                     "P": res.P[-1], "tau": res.tau[-1], "gf": res.generalized_contact_force[-1]}
        return jumps, JumpEvents.of(t_ns, jumps)
