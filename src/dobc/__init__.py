"""dobc: disturbance-observer-based tracking control for robot arms, on Pinocchio."""

from . import friction, trajectories, two_link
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
from .plant import Plant, StepTorque
from .results import Result
from .robot import RobotModel, example_robot_names
from .simulate import simulate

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
    "Plant",
    "Result",
    "RobotFileNotFoundError",
    "RobotModel",
    "SimulationError",
    "StepTorque",
    "TorqueNDOB",
    "UnknownNameError",
    "__version__",
    "example_robot_names",
    "friction",
    "simulate",
    "trajectories",
    "two_link",
]
