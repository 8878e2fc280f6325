"""fbid: floating-base inverse dynamics by orthogonal decomposition (Mistry, Buchli & Schaal 2010).

The public API. Math is plain functions on arrays batched over leading frame axes; the robot model
is Pinocchio. This package never imports ``sims`` or ``dartpy``: it replays logs from any source.

Subpackages: :mod:`.robot` (model, spec), :mod:`.dynamics` (eq 15-17, eq 6/8, checks), :mod:`.io` (schema, codec,
writer, reader, sources), :mod:`.replay` (steps, columns, summary, sinks, run), :mod:`.viz` (Rerun),
:mod:`.batch` (``fbid batch``), :mod:`.cli` (``fbid``).
"""

from .dynamics import (
    DEFAULT_RANK_RTOL,
    BoundedResult,
    ContactDecomposition,
    ForceLimits,
    InverseDynamicsResult,
    bounded_inverse_dynamics,
    canonical_qr,
    constrained_contact_forces,
    contact_decomposition,
    contact_forces,
    force_feedback_id,
    force_feedback_id_from_previous,
    householder_qr,
    inverse_dynamics,
    point_cone_rows,
    projector,
    wrench_cone_rows,
)
from .errors import (
    DegenerateContactsError,
    FbidError,
    InputError,
    LogFormatError,
    MissingChannelError,
    ModelError,
    ModelMismatchError,
    OutputExistsError,
    UnknownNameError,
)
from .io import ControlBatch, LogHeader, LogReader, LogWriter, TruthBatch, open_log
from .robot import (
    BodyInertia,
    Contact,
    FrameDynamics,
    RobotModel,
    RobotProfile,
    RobotSpec,
    body_inertias,
    inertias_from_json,
    inertias_to_json,
)

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_RANK_RTOL",
    "BodyInertia",
    "BoundedResult",
    "Contact",
    "ContactDecomposition",
    "ControlBatch",
    "DegenerateContactsError",
    "FbidError",
    "ForceLimits",
    "FrameDynamics",
    "InputError",
    "InverseDynamicsResult",
    "LogFormatError",
    "LogHeader",
    "LogReader",
    "LogWriter",
    "MissingChannelError",
    "ModelError",
    "ModelMismatchError",
    "OutputExistsError",
    "RobotModel",
    "RobotProfile",
    "RobotSpec",
    "TruthBatch",
    "UnknownNameError",
    "__version__",
    "body_inertias",
    "bounded_inverse_dynamics",
    "canonical_qr",
    "constrained_contact_forces",
    "contact_decomposition",
    "contact_forces",
    "force_feedback_id",
    "force_feedback_id_from_previous",
    "householder_qr",
    "inertias_from_json",
    "inertias_to_json",
    "inverse_dynamics",
    "open_log",
    "point_cone_rows",
    "projector",
    "wrench_cone_rows",
]
