"""EJM (paper eqs. 3.1–3.5): THEORY §5 vectors, null space, second derivatives, iterations, short runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import step_beside_the_preset

from qpik.cli import main
from qpik.controllers.ejm import (
    PinocchioExtended,
    PlanarExtended,
    adjugate,
    adjugate_derivative,
    adjugate_nullspace,
    adjugate_nullspace_derivative,
)
from qpik.exceptions import InputError, UnknownNameError
from qpik.metrics import compute_metrics
from qpik.presets import make_controller
from qpik.presets.base import ReferenceTarget
from qpik.runs import scene_controller_settings
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.state import KinematicState
from tests.test_potentials import arm5_scene


def scene_controller(name, scenario, params=None):
    """Controller ``name`` with the scene's defaults under ``params``, as ``qpik run`` builds it (the paper's
    scenes run the faithful method, ``limit_step=False``: EJM's first-sample jump is kept, flagged)."""
    return make_controller(name, scenario, {**scene_controller_settings(scenario, name)[0], **(params or {})})


def _evaluator(cls, scenario, task, objective, hessian="analytic"):
    args = (scenario.robot, scenario.obstacles, scenario.links, task, scenario.control_points)
    return cls(*args, objective, hessian, 1e-6)


def _evaluators(scenario, objective, hessian="analytic"):
    task = scenario.task()
    return [_evaluator(cls, scenario, task, objective, hessian) for cls in (PinocchioExtended, PlanarExtended)]


def _aim(scenario, task, reference):
    """Set the task's target from a path reference (as the presets do)."""
    ReferenceTarget(task, scenario.q0).set(reference)


def _fd(f, q, h=1e-6):
    return np.stack([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(len(q))], axis=-1)


@pytest.fixture(scope="module")
def arm3d_scene(tmp_path_factory):
    """A 5-joint spatial arm, 3D position task (m = 3, r = 2), a sphere near its elbow."""
    return arm5_scene(tmp_path_factory.mktemp("arm"), samples=10, ball_offset_y=0.3)


# ----------------------------------------------------------------------------- THEORY §5
@pytest.mark.parametrize("kind", ["pinocchio", "planar"])
def test_theory_vectors(paper, kind):
    ev = _evaluators(paper, "points")[0 if kind == "pinocchio" else 1]
    _aim(paper, ev.task, paper.path.reference(0))
    s = ev.evaluate(paper.q0)
    np.testing.assert_allclose(
        s.JE, [[0, -1.732051, -2.732051, -1.732051], [-5.464102, -4.464102, -2.732051, -1]], atol=1e-6
    )
    assert s.det_ja == pytest.approx(-9.464102, abs=1e-6)
    np.testing.assert_allclose(s.N, [[7.464102, 6], [-14.928203, -9.464102], [9.464102, 0], [0, 9.464102]], atol=1e-6)
    assert s.g == pytest.approx(1.546918, abs=1e-6)
    np.testing.assert_allclose(s.grad, [4.000873, 3.577854, 2, 0], atol=1e-6)
    np.testing.assert_allclose(s.fc, [-4.619811, -9.855938], atol=1e-6)
    np.testing.assert_allclose(
        s.Jc, [[-26.112082, -29.325168, -9.854660, 3.155709], [-64.952327, -66.163572, -34.413510, 8.621089]], atol=1e-6
    )
    assert np.linalg.det(s.J_ext) == pytest.approx(-2205.485, abs=1e-3)
    np.testing.assert_allclose(s.e, 0, atol=1e-12)


# ----------------------------------------------------------------------------- null space (eq. 3.3)
@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_adjugate_and_its_derivative(m):
    rng = np.random.default_rng(m)
    n = 6
    for _ in range(3):
        A = rng.normal(size=(m, m))
        np.testing.assert_allclose(A @ adjugate(A), np.linalg.det(A) * np.eye(m), atol=1e-12)
        dA = rng.normal(size=(m, m, n))
        t = rng.normal(size=n)

        def adj_at(x, A=A, dA=dA):
            return adjugate(A + dA @ x)

        np.testing.assert_allclose(adjugate_derivative(A, dA) @ t, _fd(adj_at, np.zeros(n)) @ t, atol=1e-7)


def test_adjugate_is_exact_at_a_singular_matrix():
    A = np.array([[1.0, 2.0], [2.0, 4.0]])
    np.testing.assert_allclose(adjugate(A), [[4, -2], [-2, 1]])
    A3 = np.array([[1.0, 2, 3], [2, 4, 6], [0, 1, 1]])
    np.testing.assert_allclose(A3 @ adjugate(A3), 0, atol=1e-12)


@pytest.mark.parametrize("name", ["paper", "paper-g2", "paper-g3"])
def test_nullspace_on_random_configurations(name):
    scenario = load_scenario(name)
    task = scenario.task()
    rng = np.random.default_rng(12)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, scenario.robot.nv)
        JE = task.jacobian(KinematicState(scenario.robot, q))
        N, det = adjugate_nullspace(JE)
        np.testing.assert_allclose(JE @ N, 0, atol=1e-12)
        m = JE.shape[0]
        assert det == pytest.approx(np.linalg.det(JE[:, :m]), abs=1e-12)
        np.testing.assert_allclose(N[m:], -det * np.eye(N.shape[1]), atol=1e-15)


def test_nullspace_derivative_matches_finite_differences(paper):
    task = paper.task()
    st = KinematicState(paper.robot)
    rng = np.random.default_rng(13)

    def JE_at(x):
        st.update(x)
        return task.jacobian(st)

    for _ in range(3):
        q = rng.uniform(-2, 2, 4)
        dJE = _fd(JE_at, q)
        dN = adjugate_nullspace_derivative(JE_at(q), dJE)
        np.testing.assert_allclose(dN, _fd(lambda x: adjugate_nullspace(JE_at(x))[0], q), atol=1e-6)


def test_too_few_joints_is_an_input_error():
    with pytest.raises(InputError, match="n > m"):
        adjugate_nullspace(np.eye(2))


# ----------------------------------------------------------------------------- J_c = ∂f_c/∂θ
def _clear_configs(scenario, count, seed, spread=0.3):
    rng = np.random.default_rng(seed)
    links = scenario.link_distances()
    out = []
    while len(out) < count:
        q = scenario.q0 + spread * rng.standard_normal(scenario.robot.nv)
        if links.evaluate(KinematicState(scenario.robot, q), with_rows=False).d.min() > 0.05:
            out.append(q)
    return out


@pytest.mark.parametrize("objective", ["points", "segments"])
def test_planar_path_equals_pinocchio_path(paper, objective):
    pin_ev, planar_ev = _evaluators(paper, objective)
    _aim(paper, pin_ev.task, paper.path.reference(7))  # the task both evaluators read
    for q in _clear_configs(paper, 5, 14):
        a, b = pin_ev.evaluate(q), planar_ev.evaluate(q)
        for name in ("e", "JE", "N", "det_ja", "g", "grad", "fc"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-10, atol=1e-10, err_msg=name)
        np.testing.assert_allclose(a.Jc, b.Jc, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("kind", [0, 1])
def test_analytic_Jc_matches_finite_differences_of_fc(paper, kind):
    ev = _evaluators(paper, "points")[kind]
    _aim(paper, ev.task, paper.path.reference(0))
    for q in _clear_configs(paper, 4, 15):
        s = ev.evaluate(q)
        np.testing.assert_allclose(s.Jc, _fd(ev.fc, q), rtol=1e-6, atol=1e-5)


def test_general_path_on_pose_task_and_3d_arm(arm3d_scene):
    g3 = load_scenario("paper-g3")  # planar pose task: m = 3, r = 1, orientation row
    for scenario in (g3, arm3d_scene):
        task = scenario.task()
        ev = _evaluator(PinocchioExtended, scenario, task, "points")
        with pytest.raises(InputError):
            _evaluator(PlanarExtended, scenario, task, "points")
        _aim(scenario, task, scenario.path.reference(1))
        for q in _clear_configs(scenario, 3, 16, spread=0.1):
            s = ev.evaluate(q)
            np.testing.assert_allclose(s.JE @ s.N, 0, atol=1e-12)
            np.testing.assert_allclose(s.Jc, _fd(ev.fc, q), rtol=1e-5, atol=1e-5)
            assert s.Jc.shape == (scenario.robot.nv - task.dim, scenario.robot.nv)


# ----------------------------------------------------------------------------- iterations
def test_transpose_iteration_converged_samples_meet_eps_d(paper):
    eps_d = 1e-3
    c = scene_controller("ejm", paper, {"eps_d": eps_d})
    traj = simulate(c, paper, steps=12)
    # every sample converged; the first one's jump exceeds q̇_max dt and is kept, flagged
    assert list(traj.status) == ["over_velocity"] + ["ok"] * 11
    assert np.all(traj.info["eps_norm"] <= eps_d)
    assert np.all(traj.tracking_error[1:] <= eps_d)
    assert traj.iterations.min() > 1
    # the first sample jumps to the nearest optimum of g (≈ 83° in total)
    assert traj.info["dq_l1_deg"][0] == pytest.approx(82.85, abs=0.2)
    assert np.all(traj.info["fc_norm"] <= eps_d)


def test_transpose_and_newton_reach_the_same_optimum(paper):
    a = simulate(scene_controller("ejm", paper, {"eps_d": 1e-6}), paper, steps=3)
    b = simulate(scene_controller("ejm-newton", paper, {"eps_d": 1e-6}), paper, steps=3)
    np.testing.assert_allclose(a.q, b.q, atol=1e-5)
    assert b.iterations.max() < 10 < a.iterations.max()


def test_unit_step_diverges_and_says_so(paper):
    c = make_controller("ejm", paper, {"step_rule": "unit"})
    state = KinematicState(paper.robot, paper.q0)
    c.reset(state)
    result = c.step(state, paper.path.reference(1))
    assert result.status == "failed"
    assert "diverged" in result.message
    np.testing.assert_array_equal(result.dq, 0)


def test_fixed_step_and_iteration_cap(paper):
    c = make_controller("ejm", paper, {"step_rule": "fixed", "step": 1e-4, "max_iter": 5})
    state = KinematicState(paper.robot, paper.q0)
    c.reset(state)
    result = c.step(state, paper.path.reference(1))
    assert result.status == "max_iter" and result.iterations == 5
    assert np.all(np.isfinite(result.dq)) and np.abs(result.dq).max() > 0
    assert result.residuals[0] > 1e-3


def test_seraji_ramp_removes_the_first_sample_jump(paper):
    plain = simulate(scene_controller("ejm-newton", paper), paper, steps=5)
    ramp = simulate(scene_controller("ejm-newton", paper, {"ramp_samples": 30}), paper, steps=5)
    assert plain.info["dq_l1_deg"][0] > 80
    assert ramp.info["dq_l1_deg"][0] < 5
    assert np.all(ramp.status == "ok")
    # at the start the ramp asks for f_c(θ0): a tiny step
    c = make_controller("ejm", paper, {"ramp_samples": 30})
    c.reset(KinematicState(paper.robot, paper.q0))
    np.testing.assert_allclose(c.method.target(0), [-4.619811, -9.855938], atol=1e-6)
    np.testing.assert_allclose(c.method.target(30), 0, atol=1e-15)


def test_newton_on_paper_fails_where_link3_crosses_the_circle(paper):
    """The paper's objective watches J3 and J4 only: link l3 crosses the circle near α = 241°."""
    traj = simulate(scene_controller("ejm-newton", paper), paper, stop_on_failure=True)
    m = compute_metrics(traj)
    assert 230 <= m.first_failure_step <= 250
    assert "link3" in m.failure_reason and "penetrates" in m.failure_reason
    assert m.min_clearance_control_points > 0.2
    assert m.tracking_error_max < 1e-3
    assert traj.status[0] == "over_velocity"  # the first sample's jump to the optimum of g, kept
    ok = np.isin(traj.status, ["ok", "over_velocity"])  # converged samples
    assert np.all(traj.info["eps_norm"][ok] <= 1e-3)
    # one algorithmic singularity crossed, with det J_a and σ_min(J_E) regular, between 120° and 150°
    det = traj.info["det_Jext"]
    flips = np.nonzero(np.diff(np.sign(det)))[0] + 2
    assert len(flips) == 1 and 120 <= flips[0] <= 150
    assert traj.info["algorithmic_crossings"][-1] == 1
    assert np.all(np.sign(traj.info["det_Ja"]) == -1) and traj.info["sigma_min_JE"].min() > 1


def test_ejm_on_a_3d_arm(arm3d_scene):
    # the faithful method: the first sample jumps 0.73 rad to the optimum of g (over q̇_max dt = 0.02 rad)
    newton = simulate(
        make_controller("ejm-newton", arm3d_scene, {"limit_step": False, "objective": "points"}), arm3d_scene, steps=4
    )
    assert list(newton.status) == ["over_velocity"] + ["ok"] * 3
    assert np.all(newton.info["eps_norm"] <= 1e-3)
    # one transpose step from the optimum Newton reached at sample 1 (the general Pinocchio path)
    c = make_controller("ejm", arm3d_scene, {"eps_d": 1e-3, "objective": "points"})
    state = KinematicState(arm3d_scene.robot, newton.q[1])
    c.reset(state)
    result = c.step(state, arm3d_scene.path.reference(2))
    assert result.status == "ok" and result.iterations > 1
    assert result.info["eps_norm"] <= 1e-3
    assert np.abs(result.dq).max() < 0.05


def test_bad_parameters(paper):
    with pytest.raises(UnknownNameError, match="optimal"):
        make_controller("ejm", paper, {"step_rule": "optimum"})
    with pytest.raises(UnknownNameError):
        make_controller("ejm", paper, {"objective": "link"})
    with pytest.raises(InputError, match="eps_d"):
        make_controller("ejm-newton", paper, {"eps_d": "0"})
    with pytest.raises(InputError, match="planar"):
        make_controller("ejm", load_scenario("paper-g3"), {"kinematics": "planar"})


# ----------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("controller", ["ejm", "ejm-newton"])
def test_cli_short_runs_record_indicators(capsys, controller):
    assert main(["run", "paper", "--controller", controller, "--steps", "15", "--json", "-"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["completed_steps"] == 15 and m["success"] is True
    assert m["iterations_mean"] >= 1
    for key in ("sigma_min_JE", "det_Ja", "det_Jext", "algorithmic_crossings"):
        assert key in m["indicators"]
    assert m["indicators"]["det_Ja"]["max"] < 0


# ----------------------------------------------------------------------------- the core object in a user's loop
def test_extended_jacobian_newton_in_a_user_loop_equals_the_preset(paper):
    """ExtendedJacobianNewton built from a FrameTask without a Scenario, stepped in the user's own loop on the
    paper's arm (Seraji's ramp: the method counts its samples from the first solve), gives the preset's Δq on
    the same state (1e-12) and the same run as `qpik run paper -c ejm-newton --set ramp_samples=10`."""

    from qpik.controllers import ExtendedJacobianNewton
    from qpik.geometry import Circle
    from qpik.robot import Robot, builtin_urdf
    from qpik.tasks import FrameTask

    params = {"ramp_samples": 10}
    robot = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    center = np.array([2 * np.sqrt(3), 2.0])
    task = FrameTask(robot, "M_E", rows="position2d")
    newton = ExtendedJacobianNewton(
        robot, task, [Circle("c", center=tuple(center), radius=1)], objective="points", limit_step=False, **params
    )
    preset = scene_controller("ejm-newton", paper, params)
    q0 = np.radians([30.0, 30.0, 60.0, 30.0])
    preset.reset(KinematicState(paper.robot, q0))
    steps = 15

    def same_iterations_and_indicators(result, expected):
        assert result.iterations == expected.iterations
        for key, value in expected.info.items():
            assert result.info[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key

    state = KinematicState(robot, q0)
    q = step_beside_the_preset(newton, task, preset, paper, state, steps, "ok", same_iterations_and_indicators)
    np.testing.assert_allclose(newton.target(steps), 0, atol=1e-15)  # the ramp has ended: f_cd = 0
    traj = simulate(scene_controller("ejm-newton", paper, params), paper, steps=steps)
    np.testing.assert_allclose(q, traj.q[-1], rtol=0, atol=1e-10)
    assert traj.tracking_error.max() < 1e-3


@pytest.mark.parametrize(
    "method", ["PseudoInverse", "GradientProjection", "ExtendedJacobian", "ExtendedJacobianNewton"]
)
def test_a_core_method_refuses_a_task_without_target(method):
    import qpik.controllers
    from qpik.geometry import Circle
    from qpik.robot import Robot, builtin_urdf
    from qpik.tasks import FrameTask

    robot = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    task = FrameTask(robot, "M_E", rows="position2d")
    cls = getattr(qpik.controllers, method)
    args = () if method == "PseudoInverse" else ([Circle("c", center=(2 * np.sqrt(3), 2), radius=1)],)
    solver = cls(robot, task, *args)
    with pytest.raises(InputError, match="no target position: call set_target"):
        solver.solve(KinematicState(robot, np.radians([30.0, 30.0, 60.0, 30.0])), 0.01)


def test_orientation_only_task(paper):
    """EJM on a task without position rows (the tool's angle ωz, m = 1, r = 3) reads no target position."""
    import pinocchio as pin

    from qpik.controllers import ExtendedJacobianNewton
    from qpik.tasks import FrameTask

    task = FrameTask(paper.robot, "M_E", rows=[5])
    newton = ExtendedJacobianNewton(paper.robot, task, paper.obstacles, limit_step=False)
    state = KinematicState(paper.robot, paper.q0)
    with pytest.raises(InputError, match="no target rotation"):
        newton.solve(state, paper.dt)
    rotation = pin.utils.rpyToMatrix(0.0, 0.0, 0.05) @ state.frame_placement(task.frame_id).rotation
    task.set_target(rotation=rotation)
    newton.reset(state)
    result = newton.solve(state, paper.dt)
    assert result.status == "over_velocity"  # converged, with the jump to the optimum of g
    assert result.info["eps_norm"] <= 1e-3 and result.info["fc_norm"] <= 1e-3
    after = KinematicState(paper.robot, pin.integrate(paper.robot.model, paper.q0, result.dq))
    assert abs(task.error(after)[0]) <= 1e-3
