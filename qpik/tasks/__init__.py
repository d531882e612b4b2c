"""Tasks: what the arm must do, each an error and a Jacobian (one file per kind).

- :class:`Task`: the base class a user's task derives from (``dim``, ``name``, ``error``, ``jacobian``).
- :class:`FrameTask`: position and/or orientation of a frame towards an absolute world target.
- :class:`PostureTask`: the joints towards a reference configuration.
- :class:`DistancePotentialTask`: descent of g = Σ 1/d over control points (the EJM objective).
- :class:`RelativeFrameTask`: one frame's pose in another frame of the robot.
- :class:`CenterOfMassTask`: the centre of mass towards a world target.
- :class:`ManipulabilityTask`: ascent of Yoshikawa's manipulability (a secondary objective).
"""

from qpik.tasks.base import Task
from qpik.tasks.com import CenterOfMassTask
from qpik.tasks.frame import ROWS, FrameTask
from qpik.tasks.manipulability import ManipulabilityTask
from qpik.tasks.path import PathTask
from qpik.tasks.posture import PostureTask
from qpik.tasks.potential import DistancePotentialTask
from qpik.tasks.relative_frame import RelativeFrameTask

__all__ = [
    "ROWS",
    "CenterOfMassTask",
    "DistancePotentialTask",
    "FrameTask",
    "ManipulabilityTask",
    "PathTask",
    "PostureTask",
    "RelativeFrameTask",
    "Task",
]
