"""Simulation and metrics: the pinv baseline on the paper scene, save/load, consistency."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import step_beside_the_preset

from qpik.controllers.pinv import damped_pinv
from qpik.metrics import compute_metrics
from qpik.presets import make_controller
from qpik.simulation import Trajectory, simulate


@pytest.fixture(scope="module")
def pinv_run():
    from qpik.scenarios import load_scenario

    scenario = load_scenario("paper")
    return scenario, simulate(make_controller("pinv", scenario))


def test_pinv_tracks_and_collides(pinv_run):
    _, traj = pinv_run
    m = compute_metrics(traj)
    assert m.completed_steps == 360
    assert m.tracking_error_max < 1e-3
    assert m.penetration_steps > 0
    assert m.success is False
    assert m.first_failure_step is not None and 0 < m.arc_deg < 360
    assert "penetrates" in m.failure_reason


def test_metrics_consistent_with_trajectory(pinv_run):
    _, traj = pinv_run
    m = compute_metrics(traj)
    dq = np.diff(traj.q, axis=0)
    assert m.joint_path_length == pytest.approx(np.abs(dq).sum())
    assert m.max_joint_step == pytest.approx(np.abs(dq).max())
    errors = np.linalg.norm(traj.x_ref - traj.x, axis=1)[1:]
    assert m.tracking_error_rms == pytest.approx(np.sqrt(np.mean(errors**2)))
    assert m.penetration_steps == int(np.sum(traj.clearance_links[1:] < 0))
    assert m.min_clearance_links == pytest.approx(traj.clearance_per_link.min())
    # the first failing sample is the first penetrating one (tracking stays within tolerance)
    assert traj.clearance_links[m.first_failure_step] < 0
    assert np.all(traj.clearance_links[: m.first_failure_step] >= 0)
    assert m.arc_deg == pytest.approx(m.first_failure_step - 1)


def test_reference_is_the_paper_circle(pinv_run):
    _scenario, traj = pinv_run
    c = np.array([2 * np.sqrt(3), 2.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(traj.x_ref - c, axis=1), 2.0)
    # counter-clockwise: the angle of x_ref − C increases by 1° per sample
    ang = np.unwrap(np.arctan2(traj.x_ref[:, 1] - c[1], traj.x_ref[:, 0] - c[0]))
    np.testing.assert_allclose(np.diff(np.degrees(ang)), 1.0)


def test_first_pinv_step_is_the_pseudoinverse(paper, paper_state):
    controller = make_controller("pinv", paper)
    result = controller.step(paper_state, paper.path.reference(1))
    J = paper.task().jacobian(paper_state)
    e = paper.path.reference(1).position[:2] - paper_state.frame_position(paper.robot.frame_id("M_E"))[:2]
    np.testing.assert_allclose(result.dq, np.linalg.pinv(J) @ e, atol=1e-12)
    assert result.ok


def test_damped_pinv_tends_to_pinv(rng):
    J = rng.normal(size=(2, 4))
    np.testing.assert_allclose(damped_pinv(J, 1e-8), np.linalg.pinv(J), atol=1e-8)
    assert np.linalg.norm(damped_pinv(J, 1.0)) < np.linalg.norm(np.linalg.pinv(J))


def test_save_and_load_roundtrip(pinv_run, tmp_path):
    _, traj = pinv_run
    path = traj.save(tmp_path / "run.npz")
    back = Trajectory.load(path)
    np.testing.assert_array_equal(back.q, traj.q)
    np.testing.assert_array_equal(back.status, traj.status)
    assert back.params == dict(traj.params)
    assert back.scenario_ref == "paper"
    assert compute_metrics(back).to_dict() == compute_metrics(traj).to_dict()


def test_steps_limit_and_stop_on_failure(paper):
    traj = simulate(make_controller("pinv", paper), steps=30)
    assert traj.completed_steps == 30
    stopped = simulate(make_controller("pinv", paper), stop_on_failure=True)
    m = compute_metrics(stopped)
    assert stopped.completed_steps == m.first_failure_step < 360
    assert not m.success


def test_moving_obstacle_moves(paper):
    import dataclasses

    from qpik.geometry import Circle

    moving = dataclasses.replace(
        paper, obstacles=(Circle("c", center=(2 * np.sqrt(3), 2), radius=1.0, velocity=(1.0, 0.0)),)
    )
    traj = simulate(make_controller("pinv", moving), steps=50)
    still = simulate(make_controller("pinv", paper), steps=50)
    np.testing.assert_allclose(traj.q, still.q)  # pinv ignores obstacles
    assert not np.allclose(traj.clearance_links, still.clearance_links)


def test_singular_jacobian_is_a_status(paper):
    from qpik.state import KinematicState

    state = KinematicState(paper.robot, np.zeros(4))  # stretched straight up: J_E has rank 1
    result = make_controller("pinv", paper).step(state, paper.path.reference(1))
    assert result.status == "singular" and np.all(result.dq == 0)
    # damping gives the finite damped least-squares step; at the singularity it exceeds q̇_max dt, so it is
    # flagged (limit_step off, as the paper's scene runs pinv) or scaled into the velocity limits
    faithful = make_controller("pinv", paper, {"damping": 0.1, "limit_step": False})
    damped = faithful.step(state, paper.path.reference(1))
    assert damped.status == "over_velocity" and np.all(np.isfinite(damped.dq))
    J, e = faithful.task.jacobian(state), faithful.task.error(state)
    np.testing.assert_allclose(damped.dq, damped_pinv(J, 0.1) @ e, atol=1e-12)
    limited = make_controller("pinv", paper, {"damping": 0.1}).step(state, paper.path.reference(1))
    assert limited.status == "limited"
    bound = paper.robot.v_max * paper.dt
    ratio = np.max(np.abs(damped.dq) / bound)
    np.testing.assert_allclose(limited.dq, damped.dq / ratio, atol=1e-15)
    assert np.max(np.abs(limited.dq) / bound) == pytest.approx(1.0, abs=1e-12)


def test_pseudo_inverse_in_a_user_loop_equals_the_preset(paper):
    """PseudoInverse built from a FrameTask without a Scenario, stepped in the user's own loop on the
    paper's arm, gives the preset's Δq on the same state (1e-12) and the same run as `simulate`."""
    from qpik.controllers import PseudoInverse
    from qpik.robot import Robot, builtin_urdf
    from qpik.state import KinematicState
    from qpik.tasks import FrameTask

    robot = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    task = FrameTask(robot, "M_E", rows="position2d")
    state = KinematicState(robot, np.radians([30.0, 30.0, 60.0, 30.0]))
    steps = 40
    q = step_beside_the_preset(
        PseudoInverse(robot, task), task, make_controller("pinv", paper), paper, state, steps, "ok"
    )
    traj = simulate(make_controller("pinv", paper), paper, steps=steps)
    np.testing.assert_allclose(q, traj.q[-1], rtol=0, atol=1e-10)
    assert traj.tracking_error.max() < 1e-3


def test_no_ok_step_leaves_a_pair_below_the_safety_distance():
    """A step whose end state has a pair more than 1 mm inside d_s is "below_safety", never "ok" (coarse samples:
    the first-order damper is off by 13 mm at the closest sample)."""
    from qpik.runs import prepare_run

    scene, ctrl = prepare_run("paper", "qp", None, {"samples": "60", "tolerance": "1"})
    traj = simulate(ctrl, scene)
    d_s = ctrl.params.d_s
    below = traj.clearance_links[1:] < d_s - 1e-3
    assert below.any()
    assert not np.any(traj.status[below] == "ok")
    assert set(traj.status[below]) <= {"below_safety", "relaxed"}
    assert "below_safety" in set(traj.status)
