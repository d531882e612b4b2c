"""The QP layer: any qpsolvers backend by name, plus persistent native paths for speed.

Every controller poses its per-sample problem in one form,

    min_x  ½ xᵀ H x + gᵀ x
    s.t.   l ≤ A x ≤ u          (m rows; a row with l = u is an equality; ±inf disables a side)
           lb ≤ x ≤ ub          (box on every variable; ±inf disables a side)

with x the joint displacement Δq [rad] (plus slack variables when constraints are relaxed).
A :class:`QPSolver` is built once for fixed sizes (n, m) and then called every sample; the
native paths keep the solver workspace and warm-start from the previous sample:

- ``daqp``: one ``daqp.Model`` (dual active set, exact up to rounding), ``update`` + ``solve``;
  bounds travel as DAQP's simple bounds (the first n entries of bupper/blower). With m = 0 the
  constraint matrix is never passed to ``update`` (DAQP refuses a 0-row A there).
- ``proxqp``: one ``proxsuite.proxqp.dense.QP`` with box constraints, ``update`` + ``solve``,
  warm start from the previous result switched on only after the first solve (proxsuite 0.8
  crashes otherwise), eps_abs = 1e-9 (its default 1e-5 leaves a visibly suboptimal Δq).
- ``osqp``: one OSQP workspace set up on a dense sparsity pattern (explicit zeros kept), updated
  with ``Px``/``Ax``/``q``/``l``/``u`` each sample; eps 1e-8, polishing off (OSQP 1.1 prints a line
  per solve when polishing finds no active set, even with verbose off).

Every other backend that qpsolvers finds (quadprog, clarabel, …) goes through qpsolvers' generic
``solve_problem`` (a fresh problem each call, no warm start). The name ``qpsolvers:NAME`` forces the
generic path for a backend that also has a native one (useful for benchmarks).

Default backend: ``daqp`` (fastest on the paper scene, ≈2 µs per solve once warm, and exact;
measured with experiments/bench_paper.py, see docs/qp.md).
"""

from __future__ import annotations

import functools
import logging
import time
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass
from operator import sub
from typing import Any

import numpy as np

from qpik.exceptions import SolverNotAvailable, UnknownNameError
from qpik.kernels import qp as _qpk
from qpik.vecmath import all_finite

log = logging.getLogger(__name__)

#: the backend used when none is named (chosen by measurement, docs/qp.md)
DEFAULT_SOLVER = "daqp"

#: backends with a persistent native path in this module
NATIVE_SOLVERS = ("daqp", "proxqp", "osqp")

#: every backend qpsolvers can drive → the pip package that provides it
INSTALL_HINTS: dict[str, str] = {
    "clarabel": "clarabel",
    "cvxopt": "cvxopt",
    "daqp": "daqp",
    "ecos": "ecos",
    "gurobi": "gurobipy",
    "highs": "highspy",
    "hpipm": "hpipm_python",
    "jaxopt_osqp": "jaxopt",
    "kvxopt": "kvxopt",
    "mosek": "mosek",
    "osqp": "osqp",
    "pdhcg": "pdhcg",
    "piqp": "piqp",
    "proxqp": "proxsuite",
    "qpalm": "qpalm",
    "qpax": "qpax",
    "qpoases": "qpoases",
    "qpswift": "qpSWIFT",
    "quadprog": "quadprog",
    "scs": "scs",
    "sip": "sip-python",
}

#: solver settings for Δq-sized problems (entries ~1e-2 rad, errors ~1e-3 m) on the generic path
GENERIC_SETTINGS: dict[str, dict[str, float | bool | int]] = {
    # clarabel stops at AlmostSolved (its reduced tolerances, ~1e-8) on HQP's nearly degenerate slack levels
    # (optima of cost ~1e-15): that x is kept as "inaccurate" (see _generic_status), and the guard checks it
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
    "daqp": {"primal_tol": 1e-10},
    "osqp": {"eps_abs": 1e-8, "eps_rel": 0.0, "max_iter": 20000},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    "scs": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "highs": {},
    "ecos": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
    "cvxopt": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
}

#: a finite stand-in for ±inf for backends that want one
BIG = 1e30

#: statuses of a Solution
SOLUTION_STATUSES = ("optimal", "inaccurate", "infeasible", "max_iter", "failed")

#: how far a usable x may leave its box and rows: |violation| ≤ FEASIBILITY_TOLERANCE · (1 + |value|), in the
#: units of x [rad] and of the rows ([m] for distance rows); well above every backend's own tolerance
#: (≤ 1e-8 with GENERIC_SETTINGS and the native paths), far below a step that matters (a Δq ~ 1e-3 rad)
FEASIBILITY_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Solution:
    """The outcome of one QP solve.

    Attributes:
        x: the solution (n,); zeros when ``status`` is not usable (check ``ok``).
        status: one of SOLUTION_STATUSES ("optimal" and "inaccurate" carry a usable x).
        iterations: iterations the backend reported (0 when it reports none).
        solve_time: wall time of the solve call [s] (update and solve, conversions included).
        solver: the backend's name.
        path: "native" (persistent workspace) or "qpsolvers" (generic, rebuilt each call).
        message: why a solve failed, when the guard (:func:`_guarded`) rejected the backend's answer.
    """

    x: np.ndarray
    status: str
    iterations: int
    solve_time: float
    solver: str
    path: str
    message: str = ""

    @property
    def ok(self) -> bool:
        """True when x is a solution (optimal, or inaccurate but finite)."""
        return self.status in ("optimal", "inaccurate")


class QPSolver(ABC):
    """A QP backend for problems of fixed sizes: n variables, m general rows (see the module doc).

    Args:
        n: number of variables.
        m: number of rows of A.
    """

    name: str = ""
    path: str = "native"
    #: the backend's solve checks its own x for finiteness (the guard then does not check again)
    checks_finite: bool = False
    #: the backend's solve reports a usable x only when it meets the rows to its own primal tolerance (the
    #: guard then checks the box alone, ≈1 µs, and not the rows, ≈2 µs more per solve)
    checks_rows: bool = False
    #: the backend's solve returns only points within its box (the guard then does not check again)
    checks_box: bool = False

    def __init__(self, n: int, m: int):
        self.n = int(n)
        self.m = int(m)
        self.equalities: np.ndarray | None = None

    def declare_equalities(self, rows: np.ndarray | None) -> None:
        """Fix which rows are equalities (l = u) for every later solve; None: found from l and u at each call.

        A caller whose row kinds never change (the dampers are always inequalities; an HQP level's frozen
        task rows always equalities) declares them once, so that the backends that must tell the two
        apart (daqp's constraint senses) do not compare l and u every sample.

        Args:
            rows: boolean mask (m,), True where l = u, or None.

        Raises:
            ValueError: a mask of the wrong length.
        """
        if rows is not None:
            rows = np.asarray(rows, dtype=bool).reshape(-1)
            if rows.size != self.m:
                raise ValueError(f"declare_equalities: {rows.size} flags for {self.m} rows")
        self.equalities = rows
        self.reset()

    def __init_subclass__(cls, **kwargs):
        """Every backend's ``solve`` is wrapped by :func:`_guarded`: a backend that raises, or that
        claims success with a non-finite x, yields a failed Solution instead (never an exception, never NaN)."""
        super().__init_subclass__(**kwargs)
        if "solve" in cls.__dict__:
            cls.solve = _guarded(cls.__dict__["solve"])  # type: ignore[method-assign]
            for flag in ("checks_finite", "checks_rows", "checks_box"):  # checked unless the solve says it checks
                if flag not in cls.__dict__:
                    setattr(cls, flag, False)

    @abstractmethod
    def solve(
        self,
        H: np.ndarray,
        g: np.ndarray,
        A: np.ndarray,
        lo: np.ndarray,
        up: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
    ) -> Solution:
        """Solve with H (n, n) symmetric PD, g (n,), A (m, n), row bounds lo/up (m,), box lb/ub (n,)."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget the warm start (the next solve starts cold)."""

    def _failed(self, status: str, iterations: int, t0: float, message: str = "") -> Solution:
        return Solution(np.zeros(self.n), status, iterations, time.perf_counter() - t0, self.name, self.path, message)


def _guarded(solve):
    """Wrap a backend's solve so that its faults become statuses (see QPSolver.__init_subclass__).

    A backend that raises, returns something other than a :class:`Solution` (None included), an unknown
    status, or a usable status ("optimal", "inaccurate") with an x that is not a float array of shape (n,),
    not finite, or outside its box or rows by more than FEASIBILITY_TOLERANCE yields a failed Solution
    (x = 0) whose message says why; the reason is logged at WARNING. The box and the rows are checked unless
    the backend's own solve declares ``checks_box`` and ``checks_rows`` (daqp's: its simple bounds and rows
    are one active set, met to its primal tolerance when it reports success; a subclass with a solve of its
    own is checked again). Cost: ≈0.5 µs per solve for the box (compiled), ≈3 µs with the rows (4
    variables, 6 rows).
    """

    @functools.wraps(solve)
    def guarded(self, H, g, A, lo, up, lb, ub) -> Solution:
        t0 = time.perf_counter()
        try:
            sol = solve(self, H, g, A, lo, up, lb, ub)
        except Exception as err:  # a backend error is a failed solve, never a crash
            return _rejected(self, t0, 0, f"raised {type(err).__name__}: {err}")
        if not isinstance(sol, Solution):
            return _rejected(self, t0, 0, f"returned {type(sol).__name__}, not a Solution")
        if sol.status not in SOLUTION_STATUSES:
            return _rejected(self, t0, 0, f"returned the unknown status {sol.status!r}")
        if not sol.ok:
            return sol
        problem = _unusable(self, sol.x, A, lo, up, lb, ub)
        if problem:
            return _rejected(self, t0, _int(sol.iterations), f"claimed {sol.status} with {problem}")
        return sol

    return guarded


def _rejected(solver: QPSolver, t0: float, iterations: int, reason: str) -> Solution:
    message = f"QP backend {solver.name} {reason}"
    log.warning("%s", message)
    solver.reset()  # a rejected answer leaves a useless warm start: the next solve starts cold
    return solver._failed("failed", iterations, t0, message)


def _int(value) -> int:
    """A backend's iteration count as an int (0 when it is not an integer)."""
    return int(value) if isinstance(value, (int, np.integer)) and not isinstance(value, bool) else 0


def _unusable(solver: QPSolver, x, A, lo, up, lb, ub) -> str:
    """Why ``x`` is not a usable answer ('' when it is): its type, shape, finiteness, box or rows.

    On Python floats: for the few entries of a Δq problem a loop that only looks closer at an entry outside
    its bounds costs less than the numpy reductions (≈1 µs against ≈6 µs per solve).
    """
    n = solver.n
    if type(x) is not np.ndarray or x.dtype.kind != "f":
        return f"an x of type {type(x).__name__}{' ' + str(x.dtype) if isinstance(x, np.ndarray) else ''}"
    if x.shape != (n,):
        return f"an x of shape {x.shape}, expected ({n},)"
    if not solver.checks_finite and not all_finite(x):
        return "a non-finite x"
    if _qpk is not None and not (solver.checks_box or solver.checks_rows):  # box and rows in one compiled call
        try:
            worst = _qpk.outside(x, A if solver.m else None, lo, up, lb, ub, FEASIBILITY_TOLERANCE)
        except (TypeError, ValueError, BufferError):  # not contiguous float64 arrays: the Python checks below
            worst = -2
        if worst == -1:
            return ""
        if worst >= 0 and worst < n:
            return f"x[{worst}] = {x[worst]:.6g} outside its box [{lb[worst]:.6g}, {ub[worst]:.6g}]"
        if worst >= n:
            i, v = worst - n, float(A[worst - n] @ x)
            return f"row {i} = {v:.6g} outside [{lo[i]:.6g}, {up[i]:.6g}]"
    if not solver.checks_box and not _inside_box(x, lb, ub):
        values = x.tolist()
        worst = _outside(values, lb.tolist(), ub.tolist())
        if worst >= 0:
            return f"x[{worst}] = {values[worst]:.6g} outside its box [{lb[worst]:.6g}, {ub[worst]:.6g}]"
    if solver.m and not solver.checks_rows:
        rows = (A @ x).tolist()
        worst = _outside(rows, lo.tolist(), up.tolist())
        if worst >= 0:
            return f"row {worst} = {rows[worst]:.6g} outside [{lo[worst]:.6g}, {up[worst]:.6g}]"
    return ""


def _inside_box(x: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> bool:
    """lb ≤ x ≤ ub exactly, in one compiled call (qpik/_qp_kernel.c residual_sq) where the arrays allow it;
    False sends the caller to the tolerant check of :func:`_outside`."""
    if _qpk is None:
        return False
    try:
        return _qpk.residual_sq(x, None, None, lb, ub, None, None, None) == 0.0
    except (TypeError, ValueError, BufferError):  # not contiguous float64 arrays of one length
        return False


def _outside(values: list, lower: list, upper: list) -> int:
    """Index of the first value beyond [lower − tol, upper + tol], tol = FEASIBILITY_TOLERANCE · (1 + |value|),
    or −1. The common case (every value within its bounds) costs two ``max`` over ``map``."""
    if not values or (max(map(sub, values, upper)) <= 0.0 and max(map(sub, lower, values)) <= 0.0):
        return -1
    tol = FEASIBILITY_TOLERANCE
    for i, (v, lo, up) in enumerate(zip(values, lower, upper, strict=True)):
        if lo - v > tol * (1.0 + abs(v)) or v - up > tol * (1.0 + abs(v)):
            return i
    return -1


# --------------------------------------------------------------------------- daqp
class DaqpSolver(QPSolver):
    """Persistent ``daqp.Model``: ``setup`` once, ``update`` + ``solve`` every sample (warm active set).

    daqp 0.11's warm-started ``update`` returns NaN with success (flag 1) when a row of its working set has lost
    its bound to ±inf (a damper pair that left d_infl while it bound); the same QP is then set up anew and solved
    from a cold start (tests/test_broadphase.py), which costs nothing on the other samples."""

    name = "daqp"
    checks_finite = True
    # the rows and the box are checked by the guard: daqp 0.11 can report success (flag 1, one iteration, from
    # a warm active set) with rows violated by 1.0 when a row of A is zero or tiny (1e-18) and its bound
    # excludes 0, which its row normalisation cannot see (tests/test_row_properties.py)

    def __init__(self, n: int, m: int, primal_tol: float = 1e-10):
        super().__init__(n, m)
        import daqp

        self._daqp = daqp
        self._model = None
        self._bu = np.empty(n + m)
        self._bl = np.empty(n + m)
        self._sense = np.zeros(n + m, dtype=np.int32)
        self._eq = np.zeros(m, dtype=bool)
        self._any_eq = False
        self._settings = {"primal_tol": primal_tol, "iter_limit": 2000}

    def reset(self) -> None:
        self._model = None

    def solve(self, H, g, A, lo, up, lb, ub) -> Solution:
        t0 = time.perf_counter()
        n, bu, bl = self.n, self._bu, self._bl
        bu[:n] = ub
        bl[:n] = lb
        model: Any = self._model
        rebuild = model is None
        if self.m:
            bu[n:] = up
            bl[n:] = lo
            declared = self.equalities
            if declared is not None:
                eq = declared
            else:
                eq = np.equal(lo, up)
                if eq.any() or self._any_eq:  # the equality pattern decides the constraint senses
                    rebuild = rebuild or not np.array_equal(eq, self._eq)
        if rebuild:
            model = self._setup(H, g, A, eq if self.m else None)
            if model is None:
                return self._failed("failed", 0, t0)
        elif self.m:
            model.update(H, g, A, bu, bl)
        else:
            model.update(H, g, None, bu, bl)
        x, _, flag, info = model.solve()
        iterations = int(info["iterations"])
        finite = all_finite(x)
        if flag >= 1 and not rebuild and not finite:
            # daqp 0.11 after a warm update where a row of its working set lost its bound to ±inf: NaN with
            # success; the same QP from a cold start is solved (tests/test_broadphase.py)
            model = self._setup(H, g, A, self._eq if self.m else None)
            if model is None:
                return self._failed("failed", iterations, t0)
            x, _, flag, info = model.solve()
            iterations += int(info["iterations"])
            finite = all_finite(x)
        if flag < 1 or not finite:
            self._model = None  # a failed solve leaves a useless active set: start cold next time
            status = "infeasible" if flag == -1 else ("max_iter" if flag == -3 else "failed")
            return self._failed(status, iterations, t0)
        return Solution(x, "optimal", iterations, time.perf_counter() - t0, self.name, self.path)

    def _setup(self, H, g, A, eq) -> Any:
        """A new daqp.Model on the current bounds (constraint senses from ``eq``), or None when setup fails."""
        if eq is not None:
            self._eq = eq
            self._any_eq = bool(eq.any())
            self._sense[self.n :] = np.where(eq, 5, 0)
        model = self._daqp.Model()
        model.settings = self._settings
        flag, _ = model.setup(H, g, A, self._bu, self._bl, self._sense)
        self._model = model if flag >= 0 else None
        return self._model


# --------------------------------------------------------------------------- proxqp
class ProxqpSolver(QPSolver):
    """Persistent proxsuite dense QP (box constraints on), warm-started from the previous result."""

    name = "proxqp"

    def __init__(self, n: int, m: int, eps_abs: float = 1e-9):
        super().__init__(n, m)
        import proxsuite

        self._px = proxsuite.proxqp
        self._eps_abs = eps_abs
        self._qp = None
        self._l = np.empty(m)
        self._u = np.empty(m)
        self._lb = np.empty(n)
        self._ub = np.empty(n)
        self._solved = self._px.QPSolverOutput.PROXQP_SOLVED
        self._max_iter = self._px.QPSolverOutput.PROXQP_MAX_ITER_REACHED
        self._infeasible = self._px.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE

    def reset(self) -> None:
        self._qp = None

    def solve(self, H, g, A, lo, up, lb, ub) -> Solution:
        t0 = time.perf_counter()
        np.clip(lo, -BIG, BIG, out=self._l)
        np.clip(up, -BIG, BIG, out=self._u)
        np.clip(lb, -BIG, BIG, out=self._lb)
        np.clip(ub, -BIG, BIG, out=self._ub)
        qp = self._qp
        if qp is None:
            qp = self._px.dense.QP(self.n, 0, self.m, True)
            qp.settings.eps_abs = self._eps_abs
            qp.settings.eps_rel = 0.0
            qp.settings.verbose = False
            qp.settings.max_iter = 10000
            qp.init(H, g, None, None, A, self._l, self._u, self._lb, self._ub)
            qp.solve()
            # proxsuite 0.8 crashes when a warm start is requested before the first solve
            qp.settings.initial_guess = self._px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._qp = qp
        else:
            qp.update(H, g, None, None, A, self._l, self._u, self._lb, self._ub)
            qp.solve()
        res = qp.results
        status = res.info.status
        iterations = int(res.info.iter)
        x = np.array(res.x)
        if status == self._solved and np.all(np.isfinite(x)):
            return Solution(x, "optimal", iterations, time.perf_counter() - t0, self.name, self.path)
        self._qp = None
        code = "infeasible" if status == self._infeasible else "max_iter" if status == self._max_iter else "failed"
        return self._failed(code, iterations, t0)


# --------------------------------------------------------------------------- osqp
class OsqpSolver(QPSolver):
    """Persistent OSQP workspace on a dense sparsity pattern, updated in place each sample.

    OSQP takes bounds as rows, so its constraint matrix is [A; I] (m + n rows). The pattern is
    dense with explicit zeros, so every sample's values fit the workspace set up once.
    """

    name = "osqp"

    def __init__(self, n: int, m: int, eps: float = 1e-8):
        super().__init__(n, m)
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._sp = sp
        self._settings = {
            "eps_abs": eps,
            "eps_rel": 0.0,
            "polishing": False,
            "verbose": False,
            "max_iter": 20000,
            "warm_starting": True,
        }
        self._solver = None
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self._p_rows, self._p_cols = rows[order], cols[order]
        self._A = np.zeros((m + n, n))
        self._A[m:, :] = np.eye(n)
        self._l = np.empty(m + n)
        self._u = np.empty(m + n)
        self._ok = osqp.SolverStatus.OSQP_SOLVED
        self._inaccurate = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        self._infeasible = osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE
        self._max_iter = osqp.SolverStatus.OSQP_MAX_ITER_REACHED

    def reset(self) -> None:
        self._solver = None

    def _csc(self, dense_values: np.ndarray, rows: np.ndarray, n_rows: int):
        n = self.n
        counts = np.bincount(self._p_cols, minlength=n) if rows is self._p_rows else np.full(n, n_rows)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return self._sp.csc_matrix((dense_values, rows, indptr), shape=(n_rows, n))

    def solve(self, H, g, A, lo, up, lb, ub) -> Solution:
        t0 = time.perf_counter()
        m, n = self.m, self.n
        if m:
            self._A[:m] = A
            self._l[:m] = lo
            self._u[:m] = up
        self._l[m:] = lb
        self._u[m:] = ub
        np.clip(self._l, -BIG, BIG, out=self._l)
        np.clip(self._u, -BIG, BIG, out=self._u)
        Px = H[self._p_rows, self._p_cols]
        Ax = self._A.ravel(order="F")
        solver = self._solver
        if solver is None:
            solver = self._osqp.OSQP()
            P = self._csc(Px, self._p_rows, n)
            A_rows = np.tile(np.arange(m + n), n)
            A_csc = self._sp.csc_matrix((Ax, A_rows, np.arange(0, (m + n) * n + 1, m + n)), shape=(m + n, n))
            solver.setup(P, g, A_csc, self._l, self._u, **self._settings)
            self._solver = solver
        else:
            solver.update(q=g, l=self._l, u=self._u, Px=Px, Ax=Ax)
        res = solver.solve(raise_error=False)
        status = res.info.status_val
        iterations = int(res.info.iter)
        x = np.array(res.x[:n]) if res.x is not None else np.full(n, np.nan)
        if status in (self._ok, self._inaccurate) and np.all(np.isfinite(x)):
            code = "optimal" if status == self._ok else "inaccurate"
            return Solution(x, code, iterations, time.perf_counter() - t0, self.name, self.path)
        self._solver = None
        code = "infeasible" if status == self._infeasible else "max_iter" if status == self._max_iter else "failed"
        return self._failed(code, iterations, t0)


# --------------------------------------------------------------------------- generic
class QpsolversSolver(QPSolver):
    """Any backend through ``qpsolvers.solve_problem`` (a new problem every call, no warm start).

    Two-sided rows become G x ≤ h rows (each finite side one row) and rows with l = u equalities,
    as qpsolvers expects.
    """

    path = "qpsolvers"

    def __init__(self, n: int, m: int, backend: str):
        super().__init__(n, m)
        import qpsolvers

        self._qpsolvers = qpsolvers
        self.name = backend
        self._settings = dict(GENERIC_SETTINGS.get(backend, {}))
        self._sparse = backend not in qpsolvers.dense_solvers
        if self._sparse:
            import scipy.sparse as sp

            self._csc = sp.csc_matrix

    def solve(self, H, g, A, lo, up, lb, ub) -> Solution:
        t0 = time.perf_counter()
        qps = self._qpsolvers
        G = h = Aeq = beq = None
        if self.m:
            eq = lo == up
            has_up = np.isfinite(up) & ~eq
            has_lo = np.isfinite(lo) & ~eq
            if has_up.any() or has_lo.any():
                G = np.vstack([A[has_up], -A[has_lo]])
                h = np.concatenate([up[has_up], -lo[has_lo]])
            if eq.any():
                Aeq, beq = A[eq], up[eq]
        lbv = np.where(np.isfinite(lb), lb, -BIG)
        ubv = np.where(np.isfinite(ub), ub, BIG)
        if self._sparse:
            csc = self._csc
            H, G, Aeq = csc(H), (csc(G) if G is not None else None), (csc(Aeq) if Aeq is not None else None)
        problem = qps.Problem(H, g, G, h, Aeq, beq, lbv, ubv)
        try:
            with warnings.catch_warnings():  # qpsolvers warns on every non-solved status: the status says it
                warnings.simplefilter("ignore")
                sol = qps.solve_problem(problem, solver=self.name, **self._settings)
        except Exception as err:  # a backend error is a failed solve, never a crash
            log.debug("%s failed: %s", self.name, err)
            return self._failed("failed", 0, t0, f"QP backend {self.name} raised {type(err).__name__}: {err}")
        x = sol.x
        iterations = _iterations(sol.extras)
        usable = x is not None and bool(np.all(np.isfinite(x)))
        status = "optimal" if sol.found else _generic_status(sol.extras)
        if status not in ("optimal", "inaccurate") or not usable:
            status = "failed" if status in ("optimal", "inaccurate") else status
            return self._failed(status, iterations, t0, f"QP backend {self.name}: {sol.extras.get('status')}")
        return Solution(np.asarray(x, float), status, iterations, time.perf_counter() - t0, self.name, self.path)


def _generic_status(extras: dict) -> str:
    """The Solution status of a solve qpsolvers reports as not found, from the backend's own status (in
    ``extras["status"]``, e.g. clarabel's SolverStatus): "inaccurate" for an almost-solved or inaccurate
    result (its x is then checked by the guard like any other), "infeasible", "max_iter", else "failed"."""
    text = str(extras.get("status", "")).lower()
    if "infeasible" in text:
        return "infeasible"
    if "almost" in text or "inaccurate" in text or "reduced" in text:
        return "inaccurate"
    if "iter" in text:
        return "max_iter"
    return "failed"


def _iterations(extras: dict) -> int:
    for key in ("iterations", "iter", "num_iter"):
        if key in extras:
            try:
                return int(extras[key])
            except (TypeError, ValueError):
                return 0
    info = extras.get("info")
    for key in ("iter", "iterations"):
        value = getattr(info, key, None)
        if value is not None:
            return int(value)
    return 0


# --------------------------------------------------------------------------- registry
def installed_solvers() -> list[str]:
    """Backends qpsolvers finds on this machine (sorted)."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def known_solvers() -> list[str]:
    """Every backend name this layer knows, installed or not."""
    return sorted(set(INSTALL_HINTS) | set(installed_solvers()))


def solver_path(name: str) -> str:
    """'native' or 'qpsolvers' for an installed backend ``name`` (``qpsolvers:NAME`` is generic)."""
    return "native" if name in NATIVE_SOLVERS else "qpsolvers"


def check_solver(name: str | None) -> str:
    """The backend that ``name`` selects (DEFAULT_SOLVER for None), validated.

    Raises:
        SolverNotAvailable: a known backend that is not installed (names the pip package).
        UnknownNameError: a name no backend has.
    """
    if name is None:
        return DEFAULT_SOLVER
    backend = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    if backend in installed_solvers():
        return name
    if backend in INSTALL_HINTS:
        raise SolverNotAvailable(backend, INSTALL_HINTS[backend])
    raise UnknownNameError("QP solver", backend, known_solvers())


# --------------------------------------------------------------------------- rows that cannot bind, left out
#: problems with at least this many rows hand their backend only the rows with a finite bound (:class:`CompactRows`)
COMPACT_ROWS = 64
_FIRST_SLOTS = 16


class CompactRows(QPSolver):
    """A backend handed only the rows with a finite bound: a row with l = −inf and u = +inf (a damper's pair beyond
    d_infl, h = +inf) is no constraint, and such rows are most of a problem with many pairs, while a backend's cost
    grows with its rows (daqp's update: 36 µs for 1061 rows against 4.5 µs for 20, docs/performance.md).

    A row keeps its slot in the backend's problem while it stays bounded, so that the backend's warm start refers
    to the same rows; a row that leaves frees its slot (zero, unbounded), one that comes takes a free slot. When
    more rows are bounded than there are slots, the slots double and the backend is made again (a cold start).
    Declared equality rows keep the slots they first took. The rows left out cannot be violated, so the
    backend's own guard (which checked x against the rows it was given) answers for the whole problem. For an
    active-set backend (daqp: :func:`make_solver` wraps no other) a slot given to another row is one more row
    its warm working set may have to drop.

    Args:
        name: the backend (a name :func:`make_solver` takes).
        n: number of variables.
        m: number of rows of A.
    """

    checks_finite = checks_rows = checks_box = True  # the backend's guard checked them; the other rows are free

    def __init__(self, name: str, n: int, m: int):
        super().__init__(n, m)
        self._backend = name
        self.name = name
        self._inner: QPSolver | None = None
        self._cap = 0
        #: compile the slots' upkeep (qpik/_qp_kernel.c compact_rows) when the kernel is built
        self.native = _qpk is not None

    def reset(self) -> None:
        self._inner = None

    def _remake(self, A, lo, up) -> QPSolver:
        """A backend with room for the bounded rows (slots by doubling; a cold start)."""
        bounded = self._bounded(lo, up)
        cap = max(_FIRST_SLOTS, self._cap)
        while cap < int(bounded.sum()):
            cap *= 2
        self._cap = cap
        self._slot = np.full(self.m, -1.0)  # each row's slot in the backend's problem (−1: not handed on)
        self._used = np.zeros(cap)  # which slots are taken (0/1)
        self._A = np.zeros((cap, self.n))
        self._lo = np.full(cap, -np.inf)
        self._up = np.full(cap, np.inf)
        self._eq = None if self.equalities is None else self.equalities.astype(float)
        self._place(A, lo, up)
        inner = _backend(self._backend, self.n, cap)
        if self.equalities is not None:
            eq = np.zeros(cap, dtype=bool)
            eq[self._slot[self.equalities].astype(int)] = True
            inner.declare_equalities(eq)
        self._inner = inner
        return inner

    def _bounded(self, lo: np.ndarray, up: np.ndarray) -> np.ndarray:
        bounded = up < np.inf
        bounded |= lo > -np.inf
        if self.equalities is not None:
            bounded |= self.equalities
        return bounded

    def _place(self, A, lo, up) -> bool:
        """Free the slots of rows that lost their bounds, give free slots to rows that gained them, copy every
        bounded row to its slot; False when the slots are full (the caller makes the backend again)."""
        if self.native:
            return _qpk.compact_rows(A, lo, up, self._eq, self._slot, self._used, self._A, self._lo, self._up) == 0
        bounded, slot = self._bounded(lo, up), self._slot
        gone = np.flatnonzero(~bounded & (slot >= 0))
        if len(gone):
            s = slot[gone].astype(int)
            self._used[s] = 0.0
            self._A[s] = 0.0
            self._lo[s] = -np.inf
            self._up[s] = np.inf
            slot[gone] = -1.0
        new = np.flatnonzero(bounded & (slot < 0))
        if len(new):
            free = np.flatnonzero(self._used == 0.0)
            if len(free) < len(new):
                return False
            slot[new] = free[: len(new)]
            self._used[free[: len(new)]] = 1.0
        rows = np.flatnonzero(bounded)
        s = slot[rows].astype(int)
        self._A[s] = A[rows]
        self._lo[s] = lo[rows]
        self._up[s] = up[rows]
        return True

    def solve(self, H, g, A, lo, up, lb, ub) -> Solution:
        inner = self._inner
        if inner is None or not self._place(A, lo, up):
            inner = self._remake(A, lo, up)
        return inner.solve(H, g, self._A, self._lo, self._up, lb, ub)


def make_solver(name: str | None, n: int, m: int) -> QPSolver:
    """A QP solver for n variables and m rows: the native persistent path when there is one; daqp from
    :data:`COMPACT_ROWS` rows on wrapped in :class:`CompactRows` (it sees only the bounded rows). The other
    backends get every row: their warm starts hold a dual per row, which a slot given to another row would
    mislead (proxqp then declared feasible problems infeasible).

    Args:
        name: backend name (None: DEFAULT_SOLVER); ``qpsolvers:NAME`` forces the generic path.
        n: number of variables.
        m: number of rows of A.

    Raises:
        SolverNotAvailable, UnknownNameError: see :func:`check_solver`.
    """
    name = check_solver(name)
    if m >= COMPACT_ROWS and name == "daqp":
        return CompactRows(name, n, m)
    return _backend(name, n, m)


def _backend(name: str, n: int, m: int) -> QPSolver:
    """The backend ``name`` (checked) for n variables and m rows."""
    if name.startswith("qpsolvers:"):
        return QpsolversSolver(n, m, name.split(":", 1)[1])
    if name == "daqp":
        return DaqpSolver(n, m)
    if name == "proxqp":
        return ProxqpSolver(n, m)
    if name == "osqp":
        return OsqpSolver(n, m)
    return QpsolversSolver(n, m, name)


def solver_table() -> list[str]:
    """One line per known backend: installed or not, and the path qpik uses for it."""
    installed = set(installed_solvers())
    lines = []
    for name in known_solvers():
        if name in installed:
            path = "native persistent (warm start)" if name in NATIVE_SOLVERS else "qpsolvers generic"
            default = "  [default]" if name == DEFAULT_SOLVER else ""
            lines.append(f"{name:12s} installed      {path}{default}")
        else:
            lines.append(f"{name:12s} not installed  pip install {INSTALL_HINTS.get(name, name)}")
    return lines
