"""qpik: kinematic control of redundant arms around obstacles.

Load an arm from URDF (Pinocchio), describe obstacles and an end-effector path, pick a controller
(pinv baseline, GPM, EJM, QP, HQP) and get the motion and one set of metrics for every method.
"""

from qpik.controllers import make_controller
from qpik.exceptions import QpikError
from qpik.geometry import Circle, Sphere
from qpik.metrics import compute_metrics
from qpik.robot import Robot
from qpik.scenarios import load_scenario
from qpik.simulation import Trajectory, simulate
from qpik.state import KinematicState

__version__ = "0.1.0"

__all__ = [
    "Circle",
    "KinematicState",
    "QpikError",
    "Robot",
    "Sphere",
    "Trajectory",
    "__version__",
    "compute_metrics",
    "load_scenario",
    "make_controller",
    "simulate",
]
