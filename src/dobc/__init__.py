"""dobc: disturbance-observer-based tracking control for robot arms, on Pinocchio."""

from . import trajectories, two_link
from .controllers import Controller, PaperDOBController
from .errors import (
    DimensionError,
    DOBCError,
    InvalidParameterError,
    ModelError,
    RobotFileNotFoundError,
    SimulationError,
    UnknownNameError,
)
from .observers import Observer, PaperObserver, TorqueNDOB
from .robot import RobotModel, example_robot_names

__version__ = "0.1.0"

__all__ = [
    "Controller",
    "DOBCError",
    "DimensionError",
    "InvalidParameterError",
    "ModelError",
    "Observer",
    "PaperDOBController",
    "PaperObserver",
    "RobotFileNotFoundError",
    "RobotModel",
    "SimulationError",
    "TorqueNDOB",
    "UnknownNameError",
    "__version__",
    "example_robot_names",
    "trajectories",
    "two_link",
]
