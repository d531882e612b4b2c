"""One weighted level: the tasks' least squares under hard constraints, relaxed in a documented order.

    min  ½ Σ_t ‖W_t^{1/2}(J_t Δq − k_t e_t)‖² + ½ λ‖Δq‖²
    s.t. G Δq ≤ h  (every inequality of the level),   lower ≤ Δq ≤ upper  (every Bounds, intersected)
         A_eq Δq = b_eq  (every Equality of the level: hard rows, not weights)

with e_t = x_target − x the tasks' errors, k_t their gains, W_t their weights and λ the damping
(keeps the problem strictly convex). H = Σ J_tᵀW_tJ_t + λI and g = −Σ J_tᵀW_t k_t e_t; a task whose
Jacobian is the identity with a scalar weight w (a posture) adds w I to H and −w k e to g. With error-scaled
(Levenberg-Marquardt) damping, the level's μ and each task's μ_t add Σ_t (μ + μ_t)‖W_t^{1/2} k_t e_t‖² to λ:
large far from the targets (a step that cannot reach them stays moderate), nothing at them (no slow-down of
the convergence).

Infeasibility (documented order). The hard problem is solved first. When it has no solution, the
inequality rows are softened with slacks s ≥ 0 penalised by ½ρ‖s‖² (``slack_weight``), and the equality rows
with free slacks at the same weight (A_eq Δq − s = b_eq); if that still
fails, every box that may be softened (joint position limits, a user's Bounds) is softened too.
Constraints marked ``hard`` (velocity limits: their box always holds Δq = 0) are never softened, so
the last relaxation is feasible. Rows that needed a slack are named in ``StepResult.conflicts`` and
the status is "relaxed". Rows already violated at the current state (a pair inside d_s: h < 0; a joint
outside its limits) are reported the same way even when the hard rows could be met: the step is then
a recovering motion. When no solve succeeds the step is Δq = 0 with status "failed" and a message.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpik.kernels import qp as _qpk
from qpik.problem.finite import first_nonfinite, nonfinite_step
from qpik.problem.terms import CONFLICT_TOL, LevelTerms
from qpik.result import StepResult
from qpik.solvers import QPSolver, Solution, make_solver
from qpik.state import KinematicState
from qpik.vecmath import least

#: the first solve's outcome when the box is empty (lower > upper: q past a joint limit by more than the
#: velocity limits allow in one sample); some backends (daqp) do not check their bounds' consistency
_EMPTY_BOX = Solution(np.zeros(0), "infeasible", 0, 0.0, "", "", "the box is empty (lower > upper)")


def _empty(lo: np.ndarray, hi: np.ndarray) -> bool:
    """Some lower bound exceeds its upper bound (Python floats: cheaper than numpy for a Δq)."""
    return any(a > b for a, b in zip(lo.tolist(), hi.tolist(), strict=True))


class SoftSolver:
    """min ½xᵀHx + gᵀx with ``rows`` inequality rows (and, with ``soft_box``, the softenable box) softened by
    slacks s ≥ 0 and the ``equalities`` rows by free slacks, all penalised by ½ρ‖s‖²; the softened box becomes
    rows ±Δq ≤ ±bound with slacks. Slacks are ordered: inequalities, equalities, box. The inequality rows are
    the level's active ones (finite h): an inactive row (h = +inf) gets neither a slack nor a place."""

    def __init__(self, solver_name: str, nv: int, rows: int, soft_box: bool, rho: float, equalities: int = 0):
        self.nv, self.rows, self.soft_box, self.n_eq = nv, rows, soft_box, equalities
        ns = rows + equalities + (2 * nv if soft_box else 0)
        self.solver = make_solver(solver_name, nv + ns, ns)
        eq = np.zeros(ns, dtype=bool)
        eq[rows : rows + equalities] = True
        self.solver.declare_equalities(eq)
        self.H = np.zeros((nv + ns, nv + ns))
        self.H[nv:, nv:] = rho * np.eye(ns)
        self.g = np.zeros(nv + ns)
        self.A = np.zeros((ns, nv + ns))
        self.A[:, nv:] = -np.eye(ns)
        box = rows + equalities
        if soft_box:
            self.A[box : box + nv, :nv] = np.eye(nv)
            self.A[box + nv :, :nv] = -np.eye(nv)
        self.l = np.full(ns, -np.inf)
        self.u = np.empty(ns)
        self.lb = np.zeros(nv + ns)
        self.lb[nv + rows : nv + box] = -np.inf  # an equality's slack has either sign
        self.ub = np.full(nv + ns, np.inf)

    def solve(self, H, g, G, h, lo, hi, soft_lo=None, soft_hi=None, A_eq=None, b_eq=None) -> Solution:
        nv, r, e = self.nv, self.rows, self.n_eq
        self.H[:nv, :nv] = H
        self.g[:nv] = g
        self.A[:r, :nv] = G
        self.u[:r] = h
        if e:
            self.A[r : r + e, :nv] = A_eq
            self.l[r : r + e] = b_eq
            self.u[r : r + e] = b_eq
        self.lb[:nv] = lo
        self.ub[:nv] = hi
        if self.soft_box:
            box = r + e
            self.u[box : box + nv] = soft_hi
            self.u[box + nv :] = -soft_lo
        return self.solver.solve(self.H, self.g, self.A, self.l, self.u, self.lb, self.ub)


class WeightedLevel:
    """The persistent workspace of a one-level problem (module doc).

    Args:
        terms: the level's laid-out terms.
        solver_name: the QP backend.
        damping: λ [unit of the tasks' cost per rad²].
        slack_weight: ρ of the relaxation [1/m²].
    """

    def __init__(self, terms: LevelTerms, solver_name: str, damping: float, slack_weight: float):
        self.terms, self.solver_name, self.damping, self.rho = terms, solver_name, float(damping), float(slack_weight)
        nv, m, e = terms.nv, terms.n_in, terms.n_ec
        self.nv, self.m, self.n_ec = nv, m, e
        self.solver: QPSolver = make_solver(solver_name, nv, m + e)
        equalities = np.zeros(m + e, dtype=bool)
        equalities[m:] = True
        self.solver.declare_equalities(equalities)
        # with equalities the rows handed to the solver are [G; A_eq], with l = [−inf; b_eq] and u = [h; b_eq]
        self._A_rows = np.zeros((m + e, nv))
        self._l_rows = np.full(m + e, -np.inf)
        self._u_rows = np.zeros(m + e)
        self._soft: dict[bool, SoftSolver] = {}
        self._l = np.full(m, -np.inf)
        self._A0 = np.zeros((0, nv))
        self._H = np.empty((nv, nv))
        self._g = np.empty(nv)
        self._p = np.zeros(nv)
        self._eye = np.eye(nv)
        # the diagonal of H past a leading identity's block (x = [Δq; a]: a posture weighs Δq only; every such
        # block is Δq's, qpik.problem.terms)
        d = min((s.folds for s in terms.identity_tasks), default=nv)
        self._tail_diagonal = self._H.reshape(-1)[d * (nv + 1) :: nv + 1]
        #: the last hard solve succeeded (its active set warm-starts the next one)
        self._warm = False
        #: a fused evaluator of (H, g, G, h, lower, upper, outside), or None (qpik.planar)
        self.fused: Any = None
        self._lm_level = float(getattr(terms.level, "lm_damping", 0.0))
        self._task_objects = [s.task for s in terms.tasks]

    def reset(self) -> None:
        """Forget the warm starts."""
        self.solver.reset()
        for s in self._soft.values():
            s.solver.reset()

    def objective(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(H, g) of the level at ``state`` (the workspace's buffers, valid until the next call)."""
        t = self.terms
        reg = self.damping
        pc: float = 0.0
        p: Any = None
        tail = 0.0  # the folded weights that do not reach the entries past a leading identity (aux variables)
        lm = self._lm_level != 0.0 or any(getattr(task, "lm_damping", 0.0) for task in self._task_objects)
        if t.identity_tasks:
            if len(t.identity_tasks) == 1:
                slot = t.identity_tasks[0]
                wi = float(slot.task.weight)
                reg += wi
                pc = wi * slot.task.gain
                p = slot.error(state)
                if lm:
                    reg += self._lm_folded(slot, p)
                if slot.folds < self.nv:
                    tail = wi
                    self._p[: slot.folds] = p
                    p = self._p
            else:
                p = self._p
                p.fill(0.0)
                for slot in t.identity_tasks:
                    wi = float(slot.task.weight)
                    reg += wi
                    e_i = slot.error(state)
                    p[: slot.folds] += (wi * slot.task.gain) * e_i
                    if lm:
                        reg += self._lm_folded(slot, e_i)
                    if slot.folds < self.nv:
                        tail += wi
                pc = 1.0
        H, g = self._H, self._g
        J: Any = None
        e: Any = None
        w: Any = None
        if t.row_tasks:
            J, e = t.unfolded.evaluate(state)
            w = None if t.unfolded.unit_weights else t.unfolded.w
            if lm:
                reg += lm_scale(t.unfolded, e, self._lm_level)
        if _qpk is not None and J is not None:
            _qpk.ls_objective(J, e, w, reg, pc, p, H, g)
            if tail:
                self._tail_diagonal -= tail
            return H, g
        if J is None:
            np.multiply(self._eye, reg, out=H)
            g.fill(0.0)
        else:
            JtW = J.T if w is None else J.T * w
            np.matmul(JtW, J, out=H)
            H += reg * self._eye
            np.matmul(JtW, e, out=g)
            np.negative(g, out=g)
        if p is not None:
            g -= pc * p
        if tail:
            self._tail_diagonal -= tail  # the folded weights off the entries past the leading block
        return H, g

    def _lm_folded(self, slot: Any, e: np.ndarray) -> float:
        """(μ + μ_t) w_t k_t² ‖e_t‖² of a folded identity task (its error e_t)."""
        mu = self._lm_level + getattr(slot.task, "lm_damping", 0.0)
        k = slot.task.gain
        return mu * float(slot.task.weight) * k * k * float(e @ e) if mu else 0.0

    def rows(self, state: KinematicState, dt: float) -> tuple:
        """(H, g, G, h, lower, upper, outside) of the level at ``state``."""
        if self.fused is not None:
            return self.fused(state, dt)
        H, g = self.objective(state)
        lo, hi, outside = self.terms.box(state, dt)
        if self.m:
            G, h = self.terms.inequality_rows(state, dt)
        else:
            G, h = self._A0, self._l
        return H, g, G, h, lo, hi, outside

    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One step: the hard QP, then the relaxations (module doc)."""
        if self.fused is not None:
            H, g, G, h, lo, hi, outside = self.fused(state, dt)
        else:  # :meth:`rows`, inlined (a call and a tuple less per step)
            H, g = self.objective(state)
            lo, hi, outside = self.terms.box(state, dt)
            G, h = self.terms.inequality_rows(state, dt) if self.m else (self._A0, self._l)
        bad = first_nonfinite(self.nv, G, h, lo, hi, None, g)
        if bad >= 0:  # a row no solver would enforce: refused before the solve
            return nonfinite_step(self.terms, bad, G, h, lo, hi, state, dt, objective=True)
        if outside and _empty(lo, hi):  # q past a limit by more than a sample's velocity: no hard solution
            return self._relax(state, dt, H, g, G, h, lo, hi, outside, _EMPTY_BOX)
        if self.n_ec:
            sol = self.solver.solve(H, g, *self._with_equalities(state, dt, G, h), lo, hi)
            inside = outside or (self.m > 0 and min(h.tolist()) < 0.0)
        elif self.m:
            sol = self.solver.solve(H, g, G, self._l, h, lo, hi)
            inside = outside or least(h) < 0.0
        else:
            sol = self.solver.solve(H, g, self._A0, self._l, self._l, lo, hi)
            inside = outside
        if sol.ok:
            self._warm = True
            dq = sol.x
            if inside:
                conflicts = self.terms.violated_rows(h if self.m else None, outside, state, dt)
                if conflicts:
                    message = "recovering: rows violated at the current state: " + ", ".join(conflicts)
                    return StepResult(dq, "relaxed", sol.iterations, conflicts=tuple(conflicts), message=message)
            return StepResult(dq, "ok", sol.iterations)
        warm, self._warm = self._warm, sol.ok
        if sol.status == "infeasible" and warm:  # once more from a cold start: daqp's warm active set can call
            self.solver.reset()  # a feasible problem infeasible (a cold start after a failure is not retried)
            return self._retried(state, dt, H, g, G, h, lo, hi, outside, sol)
        return self._relax(state, dt, H, g, G, h, lo, hi, outside, sol)

    def _retried(self, state, dt, H, g, G, h, lo, hi, outside, first: Solution) -> StepResult:
        """The hard QP solved again from a cold start, then (still without a solution) the relaxations."""
        if self.n_ec:
            sol = self.solver.solve(H, g, *self._with_equalities(state, dt, G, h), lo, hi)
        elif self.m:
            sol = self.solver.solve(H, g, G, self._l, h, lo, hi)
        else:
            sol = self.solver.solve(H, g, self._A0, self._l, self._l, lo, hi)
        if not sol.ok:
            return self._relax(state, dt, H, g, G, h, lo, hi, outside, first)
        if outside or (self.m and min(h.tolist()) < 0.0):
            conflicts = self.terms.violated_rows(h if self.m else None, outside, state, dt)
            if conflicts:
                message = "recovering: rows violated at the current state: " + ", ".join(conflicts)
                return StepResult(sol.x, "relaxed", sol.iterations, conflicts=tuple(conflicts), message=message)
        return StepResult(sol.x, "ok", first.iterations + sol.iterations)

    def _with_equalities(self, state: KinematicState, dt: float, G, h) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, l, u) of the rows [G; A_eq] with l = [−inf; b_eq], u = [h; b_eq] (the workspace's buffers)."""
        m = self.m
        A_eq, b_eq = self.terms.equality_rows(state, dt)
        A, lower, upper = self._A_rows, self._l_rows, self._u_rows
        if m:
            A[:m] = G
            upper[:m] = h
        A[m:] = A_eq
        lower[m:] = b_eq
        upper[m:] = b_eq
        return A, lower, upper

    def _relax(self, state, dt, H, g, G, h, lo, hi, outside, first: Solution) -> StepResult:
        t, nv, m, e = self.terms, self.nv, self.m, self.n_ec
        iterations = first.iterations
        H, g = H.copy(), g.copy()  # the buffers may be refilled by the box evaluation below
        lo, hi, h_all = np.array(lo), np.array(hi), np.array(h)
        active = np.flatnonzero(h_all < np.inf) if m else np.zeros(0, dtype=int)  # the rows that may bind
        k = len(active)
        G, h = np.asarray(G)[active], h_all[active]  # copies of the active rows only
        A_eq, b_eq = (np.array(a) for a in t.equality_rows(state, dt)) if e else (None, None)
        split: Any = t.split_box(state, dt) if t.bounds else None
        violated = t.violated_rows(h_all if m else None, outside, state, dt)
        row_names = [t.row_names[i] for i in active.tolist()]
        empty = _empty(lo, hi)
        for soft_box in (False, True):
            if soft_box and (split is None or not np.any(np.isfinite(split[0]) | np.isfinite(split[1]))):
                break
            if not soft_box and empty:  # the rows softened alone cannot help: the box itself excludes every Δq
                continue
            soft = self._soft.get(soft_box)
            if soft is None or soft.rows != k:
                soft = self._soft[soft_box] = SoftSolver(self.solver_name, nv, k, soft_box, self.rho, e)
            if soft_box:
                sol = soft.solve(H, g, G, h, split[2], split[3], split[0], split[1], A_eq, b_eq)
            else:
                sol = soft.solve(H, g, G, h, lo, hi, A_eq=A_eq, b_eq=b_eq)
            iterations += sol.iterations
            if not sol.ok:
                continue
            dq = sol.x[:nv]
            s = sol.x[nv:]
            names = [n for n, v in zip(row_names, s[:k].tolist(), strict=True) if v > CONFLICT_TOL]
            names += [n for n, v in zip(t.equality_names, s[k : k + e].tolist(), strict=True) if abs(v) > CONFLICT_TOL]
            if soft_box:
                below, above = t.box_names(state, dt)
                names += [n for n, v in zip(below, s[k + e + nv :].tolist(), strict=True) if v > CONFLICT_TOL]
                names += [n for n, v in zip(above, s[k + e : k + e + nv].tolist(), strict=True) if v > CONFLICT_TOL]
            names += [n for n in violated if n not in names]
            what = (
                ("inequalities, equalities and boxes" if soft_box else "inequalities and equalities")
                if e
                else ("inequalities and boxes" if soft_box else "inequalities")
            )
            return StepResult(
                dq,
                "relaxed",
                iterations,
                conflicts=tuple(names),
                message=f"hard rows infeasible ({first.status}); relaxed {what}: " + ", ".join(names),
            )
        return StepResult(
            np.zeros(nv),
            "failed",
            iterations,
            conflicts=tuple(violated),
            message=f"no QP solution ({first.status}), even relaxed; Δq = 0",
        )


def lm_scale(block: Any, b: np.ndarray, level_mu: float) -> float:
    """Σ_t (μ + μ_t) ‖W_t^{1/2} b_t‖² over the tasks of a row block, with b = k e its stacked rows (the
    error-scaled damping of a level of damping μ, its tasks' μ_t)."""
    total = 0.0
    unit = block.unit_weights
    for slot, rows in block.slots:
        mu = level_mu + getattr(slot.task, "lm_damping", 0.0)
        if mu:
            r = b[rows]
            total += mu * float(r @ r if unit else r @ (block.w[rows] * r))
    return total
