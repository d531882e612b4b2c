"""Problem: levels of tasks and constraints, laid out once, solved once per control cycle.

    problem = Problem(robot, levels=[Level(tasks=[hand, posture], constraints=[avoid, *limits])])
    result = problem.solve(state, dt)          # StepResult: dq [rad], status, conflicts, residuals

One level is the weighted QP of :mod:`qpik.problem.weighted`; two or more are the strict cascade of
:mod:`qpik.problem.cascade`, with inequalities at any level. The layout (sizes, buffers, the persistent
solver workspaces) is made at the first solve, when every constraint has said how many rows of which
kind it gives; it is made again only when a resizable constraint (a damper whose obstacles were added or
removed) changes its row count. :meth:`Problem.inspect` returns what a level hands the solver. Tasks
that own variables beside Δq (a path's progress) are laid out by :mod:`qpik.problem.aux`; their values
come back in ``StepResult.aux``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qpik.constraints.base import Constraint, Equality
from qpik.exceptions import InputError
from qpik.problem.aux import aux_sources, aux_tasks, padded_levels, padded_sources
from qpik.problem.cascade import Cascade, LevelQP
from qpik.problem.level import Level
from qpik.problem.terms import LevelTerms
from qpik.problem.weighted import WeightedLevel
from qpik.result import StepResult
from qpik.robot import Robot
from qpik.solvers import check_solver
from qpik.state import KinematicState
from qpik.vecmath import all_finite

#: the default damping λ of a problem of one level (tasks converge as fast as the peers')
DAMPING_ONE_LEVEL = 1e-7
#: the default damping ε of each level of a cascade. Smaller ε lets a level's point sit where the frozen rows of
#: the levels above are nearly dependent, and daqp then calls a feasible lower level infeasible (the step keeps
#: the levels above): on the README's loop (400 samples, three levels) once at 1e-5, never at 1e-3 to 3e-5; on 8
#: Panda circles around a ball (3200 samples) 4 times at 1e-7, never at 1e-5 or 1e-3
DAMPING_CASCADE = 1e-3


class Problem:
    """Tasks and constraints in priority levels, for one robot.

    Args:
        robot: the robot every task and constraint is built for.
        levels: the levels, highest priority first (a single Level may be given as is).
        solver: the QP backend (:func:`qpik.solvers.installed_solvers`; default daqp).
        damping: λ (one level) or ε (each level of a cascade), the weight of ½‖Δq‖² that keeps each QP strictly
            convex [unit of the tasks' cost per rad²]; None: :data:`DAMPING_ONE_LEVEL` (1e-7) for one level,
            :data:`DAMPING_CASCADE` (1e-3) for a cascade. λ biases a step by λ/σ² of the error along a singular
            value σ of the tasks' Jacobian: negligible on an arm, so tasks converge in as few iterations as the
            peers' (``tests/test_peer_convergence.py``; 1e-3 took 4 steps where Pink takes 3). Raise it, or give
            the levels an error-scaled ``lm_damping``, for targets out of reach near singularities.
        slack_weight: ρ of the one-level relaxation, weight of ½‖s‖² on slacks [1/m²].
        priority_tolerance: τ, how much a lower level may worsen a higher level's true task error at
            q ⊕ Δq (its second-order effect; the cascade scales the lower level's step until it holds)
            [m or rad, the tasks' error units]; None: priorities to first order only. Cascade only.

    Raises:
        InputError: no level, a task or constraint of another robot, a task or constraint used twice,
            duplicate row names, or bad numbers.
        SolverNotAvailable, UnknownNameError: an unknown or missing backend.
    """

    def __init__(
        self,
        robot: Robot,
        levels: Sequence[Level] | Level,
        solver: str | None = None,
        damping: float | None = None,
        slack_weight: float = 1e6,
        priority_tolerance: float | None = 1e-4,
    ):
        if not isinstance(robot, Robot):
            raise InputError(f"Problem needs a qpik Robot first, got {type(robot).__name__}")
        if isinstance(levels, Level):
            levels = [levels]
        if not isinstance(levels, (list, tuple)) or not levels:
            raise InputError("Problem needs at least one Level: levels=[Level(tasks=[...], constraints=[...])]")
        for i, level in enumerate(levels):
            if not isinstance(level, Level):
                raise InputError(f"Problem levels must be Level objects; item {i} is {type(level).__name__}")
        if damping is None:
            damping = DAMPING_ONE_LEVEL if len(levels) == 1 else DAMPING_CASCADE
        for what, value in (("damping", damping), ("slack_weight", slack_weight)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise InputError(f"Problem {what} must be a finite number ≥ 0, got {value!r}")
        if not slack_weight > 0:
            raise InputError(f"Problem slack_weight must be > 0, got {slack_weight!r}")
        if priority_tolerance is not None and (
            isinstance(priority_tolerance, bool)
            or not isinstance(priority_tolerance, (int, float))
            or not (math.isfinite(priority_tolerance) and priority_tolerance >= 0)
        ):
            raise InputError(
                f"Problem priority_tolerance must be None or a finite number ≥ 0, got {priority_tolerance!r}"
            )
        self.robot = robot
        self.levels = tuple(levels)
        self.solver_name = check_solver(solver)
        self.damping = float(damping)
        self.slack_weight = float(slack_weight)
        self.priority_tolerance = None if priority_tolerance is None else float(priority_tolerance)
        self._check_terms()
        self._layout: WeightedLevel | Cascade | None = None
        self.fused = None
        self._reads_only_q = False
        self._model = robot.model
        self._resizable: list[tuple[Constraint, int]] = []
        #: each auxiliary task's slice of x = [Δq; a] (empty: x = Δq; qpik.problem.aux)
        self._aux: dict[str, slice] = {}
        self._counts: tuple[int, ...] = ()
        #: try the fused planar evaluator of qpik.planar at layout (False: every term evaluates itself)
        self.fuse = True
        #: refuse to solve when the fused planar evaluator does not apply (``kinematics="planar"``)
        self.require_fused = False

    # ----------------------------------------------------------------- checks
    def _check_terms(self) -> None:
        seen: dict[int, str] = {}
        names: dict[str, str] = {}
        for k, level in enumerate(self.levels):
            where = level.name or f"level {k + 1}"
            for term in (*level.tasks, *level.constraints):
                if id(term) in seen:
                    raise InputError(f"{term!r} appears twice ({seen[id(term)]} and {where}); give each place its own")
                seen[id(term)] = where
                other = getattr(term, "robot", None)
                if other is not None and isinstance(other, Robot) and other.model is not self.robot.model:
                    raise InputError(f"{term!r} in {where} was built for {other_robot(other, self.robot)}")
            for c in level.constraints:
                for n in c.names:
                    if n in names:
                        raise InputError(
                            f"row name {n!r} is used twice ({names[n]} and {where}); row names must be distinct"
                        )
                    names[n] = where

    def _row_counts(self) -> tuple[int, ...]:
        return tuple(len(c.names) for level in self.levels for c in level.constraints)

    # ----------------------------------------------------------------- layout
    def _lay_out(self, state: KinematicState, dt: float) -> WeightedLevel | Cascade:
        self._check_terms()
        levels, nx = self.levels, self.robot.nv
        self._aux = {}
        if aux_tasks(levels):  # x = [Δq; a]: the terms padded
            levels, self._aux, nx = padded_levels(levels, self.robot.nv)
        fused = fused_evaluator(self, state, dt, self.require_fused) if self.fuse else None
        sources = fused.sources if fused is not None else {}
        if fused is not None and self._aux:
            sources = padded_sources(levels, sources)
        elif self._aux:
            sources = aux_sources(levels)
        terms = [LevelTerms(level, k, nx, state, dt, sources) for k, level in enumerate(levels)]
        self._counts = self._row_counts()
        layout: WeightedLevel | Cascade
        if len(terms) == 1:
            weighted = WeightedLevel(terms[0], self.solver_name, self.damping, self.slack_weight)
            if fused is not None and not self._aux:  # over [Δq; a] the level assembles H and g itself
                weighted.fused = fused.weighted(terms[0], self.damping)
            layout = weighted
        else:
            layout = Cascade(terms, self.solver_name, self.damping, self.priority_tolerance)
        self.fused = fused
        self._reads_only_q = (
            fused is not None
            and all(
                id(t) in fused.sources or (type(t).__name__ == "PostureTask" and self.robot.vector_joints)
                for level in self.levels
                for t in level.tasks
            )
            and all(
                id(c) in fused.sources or any(isinstance(k, tuple) and id(c) in k for k in fused.sources)
                for level in self.levels
                for c in level.constraints
            )
        )
        return layout

    def _ready(self, state: KinematicState, dt: float) -> WeightedLevel | Cascade:
        """The layout for this solve (made at the first, and again when a resizable constraint resized)."""
        layout = self._layout
        if layout is not None and type(state) is KinematicState and state.model is self._model and 0 < dt < math.inf:
            for c, n in self._resizable:
                if len(c.names) != n:
                    break
            else:
                return layout
        if not isinstance(state, KinematicState):
            raise InputError(
                f"Problem.solve needs a KinematicState, got {type(state).__name__} (use KinematicState(robot, q))"
            )
        if state.robot.model is not self.robot.model:
            raise InputError(f"Problem.solve: the state is of {other_robot(state.robot, self.robot)}")
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            raise InputError(f"Problem.solve: dt must be a positive number of seconds, got {dt!r}")
        if layout is not None and any(len(c.names) != n for c, n in self._resizable):
            layout = None
        if layout is None:
            for level in self.levels:
                for c in level.constraints:
                    if self._counts and not getattr(c, "resizable", False):
                        counts = dict(
                            zip((id(x) for lv in self.levels for x in lv.constraints), self._counts, strict=True)
                        )
                        if counts.get(id(c)) != len(c.names):
                            raise InputError(
                                f"constraint {c!r} changed its row count from {counts.get(id(c))} to {len(c.names)}; "
                                "a constraint's row count is fixed for the life of a problem"
                            )
            layout = self._layout = self._lay_out(state, dt)
            self._resizable = [
                (c, len(c.names)) for level in self.levels for c in level.constraints if getattr(c, "resizable", False)
            ]
        return layout

    def prepare(self, state: KinematicState, dt: float) -> None:
        """Lay the problem out now, at ``state`` (otherwise the first solve does): sizes, buffers, solvers.

        Raises:
            InputError: a term that cannot be laid out (wrong shapes, no target, kinematics='planar' refused).
        """
        self._ready(state, dt)

    def reset(self, state: KinematicState | None = None) -> None:
        """Forget the warm starts (the next solve starts cold); ``state`` is not needed."""
        if self._layout is not None:
            self._layout.reset()

    # ----------------------------------------------------------------- solve
    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One control step at ``state`` for a sample of ``dt`` seconds: Δq [rad] and its status.

        A failed solve is a status (``failed`` with Δq = 0, or ``relaxed`` with the rows named), never an
        exception; an InputError is raised only for misuse (a state of another robot, a task without target,
        a term of the wrong shape).
        """
        layout = self._ready(state, dt)
        if self._reads_only_q:
            state.lazy = True  # every term reads q only: Pinocchio runs when someone reads the state's data
        if self.fused is not None and (self._aux or isinstance(layout, Cascade)):  # the terms read its sources
            self.fused.evaluate(state, dt)
        result = layout.solve(state, dt)
        if self._aux:
            x = result.dq
            aux = {name: x[rows] for name, rows in self._aux.items()}  # views of the solver's fresh x
            result = StepResult(x[: self.robot.nv], result.status, result.iterations, result.residuals,
                                result.conflicts, result.info, result.message, aux)  # fmt: skip
        dq = result.dq
        if not all_finite(dq):
            return StepResult(np.zeros(self.robot.nv), "failed", result.iterations, message=self._nonfinite(state, dt))
        if result.status == "failed" or any(c.startswith("level") for c in result.conflicts):
            reason = self._nonfinite(state, dt)  # a non-finite input is named, not blamed on the solver
            if not reason.startswith("the solver"):
                return StepResult(result.dq, result.status, result.iterations, result.residuals, result.conflicts,
                                  result.info, f"{reason} ({result.message})")  # fmt: skip
        return result

    def _nonfinite(self, state: KinematicState, dt: float) -> str:
        """Which task or constraint gave non-finite values (the reason of a non-finite Δq)."""
        for level in self.levels:
            for t in level.tasks:
                if not (np.all(np.isfinite(t.error(state))) and np.all(np.isfinite(t.jacobian(state)))):
                    return f"task {t.name!r} gives a non-finite error or Jacobian (its target?)"
            for c in level.constraints:
                v = c.evaluate(state, dt)
                arrays = (v.G, np.where(np.isinf(v.h), 0.0, v.h)) if hasattr(v, "G") else ()
                arrays = (v.A, v.b) if isinstance(v, Equality) else arrays
                if any(not np.all(np.isfinite(a)) for a in arrays):
                    return f"constraint {c!r} gives non-finite rows"
        return "the solver returned no finite Δq; Δq = 0"

    def inspect(self, state: KinematicState, dt: float, level: int = 0) -> LevelQP:
        """What level ``level`` (0-based) hands the QP solver at ``state`` (the levels above solved first).

        Args:
            level: the level's 0-based rank (0: the highest priority).

        Returns:
            A :class:`LevelQP` (H, g, rows A with lower ≤ A x ≤ upper, bounds lb ≤ x ≤ ub, row names).

        Raises:
            InputError: no such level.
        """
        if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level < len(self.levels):
            raise InputError(f"Problem.inspect: level must be an index in 0..{len(self.levels) - 1}, got {level!r}")
        layout = self._ready(state, dt)
        if self.fused is not None and (self._aux or isinstance(layout, Cascade)):
            self.fused.evaluate(state, dt)
        if isinstance(layout, Cascade):
            return layout.inspect(state, dt, level)
        H, g, G, h, lo, hi, _ = layout.rows(state, dt)
        t = layout.terms
        A, lower, upper = np.array(G), np.full(len(h), -np.inf), np.array(h)
        if t.n_ec:  # the equality rows after the inequalities, with lower = upper = b_eq
            A_eq, b_eq = t.equality_rows(state, dt)
            A, lower, upper = np.vstack((A, A_eq)), np.r_[lower, b_eq], np.r_[upper, b_eq]
        return LevelQP(0, H.copy(), g.copy(), A, lower, upper, np.array(lo), np.array(hi),
                       t.row_names + t.equality_names, self.robot.nv)  # fmt: skip


def other_robot(other: Robot, robot: Robot) -> str:
    """'robot X, not this problem's robot Y', saying so when X and Y are two loads of one robot description."""
    if other.name == robot.name:
        return (
            f"another Robot object named {other.name!r} (two loads of one robot description); build the problem, "
            "its terms and its states from the same Robot"
        )
    return f"robot {other.name!r}, not this problem's robot {robot.name!r}"


def fused_evaluator(problem: Problem, state: KinematicState, dt: float, required: bool = False):
    """The planar chain's fused evaluator of the problem's terms, or None where it does not apply
    (InputError saying why when ``required``)."""
    from qpik.planar import PlanarFused  # the planar kernel only when a problem may use it

    return PlanarFused.build(problem, state, dt, required)
