"""qpik: QP-based task-priority control of redundant arms around obstacles.

The core, composed in a user's own control loop: :class:`Robot`, :class:`KinematicState`, tasks
(:mod:`qpik.tasks`), constraints (:mod:`qpik.constraints`), :class:`Problem` of :class:`Level`\\ s, and the
paper's methods (:mod:`qpik.controllers`). The application on top: scenarios, ``simulate``, metrics,
studies, plots, the viewer and the ``qpik`` command.
"""

from qpik.exceptions import QpikError
from qpik.geometry import Circle, Sphere
from qpik.problem import HorizonProblem, Level, LevelQP, Problem
from qpik.result import StepResult
from qpik.robot import Robot
from qpik.state import KinematicState

__version__ = "0.2.0"

__all__ = [
    "Circle",
    "HorizonProblem",
    "KinematicState",
    "Level",
    "LevelQP",
    "Problem",
    "QpikError",
    "Robot",
    "Sphere",
    "StepResult",
    "Trajectory",
    "__version__",
    "compute_metrics",
    "load_scenario",
    "make_controller",
    "simulate",
]


def __getattr__(name: str):
    if name == "make_controller":
        from qpik.presets import make_controller

        return make_controller
    if name == "compute_metrics":
        from qpik.metrics import compute_metrics

        return compute_metrics
    if name in ("simulate", "Trajectory"):
        from qpik import simulation

        return getattr(simulation, name)
    if name == "load_scenario":
        from qpik.scenarios import load_scenario

        return load_scenario
    raise AttributeError(f"module 'qpik' has no attribute {name!r}")
