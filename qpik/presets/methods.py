"""The presets of the paper's methods: ``pinv``, ``gpm``, ``ejm`` and ``ejm-newton`` on a scenario.

Each builds the core method of :mod:`qpik.controllers` from the scenario's end-effector task, its
obstacles, its control points (the paper's J3 and J4) and its link segments, with the named parameters.
"""

from __future__ import annotations

from typing import ClassVar

from qpik.controllers.base import params_dict
from qpik.controllers.ejm import (
    EJMNewtonParams,
    EJMParams,
    ExtendedJacobian,
    ExtendedJacobianNewton,
)
from qpik.controllers.gpm import GPMParams, GradientProjection
from qpik.controllers.pinv import PinvParams, PseudoInverse
from qpik.presets.base import Controller


def _kwargs(params: object) -> dict:
    """The parameters as keyword arguments of the core method (tuples kept)."""
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in params_dict(params).items()}


class PinvController(Controller):
    """δθ = J⁺ δx (no avoidance): :class:`qpik.controllers.PseudoInverse`."""

    name = "pinv"
    Params = PinvParams

    def build(self) -> PseudoInverse:
        return PseudoInverse(self.robot, self.task, **_kwargs(self.params))


class GPMController(Controller):
    """The Gradient Projection Method: :class:`qpik.controllers.GradientProjection`."""

    name = "gpm"
    Params = GPMParams

    def build(self) -> GradientProjection:
        sc = self.scenario
        return GradientProjection(self.robot, self.task, sc.obstacles, sc.control_points, **_kwargs(self.params))


class EJMController(Controller):
    """The Extended Jacobian Method, transpose iteration: :class:`qpik.controllers.ExtendedJacobian`."""

    name = "ejm"
    Params: ClassVar[type] = EJMParams
    #: the core class this preset builds
    core: ClassVar[type[ExtendedJacobian] | type[ExtendedJacobianNewton]] = ExtendedJacobian

    def build(self) -> ExtendedJacobian | ExtendedJacobianNewton:
        sc = self.scenario
        return self.core(self.robot, self.task, sc.obstacles, sc.control_points, sc.links, **_kwargs(self.params))


class EJMNewtonController(EJMController):
    """The Extended Jacobian Method, Newton steps: :class:`qpik.controllers.ExtendedJacobianNewton`."""

    name = "ejm-newton"
    Params = EJMNewtonParams
    core = ExtendedJacobianNewton
