"""The peers' convergence tests, run side by side with the peers themselves on the same example-robot-data
models: qpik needs no more iterations than Pink or mink, with its defaults.

Pink's ``test_single_task_convergence`` (a foot moved 10 cm: fewer than 3 steps on Upkie, 3 on Talos),
``test_three_tasks_convergence`` (a humanoid's pelvis and ankles, JVRC) and ``test_com_task_convergence`` (the
ankles and the centre of mass), and mink's ``test_single_task_convergence`` (an arm's hand moved 10 cm, fewer than
20 steps), on Talos (free-flyer root) and the Panda: the same targets, criteria and iteration caps as the peers'
tests; Pink with its default limits (the model's configuration and velocity limits), qpik with
``JointPositionLimits`` and ``VelocityLimits``, each with its default damping."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import talos
from numpy.linalg import norm

from qpik import KinematicState, Level, Problem
from qpik.constraints import JointPositionLimits, VelocityLimits
from qpik.scenarios.arms import example_robot_data_dir
from qpik.tasks import CenterOfMassTask, FrameTask

pink = pytest.importorskip("pink")


def _half_sitting(robot) -> np.ndarray:
    model = robot.model.copy()
    pin.loadReferenceConfigurations(model, str(example_robot_data_dir() / "talos_data/srdf/talos.srdf"), False)
    return np.array(model.referenceConfigurations["half_sitting"])


def _qpik_problem(robot, tasks):
    return Problem(robot, [Level(tasks=tasks, constraints=[JointPositionLimits(robot), VelocityLimits(robot)])])


def _pink_frame(name, position_cost, orientation_cost):
    return pink.tasks.FrameTask(name, position_cost=position_cost, orientation_cost=orientation_cost)


# --------------------------------------------------------------------------- Pink's single task
def _pink_single(robot, frame, offset, dt=5e-3):
    conf = pink.Configuration(robot.model, robot.model.createData(), pin.neutral(robot.model))
    task = _pink_frame(frame, 1.0, 1.0)
    task.set_target(conf.get_transform_frame_to_world(frame) * pin.SE3(np.eye(3), offset))
    v = pink.solve_ik(conf, [task], dt, solver="daqp")
    for steps in range(42):
        if norm(task.compute_error(conf)) < 1e-6 and np.allclose(v, 0.0):
            return steps
        conf = pink.Configuration(robot.model, conf.data, conf.integrate(v, dt))
        v = pink.solve_ik(conf, [task], dt, solver="daqp")
    return None


def _qpik_single(robot, frame, offset, dt=5e-3):
    state = KinematicState(robot, pin.neutral(robot.model))
    task = FrameTask(robot, frame)
    task.set_target(state.frame_placement(robot.frame_id(frame)) * pin.SE3(np.eye(3), offset))
    problem = _qpik_problem(robot, [task])
    dq = problem.solve(state, dt).dq
    last = np.inf
    for steps in range(42):
        error = norm(task.error(state))
        if error < 1e-6 and np.allclose(dq / dt, 0.0):
            return steps
        assert error < last  # the error strictly decreases (Pink's check)
        last = error
        state.update(pin.integrate(robot.model, state.q, dq))
        dq = problem.solve(state, dt).dq
    return None


@pytest.mark.parametrize("frame", ["left_sole_link", "arm_left_7_link"])
def test_single_task_convergence_as_fast_as_pink(frame):
    robot = talos()
    offset = np.array([0.0, 0.0, 0.1])
    ours, theirs = _qpik_single(robot, frame, offset), _pink_single(robot, frame, offset)
    assert theirs is not None and ours is not None and ours <= theirs, (ours, theirs)


# --------------------------------------------------------------------------- Pink's three tasks and CoM
def _targets(robot, q):
    state = KinematicState(robot, q)
    left = state.frame_placement(robot.frame_id("left_sole_link")) * pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.0]))
    right = state.frame_placement(robot.frame_id("right_sole_link")) * pin.SE3(np.eye(3), np.array([-0.1, 0.0, 0.0]))
    return state, left, right


def _pink_humanoid(robot, q, with_com: bool, dt=4e-3, max_iter=42):
    conf = pink.Configuration(robot.model, robot.model.createData(), q)
    _, left, right = _targets(robot, q)
    la, ra = _pink_frame("left_sole_link", 1.0, 3.0), _pink_frame("right_sole_link", 1.0, 3.0)
    la.set_target(left)
    ra.set_target(right)
    if with_com:
        extra = pink.tasks.ComTask(cost=2.0)
        extra.set_target(pin.centerOfMass(robot.model, robot.model.createData(), q) + np.array([0.0, 0.0, 0.05]))
        kwargs, threshold = {"solver": "daqp", "damping": 1e-10}, 2e-5
    else:
        extra = _pink_frame("base_link", 1.0, 0.0)
        extra.set_target(conf.get_transform_frame_to_world("base_link"))
        kwargs, threshold = {"solver": "proxqp", "eps_abs": 1e-6}, 1e-6
    tasks = [extra, la, ra]
    for n in range(max_iter):
        v = pink.solve_ik(conf, tasks, dt, safety_break=False, **kwargs)
        if norm(v) < threshold:
            return n
        conf.integrate_inplace(v, dt)
    return None


def _qpik_humanoid(robot, q, with_com: bool, dt=4e-3, max_iter=42):
    state, left, right = _targets(robot, q)
    la = FrameTask(robot, "left_sole_link", weight=[1, 1, 1, 9, 9, 9])  # Pink's costs (1, 3) squared
    ra = FrameTask(robot, "right_sole_link", weight=[1, 1, 1, 9, 9, 9])
    la.set_target(left)
    ra.set_target(right)
    if with_com:
        extra = CenterOfMassTask(robot, weight=4.0)
        extra.set_target(extra.com(state) + np.array([0.0, 0.0, 0.05]))
        threshold = 2e-5
    else:
        extra = FrameTask(robot, "base_link", rows="position")  # orientation cost 0: its rows left out
        extra.set_target_from_state(state)
        threshold = 1e-6
    tasks = [extra, la, ra]
    problem = _qpik_problem(robot, tasks)
    for n in range(max_iter):
        dq = problem.solve(state, dt).dq
        if norm(dq / dt) < threshold:
            return n, max(norm(t.error(state)) for t in tasks)
        state.update(pin.integrate(robot.model, state.q, dq))
    return None, None


@pytest.mark.parametrize("with_com", [False, True], ids=["three tasks", "com"])
def test_humanoid_convergence_as_fast_as_pink(with_com):
    """Talos from its half-sitting posture, the ankles 10 cm apart along x (and the CoM 5 cm up): converged
    (the peers' velocity criterion) in no more iterations than Pink, with every task's error below Pink's 0.5."""
    robot = talos()
    q = _half_sitting(robot)
    (ours, error), theirs = _qpik_humanoid(robot, q, with_com), _pink_humanoid(robot, q, with_com)
    assert ours is not None and error < 0.5
    assert theirs is None or ours <= theirs, (ours, theirs)


# --------------------------------------------------------------------------- mink's single task
def _mujoco_panda():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_peers.py"
    spec = importlib.util.spec_from_file_location("bench_peers", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module.mujoco_panda()


def _mink_single(q0, dt=5e-3):
    mink = pytest.importorskip("mink")
    model = _mujoco_panda()
    conf = mink.Configuration(model, q0)
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, {model.joint(i).name: np.pi for i in range(7)})]
    task = mink.FrameTask("panda_hand", "body", position_cost=1.0, orientation_cost=1.0)
    task.set_target(
        conf.get_transform_frame_to_world("panda_hand", "body") @ mink.SE3.from_translation(np.array([0.0, 0.0, 0.1]))
    )
    v = mink.solve_ik(conf, [task], dt, solver="quadprog", limits=limits)
    for steps in range(50):
        if norm(task.compute_error(conf)) < 1e-6 and np.allclose(v, 0.0):
            return steps
        conf.integrate_inplace(v, dt)
        v = mink.solve_ik(conf, [task], dt, solver="quadprog", limits=limits)
    return None


def test_mink_single_task_convergence_on_the_panda():
    """mink's test (a hand moved 10 cm, fewer than 20 steps) on the Panda, mink on the MuJoCo model of the same URDF
    (fingers fixed), qpik on the same arm, both with velocity limits of π rad/s."""
    from qpik.scenarios.arms import PANDA_Q0, panda

    robot = panda()
    q0 = np.array(PANDA_Q0)
    theirs = _mink_single(q0)
    state = KinematicState(robot, q0)
    task = FrameTask(robot, "panda_hand")
    task.set_target(state.frame_placement(robot.frame_id("panda_hand")) * pin.SE3(np.eye(3), np.array([0, 0, 0.1])))
    fast = {name: np.pi for name in robot.joint_names}
    problem = Problem(
        robot, [Level(tasks=[task], constraints=[JointPositionLimits(robot), VelocityLimits(robot, limits=fast)])]
    )
    dq, ours, last = problem.solve(state, 5e-3).dq, None, np.inf
    for steps in range(50):
        error = norm(task.error(state))
        if error < 1e-6 and np.allclose(dq / 5e-3, 0.0):
            ours = steps
            break
        assert error < last
        last = error
        state.update(pin.integrate(robot.model, state.q, dq))
        dq = problem.solve(state, 5e-3).dq
    assert theirs is not None and ours is not None and ours <= theirs < 20, (ours, theirs)
