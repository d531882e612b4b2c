"""The ``qp`` preset: one weighted level (tracking, posture, potential) under dampers and limits.

Per sample (shared THEORY §4), with Δq [rad] the decision variable, a one-level
:class:`qpik.problem.Problem` of

    min  ½‖J Δq − e‖²_W + ½ λ‖Δq‖² + ½ w_p‖Δq − k_p (q_ref ⊖ q)‖²  (+ ½ w_g‖Δq + κ_g ∇g‖², optional)
    s.t. −nᵢᵀJᵢ Δq ≤ ξ (dᵢ − d_s)/(d_infl − d_s) − nᵢᵀ v_obs,i dt     for every link × obstacle pair
         q_min ⊖ q ≤ Δq ≤ q_max ⊖ q ;  |Δq| ≤ q̇_max dt

e = x_ref − x (closed loop, the paper's δx of eq. 2.1), J the end-effector task's Jacobian, W =
diag(weights), q_ref the scenario's q0. The dampers act on all links of the arm (the scenario's link
model), not only on control points. Relaxation when the hard rows cannot all hold:
:mod:`qpik.problem.weighted`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from qpik.constraints import Constraint, JointPositionLimits, VelocityDamper, VelocityLimits, check_obstacles
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.exceptions import InputError
from qpik.planar import check_kinematics
from qpik.presets.base import Controller
from qpik.problem import Level, Problem
from qpik.solvers import check_solver
from qpik.state import KinematicState
from qpik.tasks import DistancePotentialTask, FrameTask, PostureTask, Task
from qpik.tasks.base import check_weight

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QPParams:
    """Parameters of the QP controllers (names as in the JSON's params).

    Attributes:
        d_s: safety distance [m]: no link comes closer to an obstacle (to first order per sample).
        d_infl: influence distance [m]: pairs closer than this get a damper row.
        xi: ξ, the damper's largest approach per sample at d = d_infl [m per sample]; 0 < ξ ≤ d_infl − d_s.
        d_s_self: safety distance of the robot's self pairs [m] (convex hulls of neighbouring links often
            sit a few millimetres apart, so it is smaller than d_s by default).
        damping: λ, weight of ½‖Δq‖² [m²/rad²] (keeps the problem strictly convex).
        weights: task row weights W (empty: all 1) [1].
        posture: w_p, weight of the posture term [m²/rad²] (0: off).
        posture_gain: k_p, fraction of the posture error q_ref ⊖ q corrected per sample [1].
        potential: w_g, weight of the term that follows −κ_g ∇g of the EJM objective (0: off; needs
            qpik.potentials).
        potential_gain: κ_g [rad² per unit of g].
        feed_forward: subtract the obstacles' own motion nᵀ v_obs dt in the dampers.
        joint_limits: include joint position limits.
        velocity_limits: include velocity limits.
        velocity_scale: fraction of the URDF's q̇_max allowed [1].
        slack_weight: ρ, weight of ½‖w‖² on slacks when constraints must be relaxed [1/m²].
        kinematics: "auto" (the fused planar evaluator of :mod:`qpik.planar` when it applies: a
            planar chain, an xy task, circles, no potential term), "planar" (required) or "pinocchio"
            (always the general path). Both paths give the same Δq up to rounding.
    """

    d_s: float = 0.05
    d_infl: float = 0.3
    xi: float = 0.25
    d_s_self: float = SELF_SAFETY_DISTANCE
    damping: float = 1e-3
    weights: tuple[float, ...] = ()
    posture: float = 0.0
    posture_gain: float = 0.1
    potential: float = 0.0
    potential_gain: float = 0.01
    feed_forward: bool = True
    joint_limits: bool = True
    velocity_limits: bool = True
    velocity_scale: float = 1.0
    slack_weight: float = 1e6
    kinematics: str = "auto"

    def validate(self) -> None:
        check_kinematics(self.kinematics)
        if not (self.d_s >= 0 and self.d_infl > self.d_s):
            raise InputError(f"need 0 ≤ d_s < d_infl [m], got d_s={self.d_s}, d_infl={self.d_infl}")
        if not (0 < self.xi <= self.d_infl - self.d_s + 1e-12):
            raise InputError(f"xi must be in (0, d_infl - d_s] = (0, {self.d_infl - self.d_s:g}] m, got {self.xi}")
        for name in ("damping", "posture", "posture_gain", "potential", "potential_gain"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.damping == 0 and self.posture == 0:
            log.debug("damping = 0: the QP may be only semidefinite")
        if any(w <= 0 for w in self.weights):
            raise InputError(f"weights must be positive, got {list(self.weights)}")
        if not self.slack_weight > 0:
            raise InputError(f"slack_weight must be > 0, got {self.slack_weight}")
        if not self.velocity_scale > 0:
            raise InputError(f"velocity_scale must be > 0, got {self.velocity_scale}")


def scene_damper(scenario: Any, p: QPParams) -> VelocityDamper:
    """The dampers of every link × obstacle pair of the scenario (its own link model)."""
    check_obstacles(list(scenario.obstacles), f"scenario {scenario.name!r}")  # distinct names: rows named by them
    return VelocityDamper(
        scenario.robot, d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, feed_forward=p.feed_forward, d_s_self=p.d_s_self,
        distances=scenario.link_distances(),
    )  # fmt: skip


def scene_limits(scenario: Any, p: QPParams) -> list[Constraint]:
    """The joint position and velocity limits the parameters ask for."""
    out: list[Constraint] = []
    if p.joint_limits:
        out.append(JointPositionLimits(scenario.robot))
    if p.velocity_limits:
        out.append(VelocityLimits(scenario.robot, p.velocity_scale))
    return out


def scene_potential(scenario: Any, step: float, weight: float = 1.0) -> DistancePotentialTask:
    """The descent of the EJM objective over the scenario's control points."""
    if not scenario.control_points or not scenario.obstacles:
        raise InputError(f"potential > 0 needs control points and obstacles; scenario {scenario.name!r} lacks them")
    return DistancePotentialTask(scenario.robot, scenario.control_points, scenario.obstacles, step, weight)


def set_weights(task: FrameTask, weights: tuple[float, ...]) -> None:
    """The end-effector task's row weights from the ``weights`` parameter (empty: all 1)."""
    if not weights:
        return
    if len(weights) != task.dim:
        raise InputError(f"weights needs {task.dim} entries (one per task row of {task.name}), got {len(weights)}")
    task.weight = check_weight(weights, task.dim, task.name)


def make_problem(levels: list[Level], scenario: Any, p: QPParams, solver: str) -> Problem:
    """The problem of a preset, with ``kinematics`` deciding whether the fused planar evaluator may run.

    The presets keep first-order priorities (``priority_tolerance=None``): their published runs and step
    times are those of the plain cascade; a Problem built by hand checks the higher levels at q ⊕ Δq.
    """
    check_kinematics(p.kinematics)
    problem = Problem(
        scenario.robot, levels, solver=solver, damping=p.damping, slack_weight=p.slack_weight, priority_tolerance=None
    )
    problem.fuse = p.kinematics != "pinocchio"
    problem.require_fused = p.kinematics == "planar"
    if problem.require_fused:  # lay out at q0 now, so that a refused planar path is a construction error
        start = scenario.task()
        for level in levels:
            for task in level.tasks:
                if isinstance(task, FrameTask) and task.target_position is None:
                    task.set_target(position=start.target_position, rotation=start.target_rotation)
        problem.prepare(KinematicState(scenario.robot, scenario.q0), scenario.dt)
    return problem


class QPController(Controller):
    """One weighted QP per sample (module doc)."""

    name = "qp"
    Params = QPParams
    uses_solver = True
    follows_paths = True

    def build(self) -> Problem:
        level = self.scene_level()
        return make_problem([level], self.scenario, self.params, check_solver(self.solver_name))

    def scene_level(self) -> Level:
        """The one level of the scene: tracking (and posture, potential) under the dampers and limits."""
        sc, p = self.scenario, self.params
        self.solver_name = check_solver(self.solver_name)
        set_weights(self.task, p.weights)
        tasks: list[Task] = [self.tracking]
        if p.posture > 0:
            tasks.append(PostureTask(sc.robot, sc.q0, weight=p.posture, gain=p.posture_gain))
        if p.potential > 0:
            tasks.append(scene_potential(sc, p.potential_gain, p.potential))
        self.damper = scene_damper(sc, p)
        return Level(tasks=tasks, constraints=[self.damper, *scene_limits(sc, p)])

    def set_obstacles(self, obstacles) -> None:
        """Obstacles moved: the dampers (and a potential task) follow."""
        problem = self.method
        if not hasattr(problem, "levels"):  # pragma: no cover - build returns a Problem
            raise TypeError("the qp preset steps a Problem")
        for level in problem.levels:
            for term in (*level.tasks, *level.constraints):
                setter = getattr(term, "set_obstacles", None)
                if setter is not None:
                    setter(obstacles)
