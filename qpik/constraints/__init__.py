"""Constraints: what the arm must never do, as typed rows on Δq (one file per kind).

- :class:`Constraint`: the base class a user's constraint derives from (``names``, ``evaluate``).
- :class:`Inequality` (G Δq ≤ h) and :class:`Bounds` (lower ≤ Δq ≤ upper): what ``evaluate`` returns.
- :class:`JointPositionLimits`, :class:`VelocityLimits`: the URDF's limits as boxes [rad].
- :class:`VelocityDamper`: obstacle and self distances as velocity dampers [m per sample].
"""

from qpik.constraints.base import Bounds, Constraint, Inequality, velocity_names
from qpik.constraints.damper import VelocityDamper, check_obstacles
from qpik.constraints.joint_limits import JointPositionLimits
from qpik.constraints.velocity_limits import VelocityLimits

__all__ = [
    "Bounds",
    "Constraint",
    "Inequality",
    "JointPositionLimits",
    "VelocityDamper",
    "VelocityLimits",
    "check_obstacles",
    "velocity_names",
]
