"""RelativeFrameTask, CenterOfMassTask and the frame task's two orientation Jacobians, on robots with a moving
base: finite-difference Jacobians, targets, the peers' own checks of these tasks (matches a frame task with the
world as root, zero error at the target, targets copied, missing targets refused, weight 0 disables)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import panda, random_configuration, talos, tiago

from qpik import KinematicState, Level, Problem
from qpik.exceptions import FrameNotFound, InputError, UnknownNameError
from qpik.tasks import CenterOfMassTask, FrameTask, RelativeFrameTask

EPS = 1e-6
CASES = {  # (robot, frame, root): a hand in a mobile base's frame, a hand in the other hand, a fixed-base arm
    "tiago hand in its base": (tiago, "arm_tool_link", "base_link"),
    "talos left hand in right hand": (talos, "arm_left_7_link", "arm_right_7_link"),
    "panda hand in its link3": (panda, "panda_hand", "panda_link3"),
}


def _perturbed(robot, q, i, eps):
    dq = np.zeros(robot.nv)
    dq[i] = eps
    return KinematicState(robot, pin.integrate(robot.model, q, dq))


def _relative_placement(task, state):
    R, p = task.relative_pose(state)
    return pin.SE3(R, p)


@pytest.mark.parametrize("case", CASES)
def test_the_relative_jacobian_is_the_rate_of_the_relative_pose(case):
    """The rows of J are the rates of p_rf and of the relative rotation (root axes), by central differences."""
    make, frame, root = CASES[case]
    robot = make()
    rng = np.random.default_rng(1)
    task = RelativeFrameTask(robot, frame, root)
    q = random_configuration(robot, rng)
    state = KinematicState(robot, q)
    task.set_target(pin.SE3.Random())
    J = task.jacobian(state)
    for i in range(robot.nv):
        plus, minus = (_relative_placement(task, _perturbed(robot, q, i, s * EPS)) for s in (1, -1))
        dp = (plus.translation - minus.translation) / (2 * EPS)
        w = pin.log3(plus.rotation @ minus.rotation.T) / (2 * EPS)
        np.testing.assert_allclose(J[:3, i], dp, atol=1e-6)
        np.testing.assert_allclose(J[3:, i], w, atol=1e-6)


@pytest.mark.parametrize(
    ("case", "kind"),
    [("tiago hand in its base", "relative"), ("talos left hand in right hand", "relative"),
     ("panda hand in its link3", "frame"), ("talos left hand in right hand", "frame")],
)  # fmt: skip
def test_the_jlog_jacobian_is_the_derivative_of_the_error(case, kind):
    """jacobian="jlog": −∂e/∂q by central differences, the whole pose error (far from the target too)."""
    make, frame, root = CASES[case]
    robot = make()
    rng = np.random.default_rng(2)
    task = (
        RelativeFrameTask(robot, frame, root, jacobian="jlog")
        if kind == "relative"
        else FrameTask(robot, frame, jacobian="jlog")
    )
    task.set_target(pin.SE3(pin.exp3(rng.uniform(-1.0, 1.0, 3)), rng.uniform(-0.5, 0.5, 3)))
    q = random_configuration(robot, rng)
    J = task.jacobian(KinematicState(robot, q))
    for i in range(robot.nv):
        de = (task.error(_perturbed(robot, q, i, EPS)) - task.error(_perturbed(robot, q, i, -EPS))) / (2 * EPS)
        np.testing.assert_allclose(-de, J[:, i], atol=2e-6)


def test_with_the_world_as_root_the_relative_task_is_the_frame_task():
    """The peers' check: a relative task with the universe as root gives the frame task's error and Jacobian."""
    robot = talos()
    rng = np.random.default_rng(3)
    state = KinematicState(robot, random_configuration(robot, rng))
    for kind in ("world", "jlog"):
        relative = RelativeFrameTask(robot, "arm_left_7_link", "universe", jacobian=kind)
        frame = FrameTask(robot, "arm_left_7_link", jacobian=kind)
        target = pin.SE3(pin.exp3(rng.uniform(-0.5, 0.5, 3)), rng.uniform(-0.5, 0.5, 3))
        relative.set_target(target)
        frame.set_target(target)
        np.testing.assert_allclose(relative.error(state), frame.error(state), atol=1e-12)
        np.testing.assert_allclose(relative.jacobian(state), frame.jacobian(state), atol=1e-12)


def test_relative_targets():
    robot = tiago()
    state = KinematicState(robot, random_configuration(robot, np.random.default_rng(4)))
    task = RelativeFrameTask(robot, "arm_tool_link", "base_link", rows="position")
    with pytest.raises(InputError, match="has no target"):
        task.error(state)
    task.set_target_from_state(state)
    M_r, M_f = (
        state.frame_placement(robot.frame_id("base_link")),
        state.frame_placement(robot.frame_id("arm_tool_link")),
    )
    np.testing.assert_allclose(task.target_position, (M_r.inverse() * M_f).translation, atol=1e-12)
    np.testing.assert_allclose(task.error(state), 0.0, atol=1e-12)
    p = np.array([0.5, 0.0, 0.8])
    task.set_target(position=p)
    p[0] = 9.0  # copied
    assert task.target_position[0] == 0.5
    with pytest.raises(InputError, match="both 'base_link'"):
        RelativeFrameTask(robot, "base_link", "base_link")
    with pytest.raises(FrameNotFound):
        RelativeFrameTask(robot, "arm_tool_link", "nowhere")
    with pytest.raises(UnknownNameError, match="orientation Jacobian"):
        RelativeFrameTask(robot, "arm_tool_link", "base_link", jacobian="exact")
    with pytest.raises(InputError, match="not a rotation"):
        task.set_target(rotation=2 * np.eye(3))


def test_a_moving_base_does_not_disturb_a_relative_task():
    """TIAGo's hand held in its base frame while a frame task drives the base across the floor: the base moves,
    the hand's pose in the base does not (the rows are exact for the relative pose)."""
    robot = tiago()
    state = KinematicState(robot, random_configuration(robot, np.random.default_rng(5)))
    hold = RelativeFrameTask(robot, "arm_tool_link", "base_link")
    hold.set_target_from_state(state)
    base = FrameTask(robot, "base_link", rows="position2d")
    start = state.frame_position(robot.frame_id("base_link"))
    base.set_target(position=start + np.array([1.0, 0.5, 0.0]))
    problem = Problem(robot, [Level(tasks=[hold]), Level(tasks=[base])])
    for _ in range(50):
        state.update(pin.integrate(robot.model, state.q, problem.solve(state, 0.01).dq))
    assert np.linalg.norm(base.error(state)) < 1e-3
    assert np.linalg.norm(hold.error(state)) < 1e-5


def test_the_centre_of_mass_and_its_jacobian():
    """c(q) is Pinocchio's centre of mass, J_com its derivative (central differences) on Talos' floating base."""
    robot = talos()
    rng = np.random.default_rng(6)
    q = random_configuration(robot, rng)
    state = KinematicState(robot, q)
    task = CenterOfMassTask(robot)
    np.testing.assert_allclose(task.com(state), pin.centerOfMass(robot.model, robot.model.createData(), q), atol=1e-12)
    task.set_target([0.1, 0.0, 0.9])
    J = task.jacobian(state)
    for i in range(robot.nv):
        dc = (task.com(_perturbed(robot, q, i, EPS)) - task.com(_perturbed(robot, q, i, -EPS))) / (2 * EPS)
        np.testing.assert_allclose(J[:, i], dc, atol=1e-7)
    np.testing.assert_allclose(task.error(state), [0.1, 0.0, 0.9] - task.com(state), atol=1e-12)
    xy = CenterOfMassTask(robot, rows="xy")
    xy.set_target([0.1, 0.0, 0.9])
    np.testing.assert_allclose(xy.error(state), task.error(state)[:2])
    np.testing.assert_allclose(xy.jacobian(state), J[:2])


def test_centre_of_mass_targets():
    """The peers' checks: missing target refused, target from the state gives zero error, targets copied, rows
    and target shapes checked."""
    robot = talos()
    state = KinematicState(robot, random_configuration(robot, np.random.default_rng(7)))
    task = CenterOfMassTask(robot)
    with pytest.raises(InputError, match="has no target"):
        task.error(state)
    task.set_target_from_state(state)
    np.testing.assert_allclose(task.error(state), 0.0, atol=1e-12)
    c = np.zeros(3)
    task.set_target(c)
    c[0] = 1.0
    assert task.target[0] == 0.0
    with pytest.raises(InputError, match="3 numbers"):
        task.set_target(np.zeros(5))
    with pytest.raises(UnknownNameError):
        CenterOfMassTask(robot, rows="xz")
    with pytest.raises(InputError, match=r"distinct indices in 0\.\.2"):
        CenterOfMassTask(robot, rows=[0, 3])
    with pytest.raises(InputError, match="≥ 0"):
        CenterOfMassTask(robot, weight=-1.0)


MAKERS = {
    "com": lambda r: CenterOfMassTask(r),
    "relative": lambda r: RelativeFrameTask(r, "arm_left_7_link", "arm_right_7_link"),
    "frame": lambda r: FrameTask(r, "arm_left_7_link"),
}


@pytest.mark.parametrize("make", MAKERS)
def test_a_weight_of_zero_disables_a_task(make):
    """The peers' check: with weight 0 the task adds nothing to its level (H and g as without it); in a cascade
    its rows are not frozen for the levels below."""
    robot = talos()
    state = KinematicState(robot, random_configuration(robot, np.random.default_rng(8)))
    other = FrameTask(robot, "left_sole_link")
    other.set_target_from_state(state)
    task = MAKERS[make](robot)
    task.set_target_from_state(state)
    task.set_target(position=[0.3, 0.2, 1.0])
    task.weight = 0.0
    with_it = Problem(robot, [Level(tasks=[other, task])]).inspect(state, 0.01)
    without = Problem(robot, [Level(tasks=[FrameTask(robot, "left_sole_link")])])
    without.levels[0].tasks[0].set_target_from_state(state)
    alone = without.inspect(state, 0.01)
    np.testing.assert_allclose(with_it.H, alone.H, atol=1e-12)
    np.testing.assert_allclose(with_it.g, alone.g, atol=1e-12)
    posture_like = FrameTask(robot, "arm_right_7_link", rows="position")
    posture_like.set_target(position=state.frame_position(robot.frame_id("arm_right_7_link")) + 0.2)
    cascade = Problem(robot, [Level(tasks=[task]), Level(tasks=[posture_like])])
    free = Problem(robot, [Level(tasks=[posture_like])], damping=cascade.damping)
    np.testing.assert_allclose(cascade.solve(state, 0.01).dq, free.solve(state, 0.01).dq, atol=1e-9)
