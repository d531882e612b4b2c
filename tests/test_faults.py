"""Fault injection: backends that raise, return no solution or are slow; singular Jacobians; a start
inside an obstacle. The controller reports a status and falls back safely; the simulation goes on."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from qpik.geometry import Circle
from qpik.metrics import compute_metrics
from qpik.presets import make_controller
from qpik.problem import cascade as cascade_module
from qpik.problem import weighted as weighted_module
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.solvers import DaqpSolver, Solution
from qpik.state import KinematicState

PAPER = load_scenario("paper")


class RaisingDaqp(DaqpSolver):
    """daqp that raises on every third solve (the others are real)."""

    calls = 0

    def solve(self, H, g, A, lo, up, lb, ub):
        type(self).calls += 1
        if type(self).calls % 3 == 0:
            raise RuntimeError("backend exploded")
        return super().solve(H, g, A, lo, up, lb, ub)


class NoSolutionDaqp(DaqpSolver):
    """daqp that reports every problem as infeasible."""

    def solve(self, H, g, A, lo, up, lb, ub):
        return Solution(np.zeros(self.n), "infeasible", 0, 0.0, self.name, self.path)


class NanDaqp(DaqpSolver):
    """daqp that claims success with a NaN solution."""

    def solve(self, H, g, A, lo, up, lb, ub):
        return Solution(np.full(self.n, np.nan), "optimal", 1, 0.0, self.name, self.path)


class SlowDaqp(DaqpSolver):
    """daqp that takes 2 ms longer than it needs."""

    def solve(self, H, g, A, lo, up, lb, ub):
        time.sleep(0.002)
        return super().solve(H, g, A, lo, up, lb, ub)


@pytest.fixture
def inject(monkeypatch):
    """``inject(name, cls)``: controller ``name`` whose every QP (main, relaxation, HQP levels) is solved by
    ``cls``, a real daqp backend with a fault added."""

    def build(name, cls, scenario=PAPER):
        def make(solver_name, n, m):
            return cls(n, m)

        monkeypatch.setattr(weighted_module, "make_solver", make)
        monkeypatch.setattr(cascade_module, "make_solver", make)
        # hqp solves a level in closed form whenever that point lies strictly inside the box; a velocity box
        # that binds at every sample makes it call its QP backend at every sample
        return make_controller(name, scenario, {"velocity_scale": 0.01} if name == "hqp" else None)

    return build


@pytest.mark.parametrize("name", ["qp", "hqp"])
def test_a_backend_that_raises_gives_a_failed_status_and_the_run_goes_on(inject, name):
    controller = inject(name, RaisingDaqp)
    traj = simulate(controller, steps=30)
    assert traj.completed_steps == 30
    assert np.all(np.isfinite(traj.q))
    assert set(traj.status) - {"ok"}, traj.status  # the faults are reported
    assert compute_metrics(traj).min_clearance_links > 0


@pytest.mark.parametrize("cls", [NoSolutionDaqp, NanDaqp])
@pytest.mark.parametrize("name", ["qp", "hqp"])
def test_no_solution_means_zero_step_and_failed_status(inject, name, cls):
    controller = inject(name, cls)
    state = KinematicState(PAPER.robot, PAPER.q0)
    result = controller.step(state, PAPER.path.reference(1))
    # qp: "failed"; hqp: a lower level without solution keeps the point of the levels above ("relaxed",
    # here Δq = 0 since level 1 is met at rest), a level-1 failure is "failed"
    assert result.status == "failed" if name == "qp" else result.status in ("failed", "relaxed")
    np.testing.assert_array_equal(result.dq, 0.0)
    assert result.message


def test_a_slow_backend_is_timed_not_fatal(inject):
    fast = compute_metrics(simulate(make_controller("qp", PAPER), steps=20))
    slow = compute_metrics(simulate(inject("qp", SlowDaqp), steps=20))
    assert slow.completed_steps == 20 and slow.statuses == {"ok": 20}
    assert slow.joint_path_length == pytest.approx(fast.joint_path_length, rel=1e-9)
    assert slow.step_time_median_us > fast.step_time_median_us + 1500


@pytest.mark.parametrize("name", ["pinv", "gpm", "ejm-newton"])
def test_singular_jacobian_is_a_status(name):
    state = KinematicState(PAPER.robot, np.zeros(4))  # stretched: rank J_E = 1
    result = make_controller(name, PAPER).step(state, PAPER.path.reference(1))
    assert np.all(np.isfinite(result.dq))
    assert result.status in ("singular", "failed", "max_iter", "ok")
    if result.status != "ok":
        assert result.message


def test_pinv_with_a_non_finite_step_reports_it_without_numpy_warnings():
    """A step whose J⁺ e is not finite (here a reference at infinity) is a "singular" status with Δq = 0,
    never a non-finite Δq with status "ok", and numpy's RuntimeWarnings stay inside the controller."""
    import warnings

    from qpik.paths import Reference

    state = KinematicState(PAPER.robot, PAPER.q0)
    far = Reference(k=1, t=0.01, position=np.array([np.inf, 0.0, 0.0]), angle=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = make_controller("pinv", PAPER).step(state, far)
    assert result.status == "failed" and np.all(result.dq == 0.0)
    assert "non-finite" in result.message and "M_E" in result.message  # the input is named, not J Jᵀ


@pytest.mark.parametrize("name", ["qp", "hqp"])
def test_start_inside_an_obstacle_is_diagnosed_and_left(name):
    # a second circle swallowing part of link 2 at θ0
    inside = dataclasses.replace(PAPER, obstacles=(*PAPER.obstacles, Circle("blob", center=(1.8, 4.2), radius=0.3)))
    traj = simulate(make_controller(name, inside), steps=40)
    m = compute_metrics(traj)
    assert traj.clearance_links[0] < 0  # the start penetrates
    assert m.completed_steps == 40 and np.all(np.isfinite(traj.q))
    assert traj.status[0] == "relaxed"
    assert traj.clearance_links[-1] > traj.clearance_links[0]
    first = make_controller(name, inside).step(KinematicState(inside.robot, inside.q0), inside.path.reference(1))
    assert first.conflicts == ("damper:link2/blob",) and "damper:link2/blob" in first.message
