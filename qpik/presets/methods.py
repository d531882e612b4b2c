"""The presets of the paper's methods: ``pinv``, ``gpm``, ``ejm`` and ``ejm-newton`` on a scenario.

Each builds the core method of :mod:`qpik.controllers` from the scenario's end-effector task, its
obstacles, its link model (``scenario.link_distances()``: the collision bodies by coal on the 3D
scenes, the link segments on the planar arm) and, for the fixed control-point form, its control
points (the paper's J3 and J4), with the named parameters.

Where GPM and EJM avoid: ``avoid`` (gpm) and ``objective`` (ejm, ejm-newton) "auto" resolve here to the
scene's fixed control points ("points", the paper's form) when the run names control points
(``control_points=...``) or the scene is planar (the paper's arm: its task lives in the plane), and to
the links' closest points ("links") on every 3D scene, so that a 3D scene with obstacles never runs
them blind; the run's JSON shows the form that ran.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from qpik.controllers.base import params_dict
from qpik.controllers.ejm import (
    EJMNewtonParams,
    EJMParams,
    ExtendedJacobian,
    ExtendedJacobianNewton,
)
from qpik.controllers.gpm import GPMParams, GradientProjection, resolve_avoid
from qpik.controllers.pinv import PinvParams, PseudoInverse
from qpik.presets.base import Controller


def _kwargs(params: object) -> dict:
    """The parameters as keyword arguments of the core method (tuples kept)."""
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in params_dict(params).items()}


def scene_avoid(value: str, controller: Controller) -> str:
    """ "points" or "links" for a preset's ``avoid`` (or ``objective``) "auto": the fixed control points when the
    run names some or the scene is planar, else the links' closest points (module doc); other values as given."""
    named = bool(getattr(controller.params, "control_points", ()))
    return resolve_avoid(value, named or controller.scenario.planar)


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
        p = self.params = dataclasses.replace(self.params, avoid=scene_avoid(self.params.avoid, self))
        points = sc.control_points if p.avoid == "points" else ()
        distances = sc.link_distances() if p.avoid == "links" or p.d_s is not None else None
        return GradientProjection(self.robot, self.task, sc.obstacles, points, distances, **_kwargs(p))


class EJMController(Controller):
    """The Extended Jacobian Method, transpose iteration: :class:`qpik.controllers.ExtendedJacobian`."""

    name = "ejm"
    Params: ClassVar[type] = EJMParams
    #: the core class this preset builds
    core: ClassVar[type[ExtendedJacobian] | type[ExtendedJacobianNewton]] = ExtendedJacobian

    def build(self) -> ExtendedJacobian | ExtendedJacobianNewton:
        sc = self.scenario
        objective = self.params.objective
        p = self.params = dataclasses.replace(
            self.params, objective=objective if objective == "segments" else scene_avoid(objective, self)
        )
        points = sc.control_points if p.objective == "points" else ()
        distances = sc.link_distances() if p.objective == "links" or p.d_s is not None else None
        return self.core(self.robot, self.task, sc.obstacles, points, sc.links, distances, **_kwargs(p))


class EJMNewtonController(EJMController):
    """The Extended Jacobian Method, Newton steps: :class:`qpik.controllers.ExtendedJacobianNewton`."""

    name = "ejm-newton"
    Params = EJMNewtonParams
    core = ExtendedJacobianNewton
