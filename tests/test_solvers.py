"""The QP layer: every installed backend solves the same problems, native paths persist, errors name the fix."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.exceptions import SolverNotAvailable, UnknownNameError
from qpik.solvers import (
    DEFAULT_SOLVER,
    INSTALL_HINTS,
    NATIVE_SOLVERS,
    DaqpSolver,
    check_solver,
    installed_solvers,
    make_solver,
    solver_table,
)

BACKENDS = installed_solvers() + [f"qpsolvers:{n}" for n in NATIVE_SOLVERS if n in installed_solvers()]
TOL = {"osqp": 1e-5, "qpsolvers:osqp": 1e-5, "qpsolvers:proxqp": 1e-6}


def _problem(seed: int, n: int = 4, m: int = 6):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(2, n))
    H = J.T @ J + 1e-2 * np.eye(n)
    g = -J.T @ rng.normal(scale=0.05, size=2)
    A = rng.normal(size=(m, n))
    lo = np.full(m, -np.inf)
    up = rng.uniform(-0.005, 0.02, size=m)
    up[1] = np.inf  # an inactive row
    lo[m - 1] = up[m - 1] = 0.001  # an equality
    lb, ub = np.full(n, -0.05), np.full(n, 0.05)
    return H, g, A, lo, up, lb, ub


def _reference(H, g, A, lo, up, lb, ub):
    import daqp

    n = len(g)
    sense = np.zeros(n + len(up), dtype=np.int32)
    sense[n:][lo == up] = 5
    x, _, flag, _ = daqp.solve(H, g, A, np.concatenate([ub, up]), np.concatenate([lb, lo]), sense, primal_tol=1e-12)
    assert flag == 1
    return x


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_solves_the_same_problems(backend):
    solver = make_solver(backend, 4, 6)
    for seed in range(4):
        problem = _problem(seed)
        sol = solver.solve(*problem)
        assert sol.ok, (backend, seed, sol.status)
        x_ref = _reference(*problem)
        assert np.max(np.abs(sol.x - x_ref)) < TOL.get(backend, 1e-7), (backend, seed)
        A, lo, up = problem[2:5]
        assert np.all(A @ sol.x <= up + 1e-6) and np.all(A @ sol.x >= lo - 1e-6)
        assert sol.solver == backend.split(":")[-1]
        generic = backend.startswith("qpsolvers:") or backend not in NATIVE_SOLVERS
        assert sol.path == ("qpsolvers" if generic else "native")


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_problem_is_a_status_not_a_crash(backend):
    H, g, A, lo, up, lb, ub = _problem(0)
    A = np.vstack([A[:5], A[0]])
    lo, up = lo.copy(), up.copy()
    lo[5], up[5] = up[0] + 1.0, np.inf  # A0 x ≤ u0 and A0 x ≥ u0 + 1
    sol = make_solver(backend, 4, 6).solve(H, g, A, lo, up, lb, ub)
    assert not sol.ok
    assert np.all(np.isfinite(sol.x))


@pytest.mark.parametrize("backend", [b for b in NATIVE_SOLVERS if b in installed_solvers()])
def test_native_solver_keeps_its_workspace_and_recovers(backend):
    solver = make_solver(backend, 4, 6)
    problem = _problem(1)
    solver.solve(*problem)
    workspace = {"daqp": "_model", "proxqp": "_qp", "osqp": "_solver"}[backend]
    first = getattr(solver, workspace)
    solver.solve(*_problem(2))
    assert getattr(solver, workspace) is first  # updated in place, not rebuilt
    H, g, A, lo, up, lb, ub = problem
    bad_lo, bad_up = lo.copy(), up.copy()
    bad_lo[0], bad_up[0] = 1.0, 2.0  # |A0 x| ≤ 0.05·‖A0‖₁ < 1 inside the box: infeasible
    assert not solver.solve(H, g, A, bad_lo, bad_up, lb, ub).ok
    assert solver.solve(*problem).ok  # a failure never poisons the next sample


@pytest.mark.parametrize("backend", BACKENDS)
def test_declared_equalities_give_the_detected_solution(backend):
    detected, declared = make_solver(backend, 4, 6), make_solver(backend, 4, 6)
    rows = np.zeros(6, dtype=bool)
    rows[5] = True  # _problem's equality row
    declared.declare_equalities(rows)
    for seed in range(3):
        problem = _problem(seed)
        a, b = detected.solve(*problem), declared.solve(*problem)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=TOL.get(backend, 1e-7))
    with pytest.raises(ValueError, match="5 flags for 6 rows"):
        declared.declare_equalities(np.zeros(5, dtype=bool))


def test_a_backend_subclass_with_its_own_solve_is_checked_for_finiteness():
    class Nan(DaqpSolver):
        def solve(self, H, g, A, lo, up, lb, ub):
            sol = super().solve(H, g, A, lo, up, lb, ub)
            return type(sol)(sol.x * np.nan, sol.status, sol.iterations, sol.solve_time, sol.solver, sol.path)

    assert DaqpSolver.checks_finite and not Nan.checks_finite
    sol = Nan(4, 6).solve(*_problem(0))
    assert sol.status == "failed" and np.all(sol.x == 0.0)


def test_daqp_without_rows():
    solver = DaqpSolver(3, 0)
    H, g = np.eye(3), np.array([1.0, -1.0, 0.0])
    for _ in range(3):
        sol = solver.solve(H, g, np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.full(3, -0.5), np.full(3, 0.5))
        assert sol.ok and np.allclose(sol.x, [-0.5, 0.5, 0.0])


def test_unknown_and_missing_backends_name_the_fix():
    missing = [n for n in INSTALL_HINTS if n not in installed_solvers()]
    if missing:
        with pytest.raises(SolverNotAvailable) as err:
            make_solver(missing[0], 2, 0)
        assert INSTALL_HINTS[missing[0]] in str(err.value)
    with pytest.raises(UnknownNameError) as err:
        check_solver("daqpp")
    assert "daqp" in str(err.value)
    assert check_solver(None) == DEFAULT_SOLVER


def test_solver_table_lists_backends_and_paths():
    lines = solver_table()
    for name in installed_solvers():
        (line,) = [ln for ln in lines if ln.split()[0] == name]
        assert "installed" in line
        assert ("native" in line) == (name in NATIVE_SOLVERS)
    assert any("not installed" in ln and "pip install" in ln for ln in lines) or len(lines) == len(installed_solvers())
