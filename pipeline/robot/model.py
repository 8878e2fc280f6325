"""The robot model: a Pinocchio free-flyer model with named contacts.

Conventions (Pinocchio's, used everywhere in :mod:`pipeline`):

- ``q = [base position xyz (world), base quaternion xyzw, joint positions]``, shape ``(nq,)``;
- ``v = [base linear, base angular (both in the base frame), joint velocities]``, shape ``(nv,)``;
  hence the selection matrix is ``S = [0_{n x 6}  I_n]`` and ``n = nv - 6`` joints.
- Joints are matched by name, never by position: :attr:`RobotModel.joint_names` is the order of
  the last ``n`` entries of ``v`` (Pinocchio's depth-first order of the URDF tree).

Contacts come in two kinds, both defined by a parent link and an offset in that link's frame:

- a *contact point* constrains the point's velocity (3 rows of ``J_C``); its force is the world-frame
  force ``[fx, fy, fz]`` in N applied at the point;
- a *contact frame* constrains the frame's full twist (6 rows); its force is the wrench
  ``[fx, fy, fz, mx, my, mz]`` (N, N m) at the frame origin, world-aligned axes.

Both Jacobians are expressed ``LOCAL_WORLD_ALIGNED`` and ``Jdot_C v`` is the matching drift: the
point's classical acceleration (and the frame's angular acceleration) at zero ``qdd``, so that the
constraint is ``J_C qdd + Jdot_C v = 0``.

Contact points are not links of the URDF on purpose: DART gives a link without ``<inertial>``
a mass of 1 kg where Pinocchio gives 0, so sole-corner links would break the agreement of the two
models. They are Pinocchio operational frames added from the robot spec.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError, UnknownNameError
from .inertias import BodyInertia, apply_body_inertias
from .levers import JointRows, lever_rows
from .passes import ModelPasses, frame_placements, frame_terms

__all__ = ["Contact", "FrameDynamics", "RobotModel"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_POSES_MAX_FRAMES = 16384  # batch_dynamics keeps the joint placements of its last 4 calls up to this many frames


@dataclass(frozen=True)
class Contact:
    """A named contact: a point (3 constraint rows) or a full frame (6 rows) on a link.

    ``offset_m`` is the position of the contact in the parent link's frame, in metres.
    """

    name: str
    link: str
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind: str = "point"  # "point" | "frame"

    def __post_init__(self) -> None:
        if self.kind not in ("point", "frame"):
            raise InputError(f"contact {self.name!r}: kind must be 'point' or 'frame', got {self.kind!r}")
        off = tuple(float(x) for x in self.offset_m)
        if len(off) != 3 or not all(math.isfinite(x) for x in off):
            raise InputError(f"contact {self.name!r}: offset_m must be 3 finite numbers, got {self.offset_m!r}")
        object.__setattr__(self, "offset_m", off)

    @property
    def rows(self) -> int:
        """Number of constraint rows this contact adds to ``J_C``."""
        return 3 if self.kind == "point" else 6

    def to_json(self) -> dict[str, object]:
        return {"link": self.link, "offset_m": list(self.offset_m), "kind": self.kind}

    @classmethod
    def from_json(cls, name: str, d: Mapping[str, object]) -> Contact:
        try:
            offset = d.get("offset_m", (0.0, 0.0, 0.0))
            return cls(name=name, link=str(d["link"]), offset_m=tuple(offset),  # type: ignore[arg-type]
                       kind=str(d.get("kind", "point")))
        except (KeyError, TypeError, AttributeError) as err:
            raise ModelError(f"contact {name!r}: needs 'link' and 'offset_m' (3 numbers): {err}") from err


class FrameDynamics(NamedTuple):
    """Model quantities of one frame or a batch (leading axis ``F``)."""

    M: np.ndarray  # (..., nv, nv) joint-space inertia, kg m^2 / kg
    h: np.ndarray  # (..., nv) Coriolis, centrifugal and gravity forces, N / N m
    J_c: np.ndarray  # (..., m, nv) stacked contact Jacobian
    Jdot_v: np.ndarray  # (..., m) contact drift Jdot_C v, m/s^2 (rad/s^2)


def _check_mass_matrix(model: pin.Model) -> None:
    """:class:`ModelError` unless ``M`` at the neutral configuration is finite and positive definite.

    Found by the fuzzer: a URDF whose joint axis is ``0 0 0``, or whose subtree behind a joint has no
    inertia, gives a singular ``M`` (eq 6 and the measured-acceleration checks then fail deep inside the
    replay). Positive link inertias make ``M`` positive definite everywhere, so one configuration tells."""
    M = pin.crba(model, model.createData(), pin.neutral(model))
    M = np.triu(M) + np.triu(M, 1).T
    if not np.all(np.isfinite(M)):
        raise ModelError("URDF gives a mass matrix with NaN or Inf entries (a non-finite mass, inertia, origin or "
                         "axis)")
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        d = np.diag(M)
        names = [model.names[j] for j in range(2, model.njoints) if d[model.joints[j].idx_v] <= 1e-12 * d.max()]
        which = f"joints {names} move no inertia (a zero axis, or massless links behind them)" if names else (
            "its rows are linearly dependent")
        raise ModelError(f"URDF gives a singular mass matrix: {which}; every joint must move some mass") from None


def _model_error(model: pin.Model, mass_scale: float, body_inertias: Mapping[str, BodyInertia] | None) -> None:
    """Every body's mass and rotational inertia x ``mass_scale`` (centres of mass kept), then the named bodies'
    parameters replaced by ``body_inertias`` (in place)."""
    if mass_scale != 1.0:
        for i in range(1, model.njoints):
            b = model.inertias[i]
            model.inertias[i] = pin.Inertia(b.mass * mass_scale, b.lever.copy(), b.inertia * mass_scale)
    if body_inertias:
        apply_body_inertias(model, body_inertias)


@contextlib.contextmanager
def _parser_messages() -> Iterator[list[str]]:
    """Collect what the C++ URDF parser (urdfdom) writes to stderr (file descriptor 2) while the block runs:
    the lines, stripped, in the yielded list after the block. Nothing reaches the terminal."""
    lines: list[str] = []
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += [ln.strip() for ln in tmp.read().decode(errors="replace").splitlines() if ln.strip()]


@dataclass
class RobotModel:
    """A Pinocchio free-flyer model with named contacts.

    Build it with :meth:`from_urdf`. Not thread-safe (it owns one ``pinocchio.Data``); make one per
    worker.
    """

    model: pin.Model
    contacts: dict[str, Contact]
    urdf: str = ""
    mass_scale: float = 1.0
    _frame_ids: dict[str, int] = field(default_factory=dict, repr=False)
    _rows_cache: dict[tuple[str, ...], int] = field(default_factory=dict, repr=False)
    _data: pin.Data = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._data = self.model.createData()
        self._passes: ModelPasses | None = None  # made at the first batched pass, with a Data of its own
        # per contact list: its frame ids, its contacts' rows and their sum (the compiled calls' arguments)
        self._contact_tables: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray, int]] = {}
        # q, joint -> slot and oMi (F, joints, 4, 4) of the last 4 batch_dynamics calls (frame_rotations reuses them)
        self._poses: list[tuple[np.ndarray, dict[int, int], np.ndarray]] = []

    def __getstate__(self) -> dict[str, object]:
        """Pickled and copied without the compiled passes (made again at the next batched pass)."""
        state = dict(self.__dict__)
        state["_passes"] = None
        return state

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path,
        contacts: Iterable[Contact] = (),
        *,
        mass_scale: float = 1.0,
        body_inertias: Mapping[str, BodyInertia] | None = None,
    ) -> RobotModel:
        """Build the model from a URDF string or file path, with a free-flyer root.

        ``mass_scale`` multiplies every link's mass and rotational inertia (centres of mass kept):
        a model error for studying mismatch between controller and plant. ``body_inertias`` then
        replaces the named bodies' parameters (:mod:`pipeline.robot.inertias`: a controller's
        per-body model error, as its log records it).
        """
        if isinstance(urdf, Path) or (isinstance(urdf, str) and "<robot" not in urdf):
            path = Path(urdf)
            try:
                xml = path.read_text()
            except OSError as err:
                raise ModelError(f"{path}: cannot read URDF: {err.strerror or err}") from err
        else:
            xml = urdf
        if not (math.isfinite(mass_scale) and mass_scale > 0):
            raise InputError(f"mass_scale must be a positive finite number, got {mass_scale!r}")
        with _parser_messages() as messages:
            try:
                model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
            except (RuntimeError, ValueError) as err:
                first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                raise ModelError(f"URDF could not be parsed: {first}") from err
        errors = [m.removeprefix("Error:").strip() for m in messages if m.startswith("Error:")]
        if errors:
            # urdfdom reports a bad element (an inertia that is not a number, an unknown geometry) on stderr
            # and goes on without it: a model with a link's inertia silently missing is worse than none
            more = f" ({'; '.join(errors[1:3])})" if len(errors) > 1 else ""
            raise ModelError(f"URDF could not be parsed: {errors[0]}{more}")
        if model.nv < 6 or model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError("URDF did not produce a free-flyer model")
        for jid in range(2, model.njoints):
            if model.joints[jid].nv != 1 or model.joints[jid].nq != 1:
                raise ModelError(
                    f"joint {model.names[jid]!r} ({model.joints[jid].shortname()}) is not supported: "
                    "only revolute and prismatic joints (nq = nv = 1)"
                )
        _model_error(model, mass_scale, body_inertias)
        _check_mass_matrix(model)
        self = cls(model=model, contacts={}, urdf=xml, mass_scale=mass_scale)
        for c in contacts:
            self.add_contact(c)
        return self

    def add_contact(self, contact: Contact) -> None:
        """Register a contact as a Pinocchio operational frame on ``contact.link``."""
        if contact.name in self.contacts:
            raise ModelError(f"contact {contact.name!r} defined twice")
        if self.model.existFrame(contact.name):
            raise ModelError(f"contact name {contact.name!r} clashes with a frame of the URDF")
        if not self.model.existFrame(contact.link, pin.FrameType.BODY):
            raise UnknownNameError("link", contact.link, self.link_names)
        parent = self.model.getFrameId(contact.link, pin.FrameType.BODY)
        pf = self.model.frames[parent]
        placement = pf.placement * pin.SE3(np.eye(3), np.asarray(contact.offset_m, dtype=float))
        fid = self.model.addFrame(
            pin.Frame(contact.name, pf.parentJoint, parent, placement, pin.FrameType.OP_FRAME)
        )
        self._data = self.model.createData()
        self._passes = None
        self._rows_cache.clear()
        self._contact_tables.clear()
        self.contacts[contact.name] = contact
        self._frame_ids[contact.name] = fid

    # ------------------------------------------------------------------ names and sizes
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def n_joints(self) -> int:
        """Number of actuated joints ``n = nv - 6``."""
        return int(self.model.nv) - 6

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Actuated joint names in velocity order (entries ``6:`` of ``v``)."""
        return tuple(self.model.names[j] for j in range(2, self.model.njoints))

    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)

    @property
    def total_mass_kg(self) -> float:
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` among the actuated joints (so ``v[6 + i]``, ``q[7 + i]``)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownNameError("joint", name, self.joint_names) from None

    def contact_rows(self, names: Sequence[str]) -> int:
        """Number of rows of ``J_C`` for the contact set ``names``."""
        key = tuple(names)
        rows = self._rows_cache.get(key)
        if rows is None:
            rows = self._rows_cache[key] = sum(self._contact(n).rows for n in names)
        return rows

    def _contact_table(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, int]:
        """The frame ids (int64) and rows (int64) of the contacts ``names``, and their rows in all."""
        key = tuple(names)
        table = self._contact_tables.get(key)
        if table is None:
            contacts = [self._contact(n) for n in key]
            table = self._contact_tables[key] = (np.array([self._frame_ids[c.name] for c in contacts], dtype=np.int64),
                                                 np.array([c.rows for c in contacts], dtype=np.int64),
                                                 self.contact_rows(key))
        return table

    def _contacts_known(self, names: Sequence[str]) -> None:
        for n in names:
            if n not in self.contacts:
                raise UnknownNameError("contact", n, tuple(self.contacts))

    def _contact(self, name: str) -> Contact:
        try:
            return self.contacts[name]
        except KeyError:
            raise UnknownNameError("contact", name, tuple(self.contacts)) from None

    # ------------------------------------------------------------------ states
    def neutral(self) -> np.ndarray:
        """Neutral configuration (base at the origin, identity orientation, joints at 0)."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    def joint_vector(self, values: Mapping[str, float], default: float = 0.0) -> np.ndarray:
        """An ``(n,)`` vector in joint order from a name -> value mapping (unknown names raise)."""
        out = np.full(self.n_joints, float(default))
        for name, val in values.items():
            out[self.joint_index(name)] = float(val)
        return out

    def check_state(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InputError(f"q has shape {q.shape}, expected ({self.nq},) for this model")
        if v is None:
            v = np.zeros(self.nv)
        v = np.asarray(v, dtype=float)
        if v.shape != (self.nv,):
            raise InputError(f"v has shape {v.shape}, expected ({self.nv},) for this model")
        if not (math.isfinite(float(q.sum())) and math.isfinite(float(v.sum()))):
            raise InputError("q or v contains NaN or Inf")
        x, y, z, w = q[3:7]
        qn = math.sqrt(x * x + y * y + z * z + w * w)
        if abs(qn - 1.0) > 1e-6:
            raise InputError(f"base quaternion q[3:7] has norm {qn:.6g}, expected 1 (order x, y, z, w)")
        return q, v

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)``, shape ``(nv, nv)`` (full symmetric matrix)."""
        q, _ = self.check_state(q)
        M = pin.crba(self.model, self._data, q)
        return np.triu(M) + np.triu(M, 1).T

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h(q, v)`` = Coriolis, centrifugal and gravity generalized forces, shape ``(nv,)``."""
        q, v = self.check_state(q, v)
        return np.array(pin.nonLinearEffects(self.model, self._data, q, v))

    def contact_jacobian(self, q: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """Stacked contact Jacobian ``J_C`` of the contacts ``names`` (in that order), ``(m, nv)``."""
        q, _ = self.check_state(q)
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacements(self.model, self._data)
        return self._stack_jacobian(names)

    def _stack_jacobian(self, names: Sequence[str]) -> np.ndarray:
        out = np.empty((self.contact_rows(names), self.nv))
        row = 0
        for n in names:
            J = pin.getFrameJacobian(self.model, self._data, self._frame_ids[n], _LWA)
            k = 3 if self.contacts[n].kind == "point" else 6
            out[row : row + k] = J[:k]
            row += k
        return out

    def contact_drift(self, q: np.ndarray, v: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """``Jdot_C v``: contact acceleration at ``qdd = 0`` (see module docstring), ``(m,)``."""
        q, v = self.check_state(q, v)
        pin.forwardKinematics(self.model, self._data, q, v, np.zeros(self.nv))
        pin.updateFramePlacements(self.model, self._data)
        return self._stack_drift(names)

    def _stack_drift(self, names: Sequence[str]) -> np.ndarray:
        out = np.empty(self.contact_rows(names))
        row = 0
        for n in names:
            fid = self._frame_ids[n]
            out[row : row + 3] = pin.getFrameClassicalAcceleration(self.model, self._data, fid, _LWA).linear
            if self.contacts[n].kind == "point":
                row += 3
            else:
                # angular part: d/dt of the world-frame angular velocity = R * local angular accel.
                out[row + 3 : row + 6] = pin.getFrameAcceleration(self.model, self._data, fid, _LWA).angular
                row += 6
        return out

    def _frame_joint(self, name: str) -> tuple[int, np.ndarray]:
        """The joint carrying contact ``name`` and the contact's position in that joint's frame (m)."""
        f = self.model.frames[self._frame_ids[name]]
        return int(f.parentJoint), np.array(f.placement.translation, dtype=float)

    def _support(self, joint: int) -> np.ndarray:
        """The velocity columns (ascending) of ``joint`` and of the joints supporting it (Pinocchio's ``supports``)."""
        joints = [self.model.joints[j] for j in self.model.supports[joint] if j > 0]
        return np.array([c for jm in joints for c in range(jm.idx_v, jm.idx_v + jm.nv)], dtype=np.intp)

    def _place_rows(self, J: np.ndarray, d: np.ndarray, key: tuple[str, ...], frames: list[int], F: int,
                    rows: Mapping[str, tuple[JointRows, int]]) -> None:
        """The rows of contact set ``key`` into ``J (F, m, nv)`` and ``d (F, m)`` at its ``frames``."""
        every = len(frames) == F
        idx = np.asarray(frames, dtype=np.intp)
        at = slice(None) if every else idx
        row = 0
        for n in key:
            jr, c = rows[n]
            blocks = [(jr.J_lin[at, c], jr.d_lin[at, c])]
            if self.contacts[n].rows == 6:
                blocks.append((jr.J_ang[at], jr.d_ang[at]))
            for Jb, db in blocks:  # rows row..row+2 on the joint's columns
                if every:
                    J[:, row : row + 3, jr.cols] = Jb
                else:
                    J[np.ix_(idx, np.arange(row, row + 3), jr.cols)] = Jb
                d[at, row : row + 3] = db
                row += 3

    def frame_dynamics(self, q: np.ndarray, v: np.ndarray, names: Sequence[str]) -> FrameDynamics:
        """``M``, ``h``, ``J_C`` and ``Jdot_C v`` of one state, sharing Pinocchio's passes."""
        q, v = self.check_state(q, v)
        # crba, nonLinearEffects, forwardKinematics, computeJointJacobians, updateFramePlacements and the frames'
        # Jacobians and drifts, compiled, on self._data (the getters that read it after see the same state)
        return FrameDynamics(*frame_terms(self.model, self._data, q, v, *self._contact_table(names)))

    def batch_dynamics(
        self, q: np.ndarray, v: np.ndarray, names: Sequence[str] | Sequence[Sequence[str]]
    ) -> FrameDynamics:
        """:meth:`frame_dynamics` over frames ``q: (F, nq)``, ``v: (F, nv)``.

        ``names`` is one contact set for all frames, or one set per frame. With per-frame sets the
        Jacobians are padded to the largest row count with zero rows (a zero row is a dependent
        constraint, which :func:`pipeline.inverse_dynamics` removes by its rank-revealing step).
        """
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if q.ndim != 2 or v.ndim != 2 or q.shape[0] != v.shape[0]:
            raise InputError(f"batch_dynamics needs q (F, nq) and v (F, nv); got {q.shape} and {v.shape}")
        F = q.shape[0]
        per_frame = bool(names) and not isinstance(names[0], str)
        sets: list[Sequence[str]] = list(names) if per_frame else [names] * F  # type: ignore[list-item]
        if len(sets) != F:
            raise InputError(f"got {len(sets)} contact sets for {F} frames")
        self._check_states(q, v)
        frames_of: dict[tuple[str, ...], list[int]] = {}
        for i, s in enumerate(sets):
            frames_of.setdefault(tuple(s), []).append(i)
        for key in frames_of:
            self._contacts_known(key)
        m_max = max((self.contact_rows(key) for key in frames_of), default=0)
        nv = self.nv
        J = np.zeros((F, m_max, nv))
        d = np.zeros((F, m_max))
        # the joints that carry the contacts of any set: one placement and one drift each per frame (see .levers)
        used = sorted({n for key in frames_of for n in key})
        placed = [self._frame_joint(n) for n in used]
        joints = sorted({j for j, _ in placed})
        # one computeAllTerms a frame (forward kinematics with v and zero qdd: data.a is the drift), compiled
        M, h, Jw, H, A = self.passes.terms(q, v, joints, jacobians=bool(joints))
        if F <= _POSES_MAX_FRAMES:  # for frame_rotations of the same frames (a replay's batch), memory bounded
            self._poses = [(q.copy(), {j: s for s, j in enumerate(joints)}, H), *self._poses[:3]]
        rows: dict[str, tuple[JointRows, int]] = {}  # contact -> its joint's rows and its index among them
        for js, j in enumerate(joints):
            on_j = [(n, off) for n, (jn, off) in zip(used, placed, strict=True) if jn == j]
            jr = lever_rows(Jw, H[:, js], A[:, js], v, self._support(j), np.array([off for _, off in on_j]))
            rows.update({n: (jr, c) for c, (n, _) in enumerate(on_j)})
        for key, frames in frames_of.items():
            self._place_rows(J, d, key, frames, F, rows)
        return FrameDynamics(M, h, J, d)

    @property
    def passes(self) -> ModelPasses:
        """The compiled batched passes over this model (:mod:`.passes`)."""
        if self._passes is None:
            self._passes = ModelPasses(self.model)
        return self._passes

    def _check_states(self, q: np.ndarray, v: np.ndarray) -> None:
        """:meth:`check_state` on ``q (F, nq)``, ``v (F, nv)`` at once (the first bad frame raises)."""
        if q.shape[1:] != (self.nq,):
            raise InputError(f"q has shape {q.shape[1:]}, expected ({self.nq},) for this model")
        if v.shape[1:] != (self.nv,):
            raise InputError(f"v has shape {v.shape[1:]}, expected ({self.nv},) for this model")
        if not (np.all(np.isfinite(q.sum(axis=1))) and np.all(np.isfinite(v.sum(axis=1)))):
            raise InputError("q or v contains NaN or Inf")
        x, y, z, w = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        qn = np.sqrt(x * x + y * y + z * z + w * w)
        bad = np.flatnonzero(np.abs(qn - 1.0) > 1e-6)
        if bad.size:
            raise InputError(f"base quaternion q[3:7] has norm {qn[bad[0]]:.6g}, expected 1 (order x, y, z, w)")

    def coriolis_products(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``C v`` and ``C^T v`` ``(F, nv)`` over frames ``q (F, nq)``, ``v (F, nv)``, with ``C`` Pinocchio's
        Coriolis matrix (``C v + g = h``, ``Mdot = C + C^T``): the generalized-momentum balance needs ``C^T v``."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        self._check_states(q, v)
        return self.passes.coriolis(q, v)

    def frame_rotations(self, q: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """World rotations ``(F, len(names), 3, 3)`` of the contacts or frames ``names`` over ``q (F, nq)`` (from the
        joint placements of one of the last 4 :meth:`batch_dynamics` calls over the same ``q``, else one pass a
        frame)."""
        q = np.asarray(q, dtype=float)
        ids = [self._frame_ids[n] if n in self._frame_ids else self.model.getFrameId(n) for n in names]
        out = np.empty((q.shape[0], len(ids), 3, 3))
        model, data = self.model, self._data
        frames = [model.frames[f] for f in ids]
        for last_q, slot, H in self._poses:
            if all(f.parentJoint in slot for f in frames) and last_q.shape == q.shape and np.array_equal(last_q, q):
                # the joint placements of a recent batch_dynamics pass over these very frames: oMf = oMi * placement
                for k, f in enumerate(frames):
                    out[:, k] = H[:, slot[f.parentJoint], :3, :3] @ f.placement.rotation
                return out
        for i in range(q.shape[0]):
            pin.framesForwardKinematics(model, data, q[i])
            for k, fid in enumerate(ids):
                out[i, k] = data.oMf[fid].rotation
        return out

    # ------------------------------------------------------------------ kinematics helpers
    def contact_positions(self, q: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """World positions of the contacts ``names``, ``(len(names), 3)`` in metres."""
        q, _ = self.check_state(q)
        pin.framesForwardKinematics(self.model, self._data, q)
        return np.array([self._data.oMf[self._frame_ids[self._contact(n).name]].translation for n in names])

    def contact_placements(self, names: Sequence[str], q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(R (k, 3, 3), p (k, 3))``: world rotation and position of the contacts ``names`` at ``q`` (None: at
        the configuration of the last :meth:`frame_dynamics` call, without recomputing the kinematics)."""
        if q is not None:
            q, _ = self.check_state(q)
            pin.framesForwardKinematics(self.model, self._data, q)
        H = frame_placements(self.model, self._data, self._contact_table(names)[0])  # compiled: one call for all
        return H[:, :3, :3], H[:, :3, 3]

    def integrate(self, q: np.ndarray, v_dt: np.ndarray) -> np.ndarray:
        """``q (+) v_dt`` on the configuration manifold (quaternion base)."""
        return np.asarray(pin.integrate(self.model, np.asarray(q, float), np.asarray(v_dt, float)))

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent vector ``v`` with ``q0 (+) v = q1``, shape ``(nv,)``."""
        return np.asarray(pin.difference(self.model, np.asarray(q0, float), np.asarray(q1, float)))
