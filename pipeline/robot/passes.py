"""The model's Pinocchio passes over a batch of frames, compiled (``_model_pass.cpp``).

Called per frame from Python, Pinocchio's ``computeAllTerms`` costs ~9-11 us and each accessor of its ``Data`` another
1-1.5 us. :class:`ModelPasses` runs the loop over the frames in C++, with the GIL released, and writes straight into
the batch's arrays:

- :meth:`ModelPasses.terms`: one ``computeAllTerms`` a frame (forward kinematics with ``v`` and zero ``qdd``, so the
  joints' spatial accelerations are the drift), giving ``M`` (both halves), ``h``, the joint Jacobians ``data.J``, and
  the placements and drifts of the joints that carry contacts (:mod:`.levers` makes the contact rows from them);
- :meth:`ModelPasses.coriolis`: ``C v`` and ``C^T v`` from ``computeCoriolisMatrix`` (the momentum estimator);
- :func:`frame_terms`: one frame's ``M``, ``h``, ``J_C`` and ``Jdot_C v`` by the calls ``RobotModel.frame_dynamics``
  made from Python (a controller's frame), on the caller's ``Data``; :func:`frame_placements`: frames' world
  placements from that ``Data``.

The extension takes the caller's own ``pinocchio.Model`` (through the converter of pin's bindings), so contact
frames, mass scales and body inertias applied from Python are in it, and calls libpinocchio's explicit
instantiations, the code pin's bindings call: ``terms`` and ``frame_terms`` give the same bits as the Python calls
they replaced, kept here as :func:`reference_terms`, :func:`reference_frame_terms` and :func:`reference_coriolis`
(``tests/pipeline/robot/test_passes.py``); the Coriolis products differ from numpy's by the summation order only.

The extension is built by ``pip install`` against pin's headers and libraries (its build requirements) and links
libpinocchio_default and boost.python, which importing ``pinocchio`` loads first.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin  # first: its bindings register the Model converter and load the libraries the pass links

from . import _model_pass

__all__ = ["ModelPasses", "frame_placements", "frame_terms", "reference_coriolis", "reference_frame_terms",
           "reference_terms"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class ModelPasses:
    """The batched passes of one ``pinocchio.Model`` (it keeps the model alive and owns one ``Data``, used under a
    lock: calls from several threads run one at a time). The passes read the model with the GIL released: do not
    change it (its inertias, say) from another thread while one runs; a model changed in size since the pass was
    made (a joint or frame added) is refused."""

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self._pass = _model_pass.ModelPass(model)

    def terms(self, q: np.ndarray, v: np.ndarray, joints: list[int], *, jacobians: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``M (F, nv, nv)``, ``h (F, nv)``, the joint Jacobians ``J (F, 6, nv)`` (``(F, 0, nv)`` without
        ``jacobians``), and per joint of ``joints`` its placement ``H (F, J, 4, 4)`` (homogeneous) and spatial drift
        ``A (F, J, 6)`` (linear, angular; local frame), over ``q (F, nq)``, ``v (F, nv)``."""
        q, v = self._states(q, v)
        F, nv = q.shape[0], self.model.nv
        idx = np.asarray(joints, dtype=np.int64).reshape(-1)
        M = np.empty((F, nv, nv))
        h = np.empty((F, nv))
        J = np.empty((F, 6 if jacobians else 0, nv))
        H = np.empty((F, idx.size, 4, 4))
        A = np.empty((F, idx.size, 6))
        self._pass.terms(F, q, v, idx.size, idx, jacobians, M, h, J, H, A)
        return M, h, J, H, A

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``C v`` and ``C^T v`` ``(F, nv)`` over ``q (F, nq)``, ``v (F, nv)``, with ``C`` Pinocchio's Coriolis
        matrix."""
        q, v = self._states(q, v)
        Cv = np.empty((q.shape[0], self.model.nv))
        CTv = np.empty_like(Cv)
        self._pass.coriolis(q.shape[0], q, v, Cv, CTv)
        return Cv, CTv

    def _states(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        if q.ndim != 2 or v.ndim != 2 or q.shape != (v.shape[0], self.model.nq) or v.shape[1] != self.model.nv:
            raise ValueError(f"needs q (F, {self.model.nq}) and v (F, {self.model.nv}); got {q.shape} and {v.shape}")
        return q, v


def reference_terms(model: pin.Model, q: np.ndarray, v: np.ndarray, joints: list[int], *, jacobians: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`ModelPasses.terms` as the per-frame loop over pin's bindings that it replaced."""
    F, nv = q.shape[0], model.nv
    data = model.createData()
    lower = np.tril_indices(nv, -1)
    M = np.empty((F, nv, nv))
    h = np.empty((F, nv))
    J = np.empty((F, 6 if jacobians else 0, nv))
    H = np.empty((F, len(joints), 4, 4))
    A = np.empty((F, len(joints), 6))
    for i in range(F):
        pin.computeAllTerms(model, data, q[i], v[i])
        M[i] = data.M
        M[i][lower] = M[i].T[lower]  # the lower half from the upper
        h[i] = data.nle
        if jacobians:
            J[i] = data.J
        for s, j in enumerate(joints):
            H[i, s] = data.oMi[j].homogeneous
            A[i, s] = data.a[j].vector
    return M, h, J, H, A


def reference_coriolis(model: pin.Model, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`ModelPasses.coriolis` as the per-frame loop over pin's bindings that it replaced."""
    data = model.createData()
    C = np.empty((q.shape[0], model.nv, model.nv))
    for i in range(q.shape[0]):
        C[i] = pin.computeCoriolisMatrix(model, data, q[i], v[i])
    return np.einsum("fij,fj->fi", C, v), np.einsum("fji,fj->fi", C, v)


def frame_terms(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, frames: np.ndarray, rows: np.ndarray,
                m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``M (nv, nv)``, ``h (nv,)``, ``J_C (m, nv)`` and ``Jdot_C v (m,)`` of one state, for the contacts at frame ids
    ``frames`` (int64) with ``rows`` (int64, 3 for a point and 6 for a frame; ``m`` rows in all) each, their
    Jacobians ``LOCAL_WORLD_ALIGNED``; computed on ``data``, which is left as the Python calls of
    :func:`reference_frame_terms` leave it. The four arrays are views of one block (one allocation a frame)."""
    nv = model.nv
    block = np.empty(nv * nv + nv + m * nv + m)
    M = block[: nv * nv].reshape(nv, nv)
    h = block[nv * nv : nv * nv + nv]
    J = block[nv * nv + nv : nv * nv + nv + m * nv].reshape(m, nv)
    d = block[nv * nv + nv + m * nv :]
    _model_pass.frame_terms(model, data, np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float),
                            frames.size, frames, rows, m, M, h, J, d)
    return M, h, J, d


def frame_placements(model: pin.Model, data: pin.Data, frames: np.ndarray) -> np.ndarray:
    """The world placements ``data.oMf`` of the frame ids ``frames`` (int64), as homogeneous matrices ``(n, 4, 4)``
    (no kinematics recomputed: those of the last pass over ``data``)."""
    H = np.empty((frames.size, 4, 4))
    _model_pass.placements(model, data, frames.size, frames, H)
    return H


def reference_frame_terms(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, frames: np.ndarray,
                          rows: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`frame_terms` as the calls over pin's bindings that it replaced."""
    M = pin.crba(model, data, q)
    lower = np.tril_indices(model.nv, -1)
    M[lower] = M.T[lower]
    h = np.array(pin.nonLinearEffects(model, data, q, v))
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = np.empty((m, model.nv))
    d = np.empty(J.shape[0])
    row = 0
    for f, k in zip(frames.tolist(), rows.tolist(), strict=True):
        J[row : row + k] = pin.getFrameJacobian(model, data, f, _LWA)[:k]
        d[row : row + 3] = pin.getFrameClassicalAcceleration(model, data, f, _LWA).linear
        if k == 6:
            d[row + 3 : row + 6] = pin.getFrameAcceleration(model, data, f, _LWA).angular
        row += k
    return M, h, J, d
