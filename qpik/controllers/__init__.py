"""The paper's methods on task objects, each stepped with ``solve(state, dt)`` like a Problem.

- :class:`PseudoInverse`: δθ = J⁺ δx, the baseline without avoidance.
- :class:`GradientProjection`: GPM (Liégeois 1977) with Khatib's repulsive potential at control points.
- :class:`ExtendedJacobian`, :class:`ExtendedJacobianNewton`: EJM (Baillieul 1985), the paper's
  transpose iteration and Newton.

The named controllers of the command line (``qp``, ``hqp`` and these, built for a scenario) are the
presets of :mod:`qpik.presets`.
"""

from qpik.controllers.ejm import ExtendedJacobian, ExtendedJacobianNewton
from qpik.controllers.gpm import GradientProjection
from qpik.controllers.pinv import PseudoInverse
from qpik.result import STATUSES, StepResult

__all__ = [
    "STATUSES",
    "ExtendedJacobian",
    "ExtendedJacobianNewton",
    "GradientProjection",
    "PseudoInverse",
    "StepResult",
]
