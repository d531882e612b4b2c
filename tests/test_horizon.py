"""The receding-horizon problem (qpik.problem.horizon) and the ``mpc`` preset.

What is checked: one stage is the one-step problem exactly; the condensed objective is the stacked stages'
least squares; the stage model is first order in the plan (its error shrinks quadratically); a warm start
changes the iterations, not the step; a horizon QP that fails hands over to the one-step problem; moving
obstacles are predicted per stage and put back; the dampers' faster stage rows are their rows; bad settings are
refused by name; ``qpik run -c mpc`` gives the run object of every controller.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from qpik import HorizonProblem, KinematicState, Level
from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.exceptions import InputError
from qpik.geometry import Sphere
from qpik.problem.horizon import _NO_ACTIVE, state_gain
from qpik.runs import RUN_KEYS, execute, prepare_run
from qpik.tasks import FrameTask, PathTask


def _advance(controller, scenario, state, steps: int) -> None:
    model = scenario.robot.model
    for k in range(1, steps + 1):
        result = controller.step(state, scenario.path.reference(k))
        state.update(pin.integrate(model, state.q, result.dq))


@pytest.mark.parametrize("scene", ["panda-sphere", "paper"])
def test_one_stage_is_the_one_step_problem(scene):
    steps = 120 if scene == "panda-sphere" else 90
    qp = execute(prepare_run(scene, "qp", None, {}), steps=steps).trajectory
    mpc = execute(prepare_run(scene, "mpc", None, {"horizon": 1}), steps=steps).trajectory
    assert np.abs(qp.q - mpc.q).max() < 1e-12


@pytest.fixture(scope="module")
def near_sphere():
    """The mpc preset on panda-sphere (4 stages of 3 samples) after 130 cycles, the hand held by the sphere."""
    scenario, controller = prepare_run("panda-sphere", "mpc", None, {"horizon": 4, "stride": 3})
    state = KinematicState(scenario.robot, scenario.q0)
    controller.reset(state)
    _advance(controller, scenario, state, 130)
    return scenario, controller, state


def test_the_condensed_objective_is_the_stacked_stages_least_squares(near_sphere):
    scenario, controller, state = near_sphere
    mpc, dt = controller.method, scenario.dt
    one = mpc._ready(state, dt)
    stages = mpc._linearise(state, dt)
    mpc.preview(0)
    H0, g0, *_ = one.rows(state, dt)
    H, g = mpc._objective(state, stages, np.array(H0), np.array(g0))
    N, nv = mpc.horizon, mpc.nv
    # the stacked residuals of stages 1 … N − 1 over u = [u_0; …; u_{N−1}], p_s = o_s + Σ_{j<s} u_j
    w = mpc._terms.rows.w
    kappa = np.concatenate([np.full(s.task.dim, s.task.gain) for s in mpc._terms.tasks])
    H_ref = np.zeros((N * nv, N * nv))
    g_ref = np.zeros(N * nv)
    H_ref[:nv, :nv], g_ref[:nv] = H0, g0
    for s, st in enumerate(stages, start=1):
        o = pin.difference(scenario.robot.model, st.q, state.q)
        M = np.zeros((len(st.b), N * nv))
        for j in range(s):
            M[:, j * nv : (j + 1) * nv] = kappa[:, None] * st.A
        M[:, s * nv : (s + 1) * nv] = st.A
        c = kappa * (st.A @ o) - st.b
        W = mpc._stage_weight(s) * st.weight * w
        H_ref += M.T @ (W[:, None] * M)
        g_ref += M.T @ (W * c)
        H_ref[s * nv : (s + 1) * nv, s * nv : (s + 1) * nv] += mpc.damping * np.eye(nv)
    assert np.abs(H - H_ref).max() < 1e-10 * max(1.0, np.abs(H_ref).max())
    assert np.abs(g - g_ref).max() < 1e-10 * max(1.0, np.abs(g_ref).max())


def test_the_stage_model_is_first_order_in_the_plan(near_sphere, rng):
    scenario, controller, state = near_sphere
    mpc, dt, model = controller.method, scenario.dt, scenario.robot.model
    stages = mpc._linearise(state, dt)
    s, st = 2, stages[1]  # stage 2, from the state the plan predicts after u_0 and u_1
    damper = controller.damper
    direction = rng.normal(size=(2, mpc.nv))
    task_errors, row_errors = [], []
    probe = KinematicState(scenario.robot, st.q)
    for scale in (1e-2, 1e-3):
        p = scale * direction.sum(axis=0)  # the deviation p_s = u_0 + u_1 from the linearisation point
        probe.update(pin.integrate(model, st.q, p))
        mpc.preview(s * mpc.stride)
        e = controller.task.error(probe)
        G = damper.evaluate(probe, dt * mpc.stride)
        rows = np.isfinite(st.rows.h) & np.isfinite(G.h)
        assert rows.any()
        # the task: ê − Ĵ p against e(q̂ ⊕ p); the damper: ĥ − γ Ĝ p against h(q̂ ⊕ p)
        task_errors.append(np.abs(st.b - st.A @ p - e).max())
        gamma = state_gain(damper, len(st.rows.h))
        row_errors.append(np.abs(st.rows.h[rows] - gamma[rows] * (st.rows.G[rows] @ p) - G.h[rows]).max())
    assert task_errors[1] < task_errors[0] / 30 and row_errors[1] < row_errors[0] / 30


def test_a_warm_start_changes_the_iterations_not_the_step():
    runs = {}
    for warm in (True, False):
        scenario, controller = prepare_run("panda-sphere", "mpc", None, {"horizon": 6, "stride": 4})
        state = KinematicState(scenario.robot, scenario.q0)
        controller.reset(state)
        steps, iterations = [], 0
        for k in range(1, 161):
            if not warm:
                controller.method._active = _NO_ACTIVE
            result = controller.step(state, scenario.path.reference(k))
            state.update(pin.integrate(scenario.robot.model, state.q, result.dq))
            steps.append(result.dq)
            iterations += result.iterations
        runs[warm] = (np.array(steps), iterations)
    assert np.abs(runs[True][0] - runs[False][0]).max() < 1e-8
    assert runs[True][1] < 0.7 * runs[False][1]


def test_a_failed_horizon_hands_over_to_the_one_step_problem(near_sphere):
    scenario, controller, state = near_sphere
    mpc = controller.method
    mpc._solve_daqp = lambda qp: (None, 0)  # the horizon QP without a solution
    try:
        result = mpc.solve(state, scenario.dt)
    finally:
        del mpc._solve_daqp
    one = mpc.one_step.solve(state, scenario.dt)
    assert result.info["horizon_fallback"] == 1.0 and mpc.plan is None
    assert np.array_equal(result.dq, one.dq) and result.status == one.status
    assert "horizon QP failed" in result.message


def test_moving_obstacles_are_predicted_per_stage_and_put_back():
    scenario, controller = prepare_run("panda-sphere", "mpc", None, {"horizon": 3, "stride": 2})
    damper = controller.damper
    sphere = dataclasses.replace(scenario.obstacles[0], velocity=np.array([0.0, 0.0, 0.5]))
    controller.set_obstacles([sphere])
    seen = []
    original = damper.set_obstacles

    def spy(obstacles):
        seen.append(float(obstacles[0].center3[2]))
        original(obstacles)

    damper.set_obstacles = spy
    state = KinematicState(scenario.robot, scenario.q0)
    controller.reset(state)
    controller.step(state, scenario.path.reference(1))
    z, dt = float(sphere.center3[2]), scenario.dt
    # stages 1 and 2 start 1 and 3 samples from now; then the sphere of this sample is put back
    assert seen == pytest.approx([z + 0.5 * dt * 1, z + 0.5 * dt * 3, z], abs=1e-12)
    assert float(damper.obstacles[0].center3[2]) == z


def test_the_dampers_stage_rows_are_their_rows():
    for scene in ("panda-sphere", "ur5-box"):
        run = prepare_run(scene, "qp", None, {})
        trajectory = execute(run).trajectory
        damper = run.controller.damper
        state = KinematicState(run.scenario.robot, run.scenario.q0)
        active = 0
        for q in trajectory.q[::15]:
            state.update(q)
            full, lean = damper.evaluate(state, 0.01), damper.influence_rows(state, 0.01)
            rows = np.isfinite(full.h)
            assert np.array_equal(rows, np.isfinite(lean.h))
            # to coal's accuracy (its searches start from the shapes' last ones: the two paths measure different
            # pairs before, so their witness points agree to its tolerance, not to rounding)
            assert np.abs(full.G[rows] - lean.G[rows]).max(initial=0.0) < 1e-4
            assert np.abs(full.h[rows] - lean.h[rows]).max(initial=0.0) < 1e-9
            active += int(rows.sum())
        assert active > 20


@pytest.mark.parametrize("stride", [1, 3])
def test_relinearising_less_often_evaluates_fewer_rows(stride):
    scenario, controller = prepare_run("panda-sphere", "mpc", None, {"horizon": 8, "stride": stride, "relinearise": 3})
    mpc = controller.method
    state = KinematicState(scenario.robot, scenario.q0)
    controller.reset(state)
    controller.step(state, scenario.path.reference(1))
    terms, calls = mpc._terms, []
    original = terms.inequality_rows
    terms.inequality_rows = lambda *args: (calls.append(1), original(*args))[1]
    counts = []
    for k in range(2, 32):
        calls.clear()
        result = controller.step(state, scenario.path.reference(k))
        state.update(pin.integrate(scenario.robot.model, state.q, result.dq))
        counts.append(len(calls))
    # the 7 later stages' rows, each kept 3 cycles: 7/3 evaluations per cycle (the last stage's are new every
    # cycle when stages are one sample long)
    assert max(counts) <= 4 and np.mean(counts) == pytest.approx(7 / 3 + (2 / 3 if stride == 1 else 0), abs=0.4)


def _level(robot):
    hand = FrameTask(robot, "panda_hand", rows="position")
    damper = VelocityDamper(robot, [Sphere("ball", (0.5, 0.0, 0.5), 0.05)], d_s=0.02, d_infl=0.1, xi=0.04)
    return Level(tasks=[hand], constraints=[damper, JointPositionLimits(robot), VelocityLimits(robot)])


def test_bad_settings_are_refused_by_name():
    scenario, _ = prepare_run("panda-sphere", "qp", None, {})
    robot = scenario.robot
    level = _level(robot)
    for kwargs, words in (
        ({"horizon": 0}, "horizon must be a whole number"),
        ({"damping": 0.0}, "damping must be a number > 0"),
        ({"stage_weight": -1.0}, "stage_weight must be a finite number > 0"),
        ({"preview": 3}, "preview must be callable"),
    ):
        with pytest.raises(InputError, match=words):
            HorizonProblem(robot, level, **kwargs)
    path = PathTask(robot, "panda_hand", scenario.path, rows="position")
    with pytest.raises(InputError, match="auxiliary variables"):
        HorizonProblem(robot, Level(tasks=[path]))
    with pytest.raises(InputError, match="horizon must be in"):
        prepare_run("panda-sphere", "mpc", None, {"horizon": "0"})


def test_the_command_line_runs_mpc_with_the_keys_of_every_run():
    out = subprocess.run(
        [sys.executable, "-m", "qpik.cli", "run", "paper", "-c", "mpc", "--steps", "30", "--json", "-"],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    row = json.loads(out.stdout)
    assert set(RUN_KEYS) <= set(row) and row["controller"] == "mpc" and row["params"]["horizon"] == 8
    bad = subprocess.run(
        [sys.executable, "-m", "qpik.cli", "run", "paper", "-c", "mpc", "--set", "stride=0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert bad.returncode == 2 and "stride must be in" in bad.stderr and "Traceback" not in bad.stderr
