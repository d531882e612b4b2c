"""Link-closest control points: where each robot body is closest to each obstacle, for GPM and EJM.

The paper's methods act on fixed control points (the joints J3 and J4 of its planar arm). On an arm in
3D their classic form (Maciejewski & Klein 1985 for GPM; the extended Jacobian with the same distance
objective) puts the avoidance point where each link is closest to each obstacle. A distance model (the
link segments, analytically, or the collision bodies, by coal: :mod:`qpik.distances`,
:mod:`qpik.collision`) gives for every robot-body × obstacle pair j the signed distance d_j [m], the
witness point p_j on the body and the unit normal n_j from the obstacle to it, and the distance row

    ∇d_j = n_jᵀ J(p_j)        (1×nv, [m/rad])

with J(p_j) the Jacobian of the witness point taken as fixed to its body at this configuration. The
point moves along the body as the arm moves, but by the envelope theorem that slide does not change d
to first order, so this row is the gradient of d at the moving witness point.

Pairs come obstacle pairs first, then the model's self pairs (body × body, when it has them: coal with
an SRDF); the potential and the objective read the obstacle pairs, the safety filter
(:mod:`qpik.controllers.safety`) all of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.constraints.damper import _distance_model, _RoundPairs
from qpik.exceptions import InputError
from qpik.geometry import Obstacle
from qpik.robot import Robot
from qpik.state import KinematicState

__all__ = ["ClosestPoints", "PairDistances", "link_distance_model"]

#: an activation distance beyond any scene [m]: every pair measured exactly (a coal model refuses +inf)
EVERY_PAIR = 1e6


@dataclass(frozen=True)
class PairDistances:
    """Distances and rows of every pair at one configuration (obstacle pairs first, then self pairs).

    Attributes:
        d: signed distances (P,) [m].
        rows: distance gradients ∇d_j = n_jᵀJ(p_j) (P, nv) [m/rad] (zero for pairs the model's broadphase
            left out, whose d is then a lower bound beyond its activation distance).
        obstacle_pairs: how many of the P pairs are robot-body × obstacle pairs (the first ones).
    """

    d: np.ndarray
    rows: np.ndarray
    obstacle_pairs: int

    @property
    def obstacle_d(self) -> np.ndarray:
        """Distances of the obstacle pairs [m]."""
        return self.d[: self.obstacle_pairs]

    @property
    def obstacle_rows(self) -> np.ndarray:
        """Rows of the obstacle pairs [m/rad]."""
        return self.rows[: self.obstacle_pairs]


def link_distance_model(robot: Robot, obstacles: Sequence[Obstacle]) -> Any:
    """The default link model of an arm: coal on its collision bodies when it has them, else its link segments
    (:func:`qpik.distances.link_segments`) measured analytically.

    Args:
        robot: the arm.
        obstacles: the obstacles (a list of :mod:`qpik.geometry` shapes with distinct names).

    Raises:
        InputError: a robot with neither collision geometry nor link segments.
    """
    return _distance_model(robot, list(obstacles), False, None, None)


class ClosestPoints:
    """The link-closest points of a distance model (module doc), evaluated for the potential methods.

    Args:
        robot: the robot the model measures.
        model: a distance model (``evaluate(state, with_rows) -> DistanceSet``, ``set_obstacles``,
            ``obstacles``; a coal model may have ``self_pairs`` and an ``activation_distance``).
        reach: the largest distance at which a pair must be measured exactly [m] (the potential's ρ0, or
            +inf for an objective over every pair): a coal model's broadphase threshold is raised to it.

    Raises:
        InputError: a reach that is not a positive number.
    """

    def __init__(self, robot: Robot, model: Any, reach: float):
        if isinstance(reach, bool) or not (isinstance(reach, (int, float)) and reach >= 0):
            raise InputError(f"ClosestPoints: reach must be a distance ≥ 0 [m] (or inf), got {reach!r}")
        self.model = model
        activation = getattr(model, "activation_distance", None)
        if isinstance(activation, (int, float)) and activation < reach:
            model.activation_distance = float(min(reach, EVERY_PAIR))
        self._pin_model = robot.model
        self._round = _RoundPairs(model, robot.model) if _RoundPairs.applicable(model) else None
        self._count()

    def obstacle_only(self) -> ClosestPoints:
        """The same robot bodies and obstacles without the self pairs, every pair measured exactly (an objective
        summed over the obstacle pairs, evaluated many times per step, need not measure the self pairs); this
        model itself when it has none.

        A coal model is rebuilt on the bodies its obstacle pairs name ("body/obstacle", obstacle-major).
        """
        if not self.self_pairs:
            return self
        from qpik.collision import CoalDistanceModel

        model = self.model
        obstacles = list(model.obstacles)
        per_obstacle = self.obstacle_pairs // max(len(obstacles), 1)
        first = obstacles[0].name
        bodies = [name[: -len(first) - 1] for name in model.names[:per_obstacle]]
        tolerance = getattr(model, "gjk_tolerance", 1e-9)
        alone = CoalDistanceModel(model.robot, obstacles, bodies, EVERY_PAIR, gjk_tolerance=tolerance)
        return ClosestPoints(model.robot, alone, math.inf)

    def _count(self) -> None:
        names = getattr(self.model, "names", None)
        total = len(names) if names is not None else len(self.model.body_names) * len(self.model.obstacles)
        self.self_pairs = len(getattr(self.model, "self_pairs", ()))
        self.pair_count = total
        self.obstacle_pairs = total - self.self_pairs

    @property
    def obstacles(self) -> list[Obstacle]:
        """The obstacles measured."""
        return list(self.model.obstacles)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Obstacles moved (or changed: the pairs follow).

        Args:
            obstacles: the obstacles, moved or replaced (a list of `qpik.geometry` obstacles with distinct names).
        """
        self.model.set_obstacles(list(obstacles))
        applicable = _RoundPairs.applicable(self.model)
        if self._round is not None and applicable:
            self._round.set_obstacles(self.model.obstacles)
        else:
            self._round = _RoundPairs(self.model, self._pin_model) if applicable else None
        self._count()

    def evaluate(self, state: KinematicState) -> PairDistances:
        """d and ∇d of every pair at ``state`` (its kinematics and joint Jacobians up to date).

        Round obstacles on link segments run the dampers' vectorised pairs (compiled when the distance
        kernel is built); anything else the model's ``evaluate`` (one witness point per pair).
        """
        if self._round is not None:
            d, _, rows = self._round.evaluate(state, fresh=False)
            return PairDistances(d, rows, self.obstacle_pairs)
        ds = self.model.evaluate(state, with_rows=True)
        return PairDistances(ds.d, ds.rows, self.obstacle_pairs)
