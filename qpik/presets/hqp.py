"""The ``hqp`` preset: strict priority levels named by words, solved by the cascade of qpik.problem.

Kanoun, Lamiraux & Wieber 2011 (shared THEORY §4); the cascade itself is :mod:`qpik.problem.cascade`.
A level is a "+"-joined set of items; ``levels`` is their ordered list (any number ≥ 2):

- ``dampers``: the velocity dampers of every link × obstacle pair ([m] per sample, qpik.constraints);
- ``limits`` (= ``joint_limits`` + ``velocity_limits``): the joint position and velocity boxes [rad];
- ``tracking``: the end-effector task J Δq = e [m];
- ``posture``: Δq = k_p (q_ref ⊖ q) [rad] (q_ref = the scenario's q0);
- ``potential``: Δq = −κ_g ∇g, the EJM objective's descent.

Default stack: ``dampers+limits``, ``tracking``, ``posture``. Residuals of every level are in
``StepResult.residuals`` and ``info['residual_level1']``, …; level-1 rows that needed a slack, or were
violated at the state, are named in ``StepResult.conflicts`` with status "relaxed".
"""

from __future__ import annotations

from dataclasses import dataclass

from qpik.constraints import Constraint, JointPositionLimits, VelocityLimits
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.exceptions import InputError, UnknownNameError
from qpik.presets.base import Controller
from qpik.presets.qp import QPController, QPParams, make_problem, scene_damper, scene_potential, set_weights
from qpik.problem import Level, Problem
from qpik.solvers import check_solver
from qpik.tasks import PostureTask, Task

LEVEL_ITEMS = ("dampers", "limits", "joint_limits", "velocity_limits", "tracking", "posture", "potential")


@dataclass(frozen=True)
class HQPParams:
    """Parameters of the cascade (names as in the JSON's params).

    Attributes:
        d_s, d_infl, xi, d_s_self, feed_forward: the dampers (see QPParams) [m], [m], [m per sample], [m].
        damping: ε, weight of ½‖Δq‖² in the task levels [per rad²].
        weights: task row weights (empty: all 1) [1].
        posture_gain: k_p, fraction of q_ref ⊖ q corrected per sample by the posture level [1].
        potential_gain: κ_g of the potential level [rad² per unit of g].
        velocity_scale: fraction of the URDF's q̇_max allowed [1].
        kinematics: "auto", "planar" or "pinocchio" (see QPParams).
        levels: ordered levels, highest priority first; each a "+"-joined set of LEVEL_ITEMS.
    """

    d_s: float = 0.05
    d_infl: float = 0.3
    xi: float = 0.25
    d_s_self: float = SELF_SAFETY_DISTANCE
    damping: float = 1e-3
    weights: tuple[float, ...] = ()
    posture_gain: float = 0.05
    potential_gain: float = 0.01
    feed_forward: bool = True
    velocity_scale: float = 1.0
    kinematics: str = "auto"
    levels: tuple[str, ...] = ("dampers+limits", "tracking", "posture")

    def validate(self) -> None:
        QPParams(
            d_s=self.d_s,
            d_infl=self.d_infl,
            xi=self.xi,
            d_s_self=self.d_s_self,
            damping=self.damping,
            weights=self.weights,
            posture_gain=self.posture_gain,
            potential_gain=self.potential_gain,
            velocity_scale=self.velocity_scale,
            kinematics=self.kinematics,
        ).validate()
        if len(self.levels) < 2:
            raise InputError(f"levels needs at least 2 levels, got {list(self.levels)}")
        seen: set[str] = set()
        for level in self.levels:
            items = [i.strip() for i in level.split("+") if i.strip()]
            if not items:
                raise InputError(f"empty level in {list(self.levels)}")
            for item in items:
                if item not in LEVEL_ITEMS:
                    raise UnknownNameError("HQP level item", item, LEVEL_ITEMS)
                expanded = ("joint_limits", "velocity_limits") if item == "limits" else (item,)
                for e in expanded:
                    if e in seen:
                        raise InputError(f"{e!r} appears in more than one level of {list(self.levels)}")
                    seen.add(e)


def parse_levels(levels: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Levels as tuples of items, with ``limits`` expanded."""
    out = []
    for level in levels:
        items: list[str] = []
        for item in (i.strip() for i in level.split("+") if i.strip()):
            items.extend(("joint_limits", "velocity_limits") if item == "limits" else (item,))
        out.append(tuple(items))
    return out


class HQPController(Controller):
    """Strict priorities by the cascade of qpik.problem (module doc)."""

    name = "hqp"
    Params = HQPParams
    uses_solver = True
    follows_paths = True

    def build(self) -> Problem:
        sc, p = self.scenario, self.params
        self.solver_name = check_solver(self.solver_name)
        set_weights(self.task, p.weights)
        qp = QPParams(d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, d_s_self=p.d_s_self, feed_forward=p.feed_forward)
        levels = []
        for k, items in enumerate(parse_levels(p.levels)):
            tasks: list[Task] = []
            constraints: list[Constraint] = []
            for item in items:
                if item == "dampers":
                    self.damper = scene_damper(sc, qp)
                    constraints.append(self.damper)
                elif item == "joint_limits":
                    constraints.append(JointPositionLimits(sc.robot))
                elif item == "velocity_limits":
                    constraints.append(VelocityLimits(sc.robot, p.velocity_scale))
                elif item == "tracking":
                    tasks.append(self.tracking)
                elif item == "posture":
                    tasks.append(PostureTask(sc.robot, sc.q0, gain=p.posture_gain))
                else:
                    tasks.append(scene_potential(sc, p.potential_gain))
            levels.append(Level(tasks=tasks, constraints=constraints, name=f"level {k + 1} ({'+'.join(items)})"))
        return make_problem(levels, sc, qp_with(p), self.solver_name)

    set_obstacles = QPController.set_obstacles


def qp_with(p: HQPParams) -> QPParams:
    """The QPParams that :func:`make_problem` reads (damping, kinematics)."""
    return QPParams(damping=p.damping, kinematics=p.kinematics)
