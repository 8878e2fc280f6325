"""The robot: a Pinocchio free-flyer model with named contacts (:mod:`.model`), the robot as data (:mod:`.spec`),
its limits and contact geometry (:mod:`.profile`), per-body inertial parameters (:mod:`.inertias`)."""

from .inertias import BodyInertia, body_inertias, inertias_from_json, inertias_to_json
from .model import Contact, FrameDynamics, RobotModel
from .profile import FootProfile, RobotProfile, convex_hull_2d
from .spec import FRAME_SUFFIX, RobotSpec

__all__ = ["FRAME_SUFFIX", "BodyInertia", "Contact", "FootProfile", "FrameDynamics", "RobotModel", "RobotProfile",
           "RobotSpec", "body_inertias", "convex_hull_2d", "inertias_from_json", "inertias_to_json"]
