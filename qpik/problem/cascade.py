"""Strict priorities: the levels solved as a cascade of QPs with frozen slacks (Kanoun, Lamiraux & Wieber 2011).

Level k solves (shared THEORY §4), with x = Δq [rad]:

    min ½‖w_k‖² + ½‖W^{1/2}(A_k x − b_k)‖² + ½ε‖x‖²
    s.t. G_k x − w_k ≤ h_k,  lower_k − w ≤ x ≤ upper_k + w'   (the level's own constraints, softened)
         G_j x ≤ h_j + w_j*   for j < k                       (inequalities of the levels above, slacks frozen)
         A_j x = A_j x_j*     for j < k                       (tasks of the levels above, residual frozen)
         the boxes of the levels above, widened by their frozen slacks

so a lower level can never degrade a higher one; inequalities are allowed at any level. A level with
constraints only (``w``'s) uses ε = 1e-9, which only picks one of the minimisers of its slacks.

Equalities (``Equality`` rows A_k x = b_k of a level's constraints) are hard rows of their level's QP, beside
the frozen equalities of the levels above, and frozen for the levels below (A_k x = A_k x_k*): they hold
exactly, above the level's own tasks, inequalities and box, whenever they can hold with the levels above.
When they cannot (the level's QP is infeasible), they are met in the least-squares sense under the rows of
the levels above (min ‖A_k x − b_k‖², a QP of its own), b_k is replaced by A_k x of that point, and the level
is solved again; at the first level their rows are then named in the conflicts ("relaxed").

Shortcuts that give the same point: a constraint-only level already met by the point of the levels
above keeps zero slacks without a solve (the minimum of ½‖w‖² is 0); a level of tasks without
constraints of its own is first solved in closed form, as the equality-constrained QP on a guessed
active set of the frozen inequality rows (the rows found at their bound by the level above or at the
previous sample), accepted when its KKT conditions hold — which, the QP being strictly convex, makes it
the level's solution (compiled in qpik/_qp_kernel.c ``level_qp``; on numpy only while every frozen row is
inactive). Otherwise the QP backend solves the level on a persistent workspace.

Priorities at the new configuration: the frozen rows keep a lower level from degrading a higher one to
first order only; a large step of a lower level (a joint task driven to its velocity limit) can still move
a higher task's point by its second-order term (centimetres on the paper's arm at 0.1 rad per sample).
With ``priority_tolerance`` τ set (default 1e-4, in the tasks' error units, m or rad), each level's
increment δ_k = x_k − x_{k−1} below the first task level is scaled, x ← x + t_k δ_k with
t_k ∈ {t_{k−1}, t_{k−1}/2, …, 2⁻⁶ t_{k−1}, 0}, until every task level above it meets
‖W^{1/2} e_j(q ⊕ x)‖ ≤ ‖W^{1/2} e_j(q ⊕ x_prev)‖ + τ at the true kinematics (the error of the point
accepted so far). The t_k never grow down the levels, so the returned Δq is a convex combination of the
levels' points: it meets every hard row and box of the first level as each of them does, and every
higher level's linearised residual is unchanged.

Conflicts: slacks of the first level above 1e-7 (its rows cannot all hold) and rows of the first level
already violated at the state are named in ``StepResult.conflicts`` with status "relaxed". Residuals:
each level's ‖violation‖ (inequalities and box) plus its weighted task error at the returned Δq.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.kernels import qp as _qpk
from qpik.problem.finite import first_nonfinite, nonfinite_step
from qpik.problem.terms import CONFLICT_TOL, LevelTerms
from qpik.problem.weighted import lm_scale
from qpik.result import StepResult
from qpik.solvers import QPSolver, Solution, make_solver
from qpik.state import KinematicState

try:  # LAPACK through scipy (a dependency of qpsolvers): ≈1 µs against ≈4 µs for np.linalg.solve's wrapper
    from scipy.linalg.lapack import dgesv as _dgesv
    from scipy.linalg.lapack import dposv as _dposv

    def _spd_solve(H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        """x with H x = b for H symmetric positive definite; info ≠ 0 when H is not."""
        _, x, info = _dposv(H, b)
        return x, info

    def _solve(K: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        """x with K x = b (LU with partial pivoting); info ≠ 0 when K is singular."""
        _, _, x, info = _dgesv(K, b)
        return x, info

except ImportError:  # pragma: no cover - scipy is installed with qpsolvers

    def _spd_solve(H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        try:
            return np.linalg.solve(H, b), 0
        except np.linalg.LinAlgError:
            return b, 1

    def _solve(K: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
        return _spd_solve(K, b)


def _within(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    """lower ≤ x ≤ upper entrywise (False for a NaN), on Python floats (cheaper than numpy for a Δq)."""
    return all(a <= v <= b for v, a, b in zip(x.tolist(), lower.tolist(), upper.tolist(), strict=False))


@dataclass(frozen=True)
class LevelQP:
    """The QP one level hands the solver: min ½ xᵀHx + gᵀx s.t. lower ≤ A x ≤ upper, lb ≤ x ≤ ub.

    x = [Δq; slacks]: the level's own inequality slacks first, then the box slacks (below, above).

    Attributes:
        level: the level's 0-based rank.
        H, g: the objective.
        A, lower, upper: the rows (frozen rows of the levels above first, then the level's own).
        lb, ub: bounds on x.
        row_names: one name per row of A.
        nv: number of Δq entries at the start of x.
    """

    level: int
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    row_names: tuple[str, ...]
    nv: int


@dataclass(eq=False)
class _Plan:
    """One level's fixed layout (sizes, row offsets) and its per-sample buffers."""

    terms: LevelTerms
    k: int
    n_in: int
    n_box: int
    n_eq: int
    ns: int
    mi: int
    me: int
    n: int
    m: int
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lo: np.ndarray
    up: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    K: Any
    rhs: Any
    closed_form: bool
    identity_only: bool
    solver: QPSolver | None = None
    Ec: Any = None
    bc: Any = None
    #: a single identity task (J = I, e.g. a posture): its frozen rows E = I are written once
    single_identity: bool = False
    #: the level's own equality rows: their first row in the frozen equalities (they end at ``me``) and count
    ec0: int = 0
    n_ec: int = 0
    #: the QP of the least-squares relaxation of the level's equalities (made when first needed)
    relax_solver: QPSolver | None = None
    #: the level's error-scaled damping at this sample, Σ (μ + μ_t)‖W^{1/2} b_t‖², added to ε
    mu: float = 0.0
    #: the frozen rows E = I of a single identity task were overwritten (a row of weight 0 was not frozen)
    identity_dirty: bool = False


class Cascade:
    """The persistent workspace of a problem of two or more levels (module doc).

    Args:
        levels: the levels' laid-out terms, highest priority first.
        solver_name: the QP backend.
        damping: ε, the regularisation of task levels [per rad²].
        priority_tolerance: τ of the check of the higher levels at q ⊕ Δq (module doc) [m or rad];
            None: no check (first-order priorities only).
    """

    def __init__(
        self, levels: list[LevelTerms], solver_name: str, damping: float, priority_tolerance: float | None = 1e-4
    ):
        self.levels, self.solver_name = levels, solver_name
        self.priority_tolerance = priority_tolerance
        task_levels = [k for k, t in enumerate(levels) if t.n_eq]
        #: the first level with tasks, when a level below it may move Δq (None: nothing to check)
        self._first_task = task_levels[0] if task_levels and task_levels[0] < len(levels) - 1 else None
        self._trial: KinematicState | None = None
        self.nv = nv = levels[0].nv
        self.eps = float(damping)
        self._eye = np.eye(nv)
        self._reg = self.eps * self._eye
        self._empty = np.zeros((0, nv))
        inf = np.inf
        plans: list[_Plan] = []
        mi = me = 0
        for k, t in enumerate(levels):
            ns = t.n_in + 2 * t.n_box
            ec0 = me
            me += t.n_ec  # the level's own equalities join the frozen ones of the levels above, as hard rows
            n, m = nv + ns, mi + me + ns
            H = np.zeros((n, n))
            if ns:
                H[nv:, nv:] = np.eye(ns)
            if not t.n_eq:
                H[:nv, :nv] = 1e-9 * self._eye
            A = np.zeros((m, n))
            r = mi + me
            if t.n_in:
                A[r : r + t.n_in, nv : nv + t.n_in] = -np.eye(t.n_in)
                r += t.n_in
            if t.n_box:
                A[r : r + nv, :nv] = -self._eye
                A[r : r + nv, nv + t.n_in : nv + t.n_in + nv] = -self._eye
                A[r + nv : r + 2 * nv, :nv] = self._eye
                A[r + nv : r + 2 * nv, nv + t.n_in + nv :] = -self._eye
            closed_form = bool(t.n_eq) and not ns
            K = rhs = None
            if closed_form and me:
                K = np.zeros((nv + me, nv + me))
                rhs = np.zeros(nv + me)
            plans.append(
                _Plan(
                    t,
                    k,
                    t.n_in,
                    t.n_box,
                    t.n_eq,
                    ns,
                    mi,
                    me,
                    n,
                    m,
                    H,
                    np.zeros(n),
                    A,
                    np.full(m, -inf),
                    np.full(m, inf),
                    np.zeros(n),
                    np.full(n, inf),
                    K,
                    rhs,
                    closed_form,
                    t.identity_only and t.unit_weights,
                    ec0=ec0,
                    n_ec=t.n_ec,
                )
            )
            mi += t.n_in
            me += t.n_eq
        self.plans = plans
        #: each level's error-scaled damping μ (``Level.lm_damping``)
        self._lm = [float(getattr(t.level, "lm_damping", 0.0)) for t in levels]
        self._frozen_G = np.zeros((mi, nv))
        self._frozen_up = np.full(mi, inf)
        self._frozen_E = np.zeros((me, nv))
        for lp in plans:
            tasks = lp.terms.tasks
            lp.single_identity = len(tasks) == 1 and tasks[0].identity
            if lp.single_identity:
                self._frozen_E[lp.me : lp.me + nv] = self._eye
        self._frozen_f = np.zeros(me)
        #: the warm active set of the frozen inequality rows (1.0: at its bound), kept from level to level
        #: and from sample to sample
        self._active = np.zeros(mi)
        self._box_lo = np.full(nv, -inf)
        self._box_hi = np.full(nv, inf)
        #: the levels with a hard box (never softened: velocity limits)
        self._hard = [t for t in levels if t.hard_bounds]
        self._residual_names = tuple(f"residual_level{i + 1}" for i in range(len(levels)))

    def reset(self) -> None:
        """Forget the warm starts."""
        self._active.fill(0.0)
        for lp in self.plans:
            if lp.solver is not None:
                lp.solver.reset()

    def _solver(self, lp: _Plan) -> QPSolver:
        if lp.solver is None:
            lp.solver = make_solver(self.solver_name, lp.n, lp.m)
            equalities = np.zeros(lp.m, dtype=bool)  # the frozen task rows of the levels above
            equalities[lp.mi : lp.mi + lp.me] = True
            lp.solver.declare_equalities(equalities)
        return lp.solver

    # ----------------------------------------------------------------- a level's objective and rows
    def _objective(self, lp: _Plan) -> None:
        """½‖W^{1/2}(E x − b)‖² + ½ε‖x‖² of the level's tasks in ``lp.H``, ``lp.g`` (from ``lp.Ec``, ``lp.bc``)."""
        nv = self.nv
        E, w = lp.Ec, lp.terms.rows.w
        EtW = E.T if lp.terms.rows.unit_weights else E.T * w
        H = lp.H[:nv, :nv]
        np.matmul(EtW, E, out=H)
        H += self._reg
        if lp.mu:
            H.reshape(-1)[:: nv + 1] += lp.mu
        g = lp.g[:nv]
        np.matmul(EtW, lp.bc, out=g)
        np.negative(g, out=g)

    def _closed_form(self, lp: _Plan, E: np.ndarray, f: np.ndarray) -> np.ndarray | None:
        """The level's point when its relaxation without inequalities meets the box, else None (numpy).

        Without frozen equalities: (EᵀWE + εI) x = EᵀW b (Cholesky); with them (E_f x = f) the KKT system
        [H E_fᵀ; E_f 0] (LU), accepted when E_f x = f holds to 1e-9.
        """
        nv = self.nv
        self._objective(lp)
        if not len(f):
            x, info = _spd_solve(lp.H[:nv, :nv], -lp.g[:nv])
            if info:
                return None
        else:
            K, rhs = lp.K, lp.rhs
            K[:nv, :nv] = lp.H[:nv, :nv]
            K[:nv, nv:] = E.T
            K[nv:, :nv] = E
            K[nv:, nv:] = 0.0
            np.negative(lp.g[:nv], out=rhs[:nv])
            rhs[nv:] = f
            sol, info = _solve(K, rhs)
            if info:
                return None
            x = sol[:nv]
            r = E @ x
            r -= f
            if not float(r @ r) <= 1e-18:  # also false for NaN
                return None
        if not _within(x, self._box_lo, self._box_hi):
            return None
        return x

    def _fill(self, lp: _Plan, G, h, lower, upper, frozen_rows) -> None:
        """The level's rows in its buffers: frozen rows above, then its own (softened) rows."""
        nv, mi, me = self.nv, lp.mi, lp.me
        A, lo, up = lp.A, lp.lo, lp.up
        if mi:
            A[:mi, :nv] = frozen_rows[0][:mi]
            up[:mi] = frozen_rows[1][:mi]
        if me:
            A[mi : mi + me, :nv] = self._frozen_E[:me]
            lo[mi : mi + me] = self._frozen_f[:me]
            up[mi : mi + me] = self._frozen_f[:me]
        r = mi + me
        if lp.n_in:
            A[r : r + lp.n_in, :nv] = G
            up[r : r + lp.n_in] = h
            r += lp.n_in
        if lp.n_box:
            np.negative(lower, out=up[r : r + nv])
            up[r + nv : r + 2 * nv] = upper
        lp.lb[:nv] = self._box_lo
        lp.ub[:nv] = self._box_hi

    def _solve_level(self, lp: _Plan, G, h, lower, upper, frozen_rows) -> Solution:
        if not lp.ns and not lp.me:  # only frozen inequalities: their arrays as they are
            A, up = (frozen_rows[0][: lp.mi], frozen_rows[1][: lp.mi]) if lp.mi else (self._empty, lp.up)
            return self._solver(lp).solve(lp.H, lp.g, A, lp.lo, up, self._box_lo, self._box_hi)
        self._fill(lp, G, h, lower, upper, frozen_rows)
        if not lp.ns:
            return self._solver(lp).solve(lp.H, lp.g, lp.A, lp.lo, lp.up, self._box_lo, self._box_hi)
        return self._solver(lp).solve(lp.H, lp.g, lp.A, lp.lo, lp.up, lp.lb, lp.ub)

    def _retry(self, lp: _Plan, G, h, lower, upper, frozen_rows) -> Solution:
        """A level the backend called infeasible, solved again: from a cold start (a warm active set can find
        infeasible a level that the point above makes feasible), then, for a level of constraints only, with
        ε = 1e-6 instead of 1e-9 (daqp can fail on the smaller one when the hard box is a few 1e-4 rad wide;
        every level of constraints only is feasible by construction: its own rows have slacks)."""
        solver = self._solver(lp)
        solver.reset()
        sol = self._solve_level(lp, G, h, lower, upper, frozen_rows)
        if sol.ok or lp.n_eq:
            return sol
        nv = self.nv
        lp.H[:nv, :nv] = 1e-6 * self._eye
        solver.reset()
        try:
            return self._solve_level(lp, G, h, lower, upper, frozen_rows)
        finally:
            lp.H[:nv, :nv] = 1e-9 * self._eye

    def _freeze(self, lp: _Plan, x: np.ndarray) -> None:
        """Freeze the level's tasks for the levels below: E x = E x* (E = I, set once, for a single identity); a row
        of weight 0 is disabled, and frozen as 0 = 0."""
        rows = slice(lp.me, lp.me + lp.n_eq)
        block = lp.terms.rows
        if lp.single_identity and block.positive:
            if lp.identity_dirty:
                self._frozen_E[rows] = self._eye
                lp.identity_dirty = False
            self._frozen_f[rows] = x
            return
        if block.positive:
            self._frozen_E[rows] = lp.Ec
        else:
            np.multiply(lp.Ec, (block.w > 0.0)[:, None], out=self._frozen_E[rows])
            lp.identity_dirty = lp.single_identity
        np.matmul(self._frozen_E[rows], x, out=self._frozen_f[rows])

    def _relax_equalities(self, lp: _Plan, A_eq: np.ndarray, b_eq: np.ndarray) -> Solution | None:
        """The point nearest to the level's equalities under the rows of the levels above,
        min ½‖A_eq x − b_eq‖² + ½·1e-9‖x‖² s.t. the frozen rows and box; their targets become A_eq x of it
        (in ``_frozen_f``). None when even that has no solution."""
        nv, mi, me = self.nv, lp.mi, lp.ec0
        if lp.relax_solver is None:
            lp.relax_solver = make_solver(self.solver_name, nv, mi + me)
            equalities = np.zeros(mi + me, dtype=bool)
            equalities[mi:] = True
            lp.relax_solver.declare_equalities(equalities)
        H = A_eq.T @ A_eq + 1e-9 * self._eye
        g = -(A_eq.T @ b_eq)
        A = np.vstack((self._frozen_G[:mi], self._frozen_E[:me]))
        lo = np.r_[np.full(mi, -np.inf), self._frozen_f[:me]]
        up = np.r_[self._frozen_up[:mi], self._frozen_f[:me]]
        sol = lp.relax_solver.solve(H, g, A, lo, up, self._box_lo, self._box_hi)
        if not sol.ok:
            return None
        np.matmul(A_eq, sol.x, out=self._frozen_f[lp.ec0 : lp.me])
        return sol

    # ----------------------------------------------------------------- the cascade
    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One sample of the cascade (module doc)."""
        out = self._run(state, dt, None)
        if not isinstance(out, StepResult):  # pragma: no cover - _run stops early only when asked to
            raise TypeError("the cascade stopped before its last level")
        return out

    def inspect(self, state: KinematicState, dt: float, level: int) -> LevelQP:
        """Level ``level``'s QP at ``state``, the levels above solved first."""
        out = self._run(state, dt, level)
        if not isinstance(out, LevelQP):  # pragma: no cover - _run returns the inspected level's QP
            raise TypeError("the cascade did not stop at the inspected level")
        return out

    def _run(self, state: KinematicState, dt: float, inspect: int | None) -> StepResult | LevelQP:
        """The cascade (module doc); with ``inspect`` = k, it returns level k's QP instead of a step."""
        nv = self.nv
        plans = self.plans
        box_lo, box_hi = self._box_lo, self._box_hi
        box_lo.fill(-np.inf)
        box_hi.fill(np.inf)
        for t in self._hard:  # the hard boxes (velocity limits) hold at every level, wherever they are listed
            t.hard_box_into(state, dt, box_lo, box_hi)
        frozen_G, frozen_up = self._frozen_G, self._frozen_up
        rows_of: list[tuple] = []
        x: np.ndarray | None = None  # Δq of the levels solved so far (None: 0)
        iterations = 0
        conflicts: list[str] = []
        first_outside = False
        f, tau = self._first_task, self.priority_tolerance
        check = (f, tau) if f is not None and tau is not None and inspect is None else None
        before: list[np.ndarray | None] = []  # before[k]: Δq of the levels above level k
        every = []  # every level's rows, checked before any solve: a row no solver would enforce is refused
        for lp in plans:
            t = lp.terms
            G: Any = None
            h: Any = None
            lower: Any = None
            upper: Any = None
            outside = False
            if lp.n_in:
                G, h = t.inequality_rows(state, dt)
            if lp.n_box:
                lower, upper, outside = t.soft_box(state, dt)
            if lp.n_eq:
                lp.Ec, lp.bc = t.task_rows(state)
                damped = self._lm[lp.k] or any(getattr(s.task, "lm_damping", 0.0) for s in t.tasks)
                lp.mu = lm_scale(t.rows, lp.bc, self._lm[lp.k]) if damped else 0.0
            A_eq = b_eq = None
            if lp.n_ec:  # the level's equalities: hard rows of its QP, beside the frozen ones of the levels above
                A_eq, b_eq = t.equality_rows(state, dt)
            bad = first_nonfinite(nv, G, h, lower, upper, lp.Ec if lp.n_eq else None, lp.bc if lp.n_eq else None)
            if A_eq is not None and first_nonfinite(nv, None, None, None, None, A_eq, b_eq) >= 0:
                message = f"{t.label}: an equality row is not finite ({', '.join(t.equality_names)}); Δq = 0"
                return StepResult(np.zeros(nv), "failed", 0, conflicts=tuple(t.equality_names), message=message)
            if bad >= 0:
                return nonfinite_step(t, bad, G, h, lower, upper, state, dt)
            every.append((G, h, lower, upper, outside, A_eq, b_eq))
        for lp in plans:
            if check is not None:
                before.append(None if x is None else x.copy())
            t = lp.terms
            mi = lp.mi
            G, h, lower, upper, outside, A_eq, b_eq = every[lp.k]
            if A_eq is not None:
                self._frozen_E[lp.ec0 : lp.me] = A_eq
                self._frozen_f[lp.ec0 : lp.me] = b_eq
            if lp.k == 0:
                first_outside = outside
            rows_of.append((G, h, lower, upper, A_eq, b_eq))
            idle = not mi or min(frozen_up[:mi].tolist()) == math.inf  # every frozen row inactive
            if idle and mi:
                self._active[:mi] = 0.0
            if inspect == lp.k:
                return self._inspect(lp, G, h, lower, upper)
            solved = False
            if not lp.n_eq:  # constraints only: zero slack without a solve when x meets the rows
                if x is None:
                    ok = not lp.n_in or min(h.tolist()) >= -CONFLICT_TOL
                    if ok and lp.n_box:
                        ok = max(lower.tolist()) <= CONFLICT_TOL and min(upper.tolist()) >= -CONFLICT_TOL
                    if ok and b_eq is not None:
                        ok = max(np.abs(b_eq).tolist()) <= CONFLICT_TOL
                else:
                    ok = not lp.n_in or bool(np.all(G @ x <= h + CONFLICT_TOL))
                    if ok and lp.n_box:
                        ok = _within(x, lower - CONFLICT_TOL, upper + CONFLICT_TOL)
                    if ok and A_eq is not None and b_eq is not None:
                        ok = bool(np.all(np.abs(A_eq @ x - b_eq) <= CONFLICT_TOL))
                if ok:
                    if lp.n_in:
                        frozen_G[mi : mi + lp.n_in] = G
                        frozen_up[mi : mi + lp.n_in] = h
                    if lp.n_box:
                        np.maximum(box_lo, lower, out=box_lo)
                        np.minimum(box_hi, upper, out=box_hi)
                    continue
            elif lp.closed_form:
                x_cf = None
                if t.rows.unit_weights and _qpk is not None:
                    x_cf = np.empty(nv)
                    above = (self._frozen_E[: lp.me], self._frozen_f[: lp.me]) if lp.me else (None, None)
                    frozen = (
                        (frozen_G[:mi], frozen_up[:mi], self._active[:mi]) if mi and not idle else (None, None, None)
                    )
                    if _qpk.level_qp(lp.Ec, lp.bc, self.eps + lp.mu, *above, *frozen, box_lo, box_hi, x_cf) != 1:
                        x_cf = None
                elif idle:
                    x_cf = self._closed_form(lp, self._frozen_E[: lp.me], self._frozen_f[: lp.me])
                if x_cf is not None:
                    x = x_cf
                    self._freeze(lp, x)
                    solved = True
            if solved:
                continue
            if lp.n_eq:
                self._objective(lp)
            sol = self._solve_level(lp, G, h, lower, upper, (frozen_G, frozen_up))
            iterations += sol.iterations
            if not sol.ok and A_eq is not None and b_eq is not None:  # they cannot hold with the levels above
                relaxed = self._relax_equalities(lp, A_eq, b_eq)
                if relaxed is not None:
                    iterations += relaxed.iterations
                    if lp.k == 0:
                        r = np.abs(A_eq @ relaxed.x - b_eq)
                        conflicts += [n for n, v in zip(t.equality_names, r.tolist(), strict=True) if v > CONFLICT_TOL]
                    sol = self._solve_level(lp, G, h, lower, upper, (frozen_G, frozen_up))
                    iterations += sol.iterations
            if sol.status == "infeasible" and lp.solver is not None:
                sol = self._retry(lp, G, h, lower, upper, (frozen_G, frozen_up))
                iterations += sol.iterations
            if not sol.ok:
                rows_of += [(*r[:4], *r[5:]) for r in every[len(rows_of) :]]  # the levels not reached (residuals)
                return self._fallback(lp.k, sol, rows_of, iterations, x, state, dt, conflicts)
            x = sol.x[:nv]
            slack = sol.x[nv:]
            if mi and _qpk is not None:  # the rows at their bound: the next level's (or sample's) guess
                self._active[:mi] = frozen_G[:mi] @ x >= frozen_up[:mi] - 1e-9
            if lp.n_in:
                w_in = slack[: lp.n_in]
                frozen_G[mi : mi + lp.n_in] = G
                frozen_up[mi : mi + lp.n_in] = h + w_in
                if lp.k == 0:
                    conflicts += [n for n, s in zip(t.row_names, w_in.tolist(), strict=True) if s > CONFLICT_TOL]
            if lp.n_box:
                w_lo, w_hi = slack[lp.n_in : lp.n_in + nv], slack[lp.n_in + nv :]
                np.maximum(box_lo, lower - w_lo, out=box_lo)
                np.minimum(box_hi, upper + w_hi, out=box_hi)
                if lp.k == 0:
                    names_lo, names_hi = t.box_names(state, dt)
                    conflicts += [n for n, s in zip(names_lo, w_lo.tolist(), strict=True) if s > CONFLICT_TOL]
                    conflicts += [n for n, s in zip(names_hi, w_hi.tolist(), strict=True) if s > CONFLICT_TOL]
            if lp.n_eq:
                self._freeze(lp, x)
        if x is None:
            x = np.zeros(nv)
        if check is not None:
            x = self._keep_priorities(state, [*before[1:], x], *check)
        first = plans[0]
        h0 = rows_of[0][1]
        if (h0 is not None and min(h0.tolist()) < 0.0) or first_outside:
            conflicts += [n for n in first.terms.violated_rows(h0, first_outside, state, dt) if n not in conflicts]
        residuals = self.residuals(x, rows_of)
        info = dict(zip(self._residual_names, residuals, strict=True))
        if conflicts:
            message = "level-1 rows relaxed or violated: " + ", ".join(conflicts)
            return StepResult(x, "relaxed", max(iterations, 1), residuals, tuple(conflicts), info, message)
        return StepResult(x, "ok", max(iterations, 1), residuals, (), info, "")

    def _keep_priorities(self, state: KinematicState, after: list[np.ndarray | None], f: int, tau: float) -> np.ndarray:
        """Δq with each lower level's increment scaled until the task levels above it hold at q ⊕ Δq to τ
        (module doc); ``after[k]``: Δq of levels 0..k (None: 0); ``f``: the first task level."""
        zero = np.zeros(self.nv)
        points = [zero if p is None else p for p in after]
        x = points[f]
        if not (points[-1] - x).any():
            return points[-1]
        for lp in self.plans:  # the tasks' own arrays, which a task may rewrite at the trial points
            if lp.n_eq:
                lp.bc = np.array(lp.bc)
        protected = [f]
        predicted = [self._predicted(f, x)]
        base: list[float] | None = None  # the errors at x, computed when the prediction does not settle it
        t = 1.0
        for k in range(f + 1, len(points)):
            delta = points[k] - points[k - 1]
            if t > 0.0 and delta.any():
                for _ in range(7):
                    trial = x + t * delta
                    errors = self._errors(state, trial, protected)
                    if not all(e <= p + tau for e, p in zip(errors, predicted, strict=True)):
                        if base is None:
                            base = self._errors(state, x, protected)
                        if not all(e <= b + tau for e, b in zip(errors, base, strict=True)):
                            t *= 0.5
                            continue
                    x, base = trial, errors
                    break
                else:
                    t = 0.0
            if self.plans[k].n_eq and k < len(points) - 1:  # a task level with levels below it
                protected.append(k)
                predicted.append(self._predicted(k, points[k]))
                base = None
        return x

    def _predicted(self, k: int, x: np.ndarray) -> float:
        """‖W^{1/2}(e − J x)‖ of level k's tasks, their error at q ⊕ x to first order (−inf for a task of
        gain 0, whose error the rows do not carry)."""
        lp = self.plans[k]
        block = lp.terms.rows
        moved = lp.Ec @ x
        total = 0.0
        for slot, rows in block.slots:
            gain = slot.task.gain
            if not gain > 0.0:
                return -math.inf
            r = lp.bc[rows] / gain - moved[rows]
            total += float(r @ r) if block.unit_weights else float(r @ (block.w[rows] * r))
        return math.sqrt(total)

    def _errors(self, state: KinematicState, x: np.ndarray, levels: list[int]) -> list[float]:
        """‖W^{1/2} e‖ of each of ``levels``' tasks at q ⊕ x, from the tasks' own errors (true kinematics)."""
        trial = self._trial
        if trial is None:
            trial = self._trial = KinematicState(state.robot)
        trial.update(pin.integrate(state.model, state.q, x[: state.model.nv]))
        out = []
        for k in levels:
            block = self.plans[k].terms.rows
            w = block.w
            total = 0.0
            for slot, rows in block.slots:
                e = slot.task.error(trial)
                total += float(e @ e) if block.unit_weights else float(e @ (w[rows] * e))
            out.append(math.sqrt(total))
        return out

    def residuals(self, x: np.ndarray, rows_of: list[tuple]) -> tuple[float, ...]:
        """Per level: ‖max(0, G x − h)‖ ⊕ box violation ⊕ ‖A_eq x − b_eq‖ ⊕ ‖W^{1/2}(A x − b)‖ at x."""
        out = []
        for lp, (G, h, lower, upper, A_eq, b_eq) in zip(self.plans, rows_of, strict=False):
            t = lp.terms
            E, b = (lp.Ec, lp.bc) if lp.n_eq else (None, None)
            w = None if t.rows.unit_weights else t.rows.w
            if _qpk is not None:
                total = _qpk.residual_sq(x, G, h, lower, upper, E, b, w if E is not None else None)
            else:
                total = 0.0
                if G is not None:
                    v = np.maximum(G @ x - h, 0.0)
                    total += float(v @ v)
                if lower is not None:
                    v = np.maximum(np.maximum(lower - x, x - upper), 0.0)
                    total += float(v @ v)
                if E is not None:
                    r = E @ x - b
                    total += float(r @ r) if w is None else float(r @ (w * r))
            if A_eq is not None:
                r = A_eq @ x - b_eq
                total += float(r @ r)
            out.append(math.sqrt(total))
        return tuple(out)

    def _fallback(self, k: int, sol: Solution, rows_of, iterations: int, x, state, dt, conflicts) -> StepResult:
        """Level k could not be solved: level 1 gives Δq = 0 ("failed"), a lower level the point of the levels
        above ("relaxed", which meets every higher priority; the conflicts name ``levelK`` after the first
        level's own)."""
        dq = np.zeros(self.nv) if k == 0 or x is None else x
        residuals = self.residuals(dq, rows_of)
        info = dict(zip(self._residual_names, residuals, strict=True))
        label = self.plans[k].terms.label
        if k:
            first, (_, h0, lower0, upper0) = self.plans[0], rows_of[0][:4]
            outside = lower0 is not None and (
                max(lower0.tolist()) > CONFLICT_TOL or min(upper0.tolist()) < -CONFLICT_TOL
            )
            violated = first.terms.violated_rows(h0, outside, state, dt) if (h0 is not None or outside) else []
            conflicts = [*conflicts, *(n for n in violated if n not in conflicts)]
        return StepResult(
            dq,
            "failed" if k == 0 else "relaxed",
            max(iterations, 1),
            residuals,
            (*conflicts, f"level{k + 1}") if k else (f"level{k + 1}",),
            info,
            message=f"{label} has no solution ({sol.status}); " + ("Δq = 0" if k == 0 else "Δq of the levels above"),
        )

    def _inspect(self, lp: _Plan, G, h, lower, upper) -> LevelQP:
        """Level ``lp``'s QP as the backend would receive it (copies)."""
        if lp.n_eq:
            self._objective(lp)
        self._fill(lp, G, h, lower, upper, (self._frozen_G, self._frozen_up))
        t = lp.terms
        above: list[str] = []
        for q in self.plans[: lp.k]:
            above += [f"frozen:{n}" for n in q.terms.row_names]
        for q in self.plans[: lp.k]:  # the frozen equalities, level by level: its equality rows, then its tasks'
            above += [f"frozen:{n}" for n in q.terms.equality_names]
            for slot in q.terms.tasks:
                above += [f"frozen:{slot.task.name}[{i}]" for i in range(slot.task.dim)]
        above += list(t.equality_names)  # the level's own equalities, hard rows beside the frozen ones
        own = list(t.row_names)
        if lp.n_box:
            own += [f"box_lower[{i}]" for i in range(self.nv)] + [f"box_upper[{i}]" for i in range(self.nv)]
        lb, ub = lp.lb.copy(), lp.ub.copy()
        lb[: self.nv], ub[: self.nv] = self._box_lo, self._box_hi
        return LevelQP(lp.k, lp.H.copy(), lp.g.copy(), lp.A.copy(), lp.lo.copy(), lp.up.copy(), lb, ub,
                       tuple(above + own), self.nv)  # fmt: skip
