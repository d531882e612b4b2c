"""HorizonProblem: a receding-horizon QP over one level's tasks and constraints (model-predictive control).

The one-step problem (:mod:`qpik.problem.weighted`) decides this cycle's Δq alone. The horizon problem decides
the next N steps u_0 … u_{N−1} [rad] together and sends u_0; the next cycle solves again from the state
reached (one QP per cycle, the plan carried over: a real-time iteration).

**Stages.** Stage 0 is this cycle's step (one sample, towards sample k); stage s ≥ 1 is a step of S = ``stride``
samples, towards sample k + sS, taken from the predicted state q_s = q ⊕ u_0 ⊕ … ⊕ u_{s−1} (q_0 = q): the
one-step problem of that sample with a sample time of S dt (the same tasks, their targets set by
``preview(sS)``; the same constraints; obstacles moved by their velocity to the stage's start). The horizon
spans 1 + (N − 1) S samples. Stage s's terms are evaluated at a linearisation point q̂_s (the previous plan
shifted by one sample, its last step repeated) and followed to first order in the deviation

    p_s = q_s ⊖ q̂_s ≈ o_s + u_0 + … + u_{s−1},      o_s = q ⊖ q̂_s      [rad]

- a task (e = x* − x(q), J = ∂x/∂q, gain k, weight W: the :class:`qpik.tasks.Task` contract, so that
  e(q̂ ⊕ p) ≈ ê − Ĵ p): the stage's residual J u_s − k e(q_s) is Ĵ (u_s + k p_s) − k ê;
- an inequality G u ≤ h(q) whose right side moves as h(q̂ ⊕ p) ≈ ĥ − γ ⊙ (Ĝ p) (the constraint's ``state_gain``
  γ: the damper's ξ/(d_infl − d_s), since h = γ (d − d_s) and ∂d/∂q = −G; 0 where a constraint gives none, its
  rows then taken at q̂ as they are): Ĝ (u_s + γ ⊙ p_s) ≤ ĥ row by row;
- a box lower(q) ≤ u ≤ upper(q) with lower(q̂ ⊕ p) ≈ l̂ − β p (``state_gain`` β: 1 for joint position limits,
  0 for velocity limits): l̂ ≤ u_s + β p_s ≤ û.

Stage 0 is the one-step problem itself (q̂_0 = q, p_0 = 0: its H, g, rows and box, from the same layout as a
:class:`qpik.problem.Problem` of this level), so with N = 1 the step is the one-step problem's. A damper at a
stage of S samples keeps its per-step gain γ (a slower approach than S one-sample steps: the plan keeps more
margin than the controller will need; only u_0 is sent, under the one-step rows).

**The QP** (condensed: the states eliminated, u = [u_0; …; u_{N−1}] the N nv variables):

    min  ½ Σ_s ω_s Σ_t ‖W_t^{1/2} (Ĵ_t,s (u_s + k_t p_s) − k_t ê_t,s)‖² + ½ λ Σ_s ‖u_s‖²
    s.t. every stage's rows and boxes, as above

with ω_0 = 1, ω_s = ``stage_weight`` for 0 < s < N − 1 and ω_{N−1} = ``terminal_weight``. Writing stage s's
residual A_s u_s + B_s Σ_{j<s} u_j + c_s (A_s = √ω W^{1/2} Ĵ stacked over the tasks, B_s = k ⊙ A_s,
c_s = B_s o_s − b_s), the Hessian is block-structured: with P_s = A_sᵀA_s, Q_s = B_sᵀA_s, R_s = B_sᵀB_s and
T_a = Σ_{s>a} R_s,

    H_aa = P_a + λI + T_a,      H_ab = Q_b + T_b  (a < b),      g_a = A_aᵀc_a + Σ_{s>a} B_sᵀc_s,

formed in O(N) small products; a stage's inequality rows span u_0 … u_s. Only the rows that can bind are
handed on: the dampers' active pairs (d < d_infl at the stage), the joint limits a stage can reach within the
velocity limits.

**Solving.** Stage 0's rows are hard; the later stages' rows are soft (a violation s costs ½ρ s², ρ =
``slack_weight``), so that a plan whose linearisation has gone stale (a predicted state inside an obstacle)
is pushed out rather than refused. DAQP (dense, exact, soft rows native; the default by measurement,
docs/qp.md), warm-started from the previous cycle's active set shifted by one sample (each row is known by
its stage and its index: the rows active at stage s + 1 last cycle start active at stage s; with S > 1, where
the stages move by 1/S of their length, those of stage s). Any other
backend goes through :func:`qpik.solvers.make_solver` with the rows padded to a fixed capacity, so that its
workspace persists (the later stages' rows hard there). When the horizon QP has no solution, the step is the
one-step problem's (with its relaxations), the plan is dropped, and ``info["horizon_fallback"]`` is 1.

**Relinearisation.** ``relinearise`` = R > 1 (with S = 1) keeps a middle stage's terms for up to R cycles
(shifted with the plan, its deviation o_s recomputed from the new state) instead of evaluating them again:
stages 0 and N − 1 are evaluated every cycle, about (N − 2)/R others.

The tasks' targets for a stage are set by ``preview(offset)``, offset = the samples past this cycle's
(``preview(0)``: this cycle's), before its terms are read; a number it returns multiplies that stage's tracking
weight (stages 1 … N − 1; e.g. 0 for a target known to be out of reach). Without a preview the current targets
hold over the horizon. After a solve the tasks hold the targets of ``preview(0)`` and the constraints their
values at the current state.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.problem.aux import aux_tasks
from qpik.problem.level import Level
from qpik.problem.problem import Problem
from qpik.problem.terms import LevelTerms
from qpik.problem.weighted import WeightedLevel
from qpik.result import StepResult
from qpik.robot import Robot
from qpik.solvers import BIG, DEFAULT_SOLVER, FEASIBILITY_TOLERANCE, QPSolver, make_solver
from qpik.state import KinematicState

log = logging.getLogger(__name__)

#: most stages of a horizon
MAX_HORIZON = 200
#: DAQP's sense bits (daqp's constants.h): the row starts in the working set, at its lower side; a soft row
_ACTIVE, _LOWER, _SOFT = 1, 2, 8
#: a row's code is (kind << 40) + (stage << 20) + index: kind 0 the variables' box, 1 the inequalities, 2 + j the
#: rows of the j-th Bounds that moves with the state
_STAGE = 1 << 20
#: the empty warm start: no codes, no sides
_NO_ACTIVE = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))


def _code(kind: int, stage: Any, index: Any) -> np.ndarray:
    """The codes of rows (module constants: kind, stage, index)."""
    code = (np.int64(kind) << 40) + (np.asarray(stage, dtype=np.int64) << 20) + np.asarray(index, dtype=np.int64)
    return code.reshape(-1)


def _count(value: Any, name: str, lowest: int, highest: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lowest <= value <= highest:
        raise InputError(f"HorizonProblem: {name} must be a whole number in [{lowest}, {highest}], got {value!r}")
    return int(value)


def _weight(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise InputError(f"HorizonProblem: {name} must be a finite number > 0, got {value!r}")
    return float(value)


def state_gain(term: Any, rows: int) -> np.ndarray:
    """How a constraint's right side moves with the state, per row (γ or β of the module doc; 0 when the
    constraint gives no ``state_gain``)."""
    value = getattr(term, "state_gain", 0.0)
    if callable(value):
        value = value()
    gain = np.asarray(value, dtype=float)
    if gain.ndim == 0:
        return np.full(rows, float(gain))
    if gain.shape != (rows,) or not np.all(np.isfinite(gain)):
        raise InputError(f"constraint {term!r}: state_gain must be a number or {rows} finite numbers")
    return gain.copy()


@dataclass(eq=False)
class StageRows:
    """A stage's inequality rows at their linearisation point (kept for up to ``relinearise`` cycles).

    Attributes:
        q: the point the rows were evaluated at (nq,).
        G, h: the rows (m, nv), (m,).
        age: cycles since they were evaluated.
    """

    q: np.ndarray
    G: np.ndarray
    h: np.ndarray
    age: int = 0


@dataclass(eq=False)
class Stage:
    """One stage's terms (stages 1 … N − 1; stage 0 is the one-step problem's).

    Attributes:
        q: the linearisation point q̂ of the tasks (nq,).
        A, b: the tasks' rows and gain · error at q̂ (r, nv), (r,).
        rows: the inequality rows (possibly evaluated at an earlier point, cycles ago).
        weight: the factor the preview gave the stage's tracking cost [1].
    """

    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    rows: StageRows
    weight: float = 1.0


class HorizonProblem:
    """A receding-horizon QP over one level's tasks and constraints (module doc).

    Args:
        robot: the robot every task and constraint is built for.
        level: the tasks and constraints (one :class:`Level`; tasks with auxiliary variables are refused).
        preview: ``preview(offset)`` sets the tasks' targets of the sample ``offset`` samples past this cycle's
            (0: this cycle's), e.g. from a path, and may return a factor of that stage's tracking weight; None:
            the targets set before the solve hold over the horizon.
        horizon: N, the stages planned, 1 … 200 [stages].
        stride: S, the samples of each stage after the first, 1 … 200 [samples].
        stage_weight: ω of the tracking cost at stages 1 … N − 2, relative to stage 0's [1].
        terminal_weight: ω of the last stage [1].
        relinearise: R, most cycles a stage's inequality rows are kept before they are evaluated again [cycles].
        solver: the QP backend (default daqp: native, warm-started from the shifted active set).
        damping: λ, weight of ½‖u_s‖² at every stage, > 0 [m²/rad²].
        slack_weight: ρ of the later stages' soft rows and of the one-step problem's relaxation [1/m²].

    Raises:
        InputError: bad numbers, a level with a task that owns auxiliary variables, or what
            :class:`Problem` refuses.
    """

    def __init__(
        self,
        robot: Robot,
        level: Level,
        preview: Callable[[int], float | None] | None = None,
        horizon: int = 8,
        stride: int = 4,
        stage_weight: float = 0.1,
        terminal_weight: float = 0.1,
        relinearise: int = 1,
        solver: str | None = None,
        damping: float = 1e-3,
        slack_weight: float = 1e6,
    ):
        if not isinstance(level, Level):
            raise InputError(f"HorizonProblem needs one Level, got {type(level).__name__}")
        if aux_tasks((level,)):
            raise InputError(
                "HorizonProblem: tasks with auxiliary variables (a PathTask's progress) are not planned over a "
                "horizon; use a FrameTask whose targets the preview sets"
            )
        if preview is not None and not callable(preview):
            raise InputError(f"HorizonProblem: preview must be callable as preview(offset), got {preview!r}")
        if isinstance(damping, bool) or not isinstance(damping, (int, float)) or not damping > 0:
            raise InputError(f"HorizonProblem: damping must be a number > 0, got {damping!r}")
        self.horizon = _count(horizon, "horizon", 1, MAX_HORIZON)
        self.stride = _count(stride, "stride", 1, MAX_HORIZON)
        self.relinearise = _count(relinearise, "relinearise", 1, 10_000)
        self.stage_weight = _weight(stage_weight, "stage_weight")
        self.terminal_weight = _weight(terminal_weight, "terminal_weight")
        #: the one-step problem of the same level: stage 0, and the step when the horizon QP fails
        self.one_step = Problem(
            robot, [level], solver=solver, damping=damping, slack_weight=slack_weight, priority_tolerance=None
        )
        self.robot, self.level, self.preview = robot, level, preview
        self.nv = robot.nv
        self.solver_name = self.one_step.solver_name
        self.damping = float(damping)
        self.slack_weight = float(slack_weight)
        self._layout_of: Any = None
        self._terms: LevelTerms | None = None
        self._solver: QPSolver | None = None
        self.reset()

    @property
    def levels(self) -> tuple[Level, ...]:
        """The one level (as a Problem's ``levels``)."""
        return (self.level,)

    @property
    def span(self) -> int:
        """Samples the horizon covers, 1 + (N − 1) S."""
        return 1 + (self.horizon - 1) * self.stride

    def reset(self, state: KinematicState | None = None) -> None:
        """Forget the plan, the kept stages and the warm start (the next solve starts cold)."""
        self.cycle = 0
        #: the last plan's states q_0 = q … q_N (N + 1, nq) at the starts of its stages and the end; None
        #: before the first solve and after a fallback
        self.plan: np.ndarray | None = None
        self._stages: list[Stage | None] = [None] * self.horizon
        self._active: tuple[np.ndarray, np.ndarray] = _NO_ACTIVE
        self.one_step.reset()

    # ----------------------------------------------------------------- layout
    def _lay_out(self, state: KinematicState, dt: float, one: WeightedLevel) -> None:
        # the dampers' faster variant for the stages: only the pairs that may lie within d_infl measured
        sources = {id(c): c.influence_rows for c in self.level.constraints if hasattr(c, "influence_rows")}
        terms = LevelTerms(self.level, 0, self.nv, state, dt, sources)
        if terms.equalities:
            raise InputError(
                "HorizonProblem: equality rows ("
                + ", ".join(repr(s.constraint) for s in terms.equalities)
                + ") are not planned over a horizon; put them in a Problem"
            )
        self._terms = terms
        self._layout_of = one
        self._states = [KinematicState(self.robot, state.q) for _ in range(self.horizon)]
        self._gamma = np.concatenate(
            [state_gain(s.constraint, s.rows.stop - s.rows.start) for s in terms.inequalities] or [np.zeros(0)]
        )
        self._beta = [float(state_gain(s.constraint, 1)[0]) for s in terms.bounds]
        self._stages = [None] * self.horizon
        self._active = _NO_ACTIVE
        self._solver = None

    def _ready(self, state: KinematicState, dt: float) -> WeightedLevel:
        one = self.one_step._ready(state, dt)
        if not isinstance(one, WeightedLevel):  # pragma: no cover - one level is always weighted
            raise InputError("HorizonProblem: the one-step problem must be one weighted level")
        if one is not self._layout_of:  # the first solve, or a resized constraint laid the problem out again
            self._lay_out(state, dt, one)
        return one

    def prepare(self, state: KinematicState, dt: float) -> None:
        """Lay the problem out now, at ``state`` (otherwise the first solve does)."""
        self._ready(state, dt)

    # ----------------------------------------------------------------- stages
    def _moving(self) -> list[tuple[Any, list]]:
        """The constraints whose obstacles move: (constraint, its obstacles now)."""
        out = []
        for c in self.level.constraints:
            obstacles = getattr(c, "obstacles", None)
            if obstacles and hasattr(c, "set_obstacles") and any(np.any(getattr(o, "velocity", 0)) for o in obstacles):
                out.append((c, list(obstacles)))
        return out

    def _evaluate(
        self, s: int, q: np.ndarray, dt: float, moving: list[tuple[Any, list]], rows: StageRows | None
    ) -> Stage:
        """Stage s's terms at q: its targets previewed, sample time S dt; its inequality rows ``rows`` when they are
        kept, else evaluated at q with the obstacles moved to the stage's start."""
        t = self._terms
        assert t is not None
        S = self.stride
        weight = self.preview(s * S) if self.preview is not None else None
        state = self._states[s]
        state.update(q)
        A, b = t.task_rows(state)
        if rows is None:
            start = 1 + (s - 1) * S  # samples from now to the stage's start
            for c, obstacles in moving:
                c.set_obstacles([o.moved(np.asarray(o.velocity) * dt * start) if np.any(o.velocity) else o
                                 for o in obstacles])  # fmt: skip
            G, h = t.inequality_rows(state, dt * S) if t.n_in else (np.zeros((0, self.nv)), np.zeros(0))
            rows = StageRows(np.array(q), np.array(G, dtype=float), np.array(h, dtype=float))
        return Stage(np.array(q), np.array(A, dtype=float), np.array(b, dtype=float), rows,
                     1.0 if weight is None else float(weight))  # fmt: skip

    def _shifted_plan(self, state: KinematicState) -> np.ndarray:
        """The linearisation points q̂_0 = q, q̂_1 … q̂_{N−1}: the last plan one sample on (its states
        interpolated at 1/S of a stage, its last step repeated), or q throughout before the first plan."""
        N, S, model = self.horizon, self.stride, self.robot.model
        points = np.empty((N, model.nq))
        points[0] = state.q
        plan = self.plan
        if plan is None:
            points[1:] = state.q
            return points
        extended = np.empty((N + 2, model.nq))
        extended[: N + 1] = plan
        extended[N + 1] = pin.integrate(model, plan[N], pin.difference(model, plan[N - 1], plan[N]))
        # new stage s ≥ 1 starts 1 + (s − 1) S samples from now: 2 + (s − 1) S samples after the last plan's
        # start, between its states s and s + 1 (stage 0 of the last plan lasted one sample)
        for s in range(1, N):
            a, b = extended[s], extended[s + 1]
            here = pin.interpolate(model, a, b, 1.0 / S) if S > 1 else b
            points[s] = pin.integrate(model, state.q, pin.difference(model, plan[1], here))
        return points

    def _linearise(self, state: KinematicState, dt: float) -> list[Stage]:
        """Stages 1 … N − 1 for this cycle, along the shifted plan: the tasks evaluated, the inequality
        rows kept (last cycle's stage s + 1 when S = 1, stage s when S > 1) until they are ``relinearise`` cycles
        old, the due ones evaluated."""
        N, R = self.horizon, self.relinearise
        points = self._shifted_plan(state)
        previous = [st.rows if st is not None else None for st in self._stages]
        kept: list[StageRows | None] = [None] * N
        if R > 1:
            kept = [*previous[1:], None] if self.stride == 1 else previous
        moving = self._moving()
        out: list[Stage] = []
        for s in range(1, N):
            rows = kept[s]
            if rows is not None:
                rows.age += 1
                if rows.age >= R:
                    rows = None
            stage = self._evaluate(s, points[s], dt, moving, rows)
            if rows is None and kept[s] is None and R > 1:  # stagger the ages, so that the stages fall due one by one
                stage.rows.age = (N - 1 - s) % R
            out.append(stage)
        for c, obstacles in moving:
            c.set_obstacles(obstacles)
        self._stages = [None, *out]
        return out

    # ----------------------------------------------------------------- solve
    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One cycle at ``state`` for samples of ``dt`` seconds: u_0 [rad] of the planned horizon.

        A failed horizon QP is never an exception: the step is then the one-step problem's (its status, its
        relaxations), with ``info["horizon_fallback"]`` = 1.
        """
        one = self._ready(state, dt)
        self._dt = dt
        stages = self._linearise(state, dt) if self.horizon > 1 else []
        if self.preview is not None:
            self.preview(0)
        H0, g0, G0, h0, lo0, hi0, outside = one.rows(state, dt)
        qp = self._assemble(state, stages, H0, g0, G0, h0, lo0, hi0)
        x, iterations = self._solve_qp(qp)
        self.cycle += 1
        info = {"horizon_fallback": 0.0, "horizon_rows": float(qp["m"])}
        if x is None:
            self.plan = None
            self._stages = [None] * self.horizon
            self._active = _NO_ACTIVE
            result = self.one_step.solve(state, dt)
            info = {**result.info, **info, "horizon_fallback": 1.0}
            message = f"horizon QP failed; the one-step problem's step ({result.message or result.status})"
            return StepResult(result.dq, result.status, result.iterations, result.residuals, result.conflicts,
                              info, message)  # fmt: skip
        u = x.reshape(self.horizon, self.nv)
        self._record_plan(state, u)
        dq = u[0].copy()
        m = len(h0)
        inside = outside or (m > 0 and min(h0.tolist()) < 0.0)
        if inside:
            conflicts = one.terms.violated_rows(h0 if m else None, outside, state, dt)
            if conflicts:
                message = "recovering: rows violated at the current state: " + ", ".join(conflicts)
                return StepResult(dq, "relaxed", iterations, conflicts=tuple(conflicts), info=info, message=message)
        return StepResult(dq, "ok", iterations, info=info)

    def _record_plan(self, state: KinematicState, u: np.ndarray) -> None:
        model = self.robot.model
        plan = np.empty((self.horizon + 1, model.nq))
        plan[0] = state.q
        for s in range(self.horizon):
            plan[s + 1] = pin.integrate(model, plan[s], u[s])
        self.plan = plan

    def _stage_weight(self, s: int) -> float:
        return self.terminal_weight if s == self.horizon - 1 else self.stage_weight

    def _objective(self, state: KinematicState, stages: list[Stage], H0, g0) -> tuple[np.ndarray, np.ndarray]:
        """(H, g) of the condensed QP (module doc)."""
        N, nv = self.horizon, self.nv
        n = N * nv
        H = np.zeros((N, nv, N, nv))
        g = np.zeros((N, nv))
        H[0, :, 0, :] = H0
        g[0] = g0
        if stages:
            t = self._terms
            assert t is not None
            model = self.robot.model
            kappa = np.concatenate([np.full(slot.task.dim, float(slot.task.gain)) for slot in t.tasks])
            offsets = np.array([pin.difference(model, st.q, state.q) for st in stages])  # o_s = q ⊖ q̂_s
            omega = np.array([self._stage_weight(s) * st.weight for s, st in enumerate(stages, start=1)])
            root = np.sqrt(omega)[:, None] * np.sqrt(t.rows.w)
            A = np.array([st.A for st in stages]) * root[:, :, None]  # (N − 1, r, nv)
            B = A * kappa[None, :, None]
            b = np.array([st.b for st in stages]) * root
            c = np.einsum("sri,si->sr", B, offsets) - b
            P = np.einsum("sri,srj->sij", A, A)
            Q = np.einsum("sri,srj->sij", B, A)
            R = np.einsum("sri,srj->sij", B, B)
            y = np.einsum("sri,sr->si", B, c)
            z = np.einsum("sri,sr->si", A, c)
            # T_a = Σ_{s>a} R_s for a = 0 … N − 1 (stage s's R at index s − 1), and the same sums of y
            T = np.zeros((N, nv, nv))
            T[: N - 1] = np.cumsum(R[::-1], axis=0)[::-1]
            Y = np.zeros((N, nv))
            Y[: N - 1] = np.cumsum(y[::-1], axis=0)[::-1]
            X = np.zeros((N, nv, nv))
            X[1:] = Q + T[1:]  # H_ab = X_b for a < b
            a_idx, b_idx = np.nonzero(np.triu(np.ones((N, N), dtype=bool), 1))
            H[a_idx, :, b_idx, :] = X[b_idx]
            H[b_idx, :, a_idx, :] = np.swapaxes(X[b_idx], 1, 2)
            diag = np.arange(1, N)
            H[diag, :, diag, :] = P + self.damping * np.eye(nv)
            every = np.arange(N)
            H[every, :, every, :] += T
            g[1:] += z
            g += Y
        H2 = H.reshape(n, n)
        return 0.5 * (H2 + H2.T), g.reshape(n)

    def _assemble(self, state: KinematicState, stages: list[Stage], H0, g0, G0, h0, lo0, hi0) -> dict[str, Any]:
        """The condensed QP (module doc): H, g, the rows A with their sides, the box, each row's code (for the warm
        start) and how many rows are hard (stage 0's, first)."""
        N, nv = self.horizon, self.nv
        n = N * nv
        H, g = self._objective(state, stages, H0, g0)
        lb = np.full((N, nv), -np.inf)
        ub = np.full((N, nv), np.inf)
        lb[0], ub[0] = lo0, hi0
        first = self._first_rows(G0, h0)
        found = [first]
        if stages:
            boxes = self._later_boxes(state, lb, ub)
            found.append(self._later_rows(state, stages))
            found += [self._box_rows(lb, ub, lo, hi, beta, j) for j, (lo, hi, beta) in boxes]
        groups = [grp for grp in found if grp is not None]  # stage 0's rows (hard) first
        A = np.concatenate([grp[0] for grp in groups]) if groups else np.zeros((0, n))
        lower = np.concatenate([grp[1] for grp in groups]) if groups else np.zeros(0)
        upper = np.concatenate([grp[2] for grp in groups]) if groups else np.zeros(0)
        stage, index = np.divmod(np.arange(n), nv)
        codes = np.concatenate([_code(0, stage, index), *(grp[3] for grp in groups)])
        hard = 0 if first is None else len(first[1])
        return {"H": H, "g": g, "A": A, "lower": lower, "upper": upper, "lb": lb.reshape(n), "ub": ub.reshape(n),
                "m": len(upper), "hard": hard, "codes": codes, "G0": G0, "h0": h0, "lo0": lo0, "hi0": hi0}  # fmt: skip

    def _first_rows(self, G0, h0) -> tuple | None:
        """Stage 0's active inequality rows over u (the one-step problem's)."""
        active = np.flatnonzero(np.isfinite(h0)) if len(h0) else np.zeros(0, dtype=int)
        if not active.size:
            return None
        block = np.zeros((active.size, self.horizon * self.nv))
        block[:, : self.nv] = G0[active]
        return block, np.full(active.size, -np.inf), np.asarray(h0)[active], _code(1, 0, active)

    def _later_rows(self, state: KinematicState, stages: list[Stage]) -> tuple | None:
        """The later stages' active inequality rows: Ĝ (u_s + γ ⊙ Σ_{j<s} u_j) ≤ ĥ − γ ⊙ (Ĝ o_s)."""
        N, nv, model = self.horizon, self.nv, self.robot.model
        h_all = np.array([st.rows.h for st in stages])  # (N − 1, m)
        if not h_all.size:
            return None
        stage, row = np.nonzero(np.isfinite(h_all))
        if not stage.size:
            return None
        G_all = np.array([st.rows.G for st in stages])
        offsets = np.array([pin.difference(model, st.rows.q, state.q) for st in stages])
        G = G_all[stage, row]
        gamma = self._gamma[row]
        s = stage + 1
        block = (np.arange(N)[None, :] < s[:, None])[:, :, None] * (gamma[:, None] * G)[:, None, :]
        block[np.arange(len(s)), s] = G
        upper = h_all[stage, row] - gamma * np.einsum("ri,ri->r", G, offsets[stage])
        return block.reshape(len(s), N * nv), np.full(len(s), -np.inf), upper, _code(1, s, row)

    def _later_boxes(self, state: KinematicState, lb: np.ndarray, ub: np.ndarray) -> list:
        """Each Bounds constraint's box for the later stages, evaluated once at the current state for a sample of
        S dt: those that do not move with the state (β = 0) go into the variables' box of stages 1 … N − 1;
        the others, (index, lower, upper, β), are returned for rows over the stages' cumulative steps."""
        t = self._terms
        assert t is not None
        dt = self._dt * self.stride
        out = []
        for j, (slot, beta) in enumerate(zip(t.bounds, self._beta, strict=True)):
            value = slot.source(state, dt)
            if beta == 0.0:
                np.maximum(lb[1:], value.lower, out=lb[1:])
                np.minimum(ub[1:], value.upper, out=ub[1:])
            else:
                out.append((j, (np.asarray(value.lower, dtype=float), np.asarray(value.upper, dtype=float), beta)))
        return out

    def _box_rows(self, lb, ub, lo, hi, beta: float, j: int) -> tuple | None:
        """Rows lo ≤ u_s + β Σ_{j<s} u_j ≤ hi of a box that moves with the state (joint position limits: the
        total motion from now), for the later stages and the coordinates that the velocity box lets reach it."""
        N, nv = self.horizon, self.nv
        reach = np.maximum(np.abs(lb), np.abs(ub))  # most |u_s| per coordinate
        span = reach[1:] + abs(beta) * np.cumsum(reach, axis=0)[:-1]  # most |u_s + β Σ_{j<s} u_j|
        stage, index = np.nonzero((lo[None, :] > -span) | (hi[None, :] < span))
        if not stage.size:
            return None
        s = stage + 1
        block = np.zeros((len(s), N, nv))
        rows = np.arange(len(s))
        block[rows, :, index] = np.where(np.arange(N)[None, :] < s[:, None], beta, 0.0)
        block[rows, s, index] = 1.0
        return block.reshape(len(s), N * nv), lo[index], hi[index], _code(2 + j, s, index)

    def _solve_qp(self, qp: dict[str, Any]) -> tuple[np.ndarray | None, int]:
        """(u, iterations) of the condensed QP; u None when no usable solution was found."""
        if (self.solver_name or DEFAULT_SOLVER) == "daqp":
            x, iterations = self._solve_daqp(qp)
        else:
            x, iterations = self._solve_generic(qp)
        if x is None or not np.all(np.isfinite(x)) or not self._first_step_holds(x, qp):
            return None, iterations
        return x, iterations

    def _first_step_holds(self, x: np.ndarray, qp: dict[str, Any]) -> bool:
        """u_0 meets the one-step problem's rows and box (to the solvers' feasibility tolerance)."""
        u0 = x[: self.nv]
        tol = FEASIBILITY_TOLERANCE * (1.0 + np.abs(u0))
        if np.any(u0 < qp["lo0"] - tol) or np.any(u0 > qp["hi0"] + tol):
            return False
        h0 = np.asarray(qp["h0"])
        if len(h0):
            rows = qp["G0"] @ u0
            if np.any(rows > h0 + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rows))):
                return False
        return True

    def _solve_daqp(self, qp: dict[str, Any]) -> tuple[np.ndarray | None, int]:
        import daqp

        n = len(qp["g"])
        codes = qp["codes"]
        bu = np.clip(np.concatenate([qp["ub"], qp["upper"]]), -BIG, BIG)
        bl = np.clip(np.concatenate([qp["lb"], qp["lower"]]), -BIG, BIG)
        soft = np.zeros(len(codes), dtype=np.int32)
        soft[n + qp["hard"] :] = _SOFT
        sense = soft.copy()
        previous, lower = self._active
        if previous.size:
            # last cycle's stage s + 1 is this cycle's stage s when stages are one sample long (with S > 1 the
            # grid moves by 1/S of a stage: the same stage s)
            shifted = codes + (_STAGE if self.stride == 1 else 0)
            where = np.searchsorted(previous, shifted)
            found = where < len(previous)
            found[found] = previous[where[found]] == shifted[found]
            sense[found] |= _ACTIVE
            sense[found & lower[np.minimum(where, len(previous) - 1)]] |= _LOWER
        A = qp["A"] if qp["m"] else np.zeros((0, n))
        settings = {"primal_tol": 1e-10, "iter_limit": 5000, "rho_soft": 1.0 / self.slack_weight}
        for attempt in (sense, soft) if previous.size else (soft,):  # a warm start the solver refuses: cold
            model = daqp.Model()
            model.settings = settings
            flag, _ = model.setup(qp["H"], qp["g"], A, bu, bl, attempt)
            if flag >= 0:
                break
        if flag < 0:
            self._active = _NO_ACTIVE
            return None, 0
        x, _, exit_flag, info = model.solve()
        iterations = int(info["iterations"])
        if exit_flag < 1:
            self._active = _NO_ACTIVE
            return None, iterations
        lam = np.asarray(info["lam"])
        active = np.flatnonzero(lam)
        order = np.argsort(codes[active])
        self._active = (codes[active][order], (lam[active] < 0)[order])
        return np.asarray(x, dtype=float), iterations

    def _solve_generic(self, qp: dict[str, Any]) -> tuple[np.ndarray | None, int]:
        n, m = len(qp["g"]), qp["m"]
        solver = self._solver
        if solver is None or solver.n != n or solver.m < m:
            capacity = max(16, 1 << max(m - 1, 0).bit_length())
            solver = self._solver = make_solver(self.solver_name, n, capacity)
        A = np.zeros((solver.m, n))
        A[:m] = qp["A"]
        lower = np.full(solver.m, -np.inf)
        upper = np.full(solver.m, np.inf)
        lower[:m], upper[:m] = qp["lower"], qp["upper"]
        sol = solver.solve(qp["H"], qp["g"], A, lower, upper, qp["lb"], qp["ub"])
        return (sol.x if sol.ok else None), sol.iterations
