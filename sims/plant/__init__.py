"""The DART plant: world, robot and ground, in Pinocchio coordinates.

- :mod:`~sims.plant.plant`: :class:`Plant`, the DART world (1 kHz; 2 kHz for the quadruped; no sleeping), the robot;
- :mod:`~sims.plant.foot_sensors`: modelled sensors (a load cell per foot) that a controller reads instead of the truth;
- :mod:`~sims.plant.realism`: the plant realism profile (actuators, joint friction, sensors, base state, model error);
- :mod:`~sims.plant.actuators`, :mod:`~sims.plant.sensors`: the actuators' saturation, delay and lag; what the
  controller and the log see of the joints and the base;
- :mod:`~sims.plant.ground`: the ground models' parameters and the paper's spring-damper ground;
- :mod:`~sims.plant.terrain`: flat ground plus static boxes (obstacle field, rock board);
- :mod:`~sims.plant.bridge`: DART <-> Pinocchio state, forces, dynamics and Jacobians of one URDF.

This package imports ``dartpy``; :mod:`pipeline` never imports it.
"""

from .bridge import DartPinocchioMap, load_skeleton
from .foot_sensors import FootLoadSensors, FootSensing
from .ground import GRAVITY, GroundParams, PenaltyGround
from .plant import Plant
from .terrain import TERRAINS, Box, Terrain

__all__ = ["GRAVITY", "TERRAINS", "Box", "DartPinocchioMap", "FootLoadSensors", "FootSensing", "GroundParams",
           "PenaltyGround", "Plant", "Terrain", "load_skeleton"]
