"""Constraints: what the arm must never do, as typed rows on Δq (one file per kind).

- :class:`Constraint`: the base class a user's constraint derives from (``names``, ``evaluate``).
- :class:`Inequality` (G Δq ≤ h), :class:`Bounds` (lower ≤ Δq ≤ upper) and :class:`Equality` (A Δq = b):
  what ``evaluate`` returns.
- :class:`JointPositionLimits`, :class:`VelocityLimits`: the URDF's limits as boxes [rad].
- :class:`VelocityDamper`: obstacle and self distances as velocity dampers [m per sample].
- :class:`LinearEquality`, :class:`JointCoupling`, :class:`TaskEquality`: hard equality rows (a linear
  relation on q, coupled or mimic joints, any task held exactly).
- :class:`AccelerationLimits`: |q̈| ≤ q̈_max from the previous step's velocity (a constraint with memory).
- :class:`FrameRegion` (:class:`RegionBox`, :class:`RegionCone`): a frame kept inside a region.
"""

from qpik.constraints.acceleration_limits import PANDA_ACCELERATION_LIMITS, AccelerationLimits
from qpik.constraints.base import Bounds, Constraint, Equality, Inequality, velocity_names
from qpik.constraints.damper import VelocityDamper, check_obstacles
from qpik.constraints.joint_coupling import JointCoupling
from qpik.constraints.joint_limits import JointPositionLimits
from qpik.constraints.linear_equality import LinearEquality
from qpik.constraints.region import FrameRegion, RegionBox, RegionCone
from qpik.constraints.task_equality import TaskEquality
from qpik.constraints.velocity_limits import VelocityLimits

__all__ = [
    "PANDA_ACCELERATION_LIMITS",
    "AccelerationLimits",
    "Bounds",
    "Constraint",
    "Equality",
    "FrameRegion",
    "Inequality",
    "JointCoupling",
    "JointPositionLimits",
    "LinearEquality",
    "RegionBox",
    "RegionCone",
    "TaskEquality",
    "VelocityDamper",
    "VelocityLimits",
    "check_obstacles",
    "velocity_names",
]
