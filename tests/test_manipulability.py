"""ManipulabilityTask: ∇ of Yoshikawa's index by finite differences (any joint: TIAGo's prismatic torso and planar
base, Talos' free flyer), Pink's checks (m ≥ 0, row masks, weight 0 disables, the gain of the step), and the
index climbed at a QP level and as GPM's null-space objective while the hand tracks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import panda, random_configuration, talos, tiago

from qpik import KinematicState, Level, Problem, Robot
from qpik.controllers import GradientProjection
from qpik.exceptions import InputError
from qpik.scenarios.arms import PANDA_FINGERS, PANDA_Q0
from qpik.tasks import FrameTask, ManipulabilityTask, PostureTask

CASES = {"panda": (panda, "panda_hand"), "tiago": (tiago, "arm_tool_link"), "talos": (talos, "arm_left_7_link")}


@pytest.mark.parametrize(
    ("case", "rows"),
    [("panda", "pose"), ("panda", "position"), ("panda", "orientation"), ("tiago", "pose"), ("talos", "position")],
)
def test_the_gradient_matches_finite_differences(case, rows):
    make, frame = CASES[case]
    robot = make()
    q = random_configuration(robot, np.random.default_rng(5))
    task = ManipulabilityTask(robot, frame, rows=rows)
    grad = task.gradient(KinematicState(robot, q))
    fd = np.zeros(robot.nv)
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = 1e-6
        plus = task.manipulability(KinematicState(robot, pin.integrate(robot.model, q, dq)))
        minus = task.manipulability(KinematicState(robot, pin.integrate(robot.model, q, -dq)))
        fd[i] = (plus - minus) / 2e-6
    np.testing.assert_allclose(grad, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))
    assert not grad[robot.base_velocity_indices].any() or np.abs(grad[robot.base_velocity_indices]).max() < 1e-9


def test_the_index_and_the_task_rows():
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    task = ManipulabilityTask(robot, "panda_hand", step=0.5)
    m = task.manipulability(state)
    J = state.frame_jacobian(robot.frame_id("panda_hand"))
    assert m == pytest.approx(np.sqrt(np.linalg.det(J @ J.T))) and m > 0
    np.testing.assert_allclose(task.error(state), 0.5 * task.gradient(state))
    np.testing.assert_array_equal(task.jacobian(state), np.eye(robot.nv))
    assert ManipulabilityTask(robot, "panda_hand", rows="position2d").manipulability(state) >= 0
    singular = KinematicState(robot, np.zeros(robot.nq))  # the Panda stretched out: a singularity
    assert task.gradient(singular).shape == (robot.nv,) and np.all(np.isfinite(task.gradient(singular)))
    with pytest.raises(InputError, match="step"):
        ManipulabilityTask(robot, "panda_hand", step=0.0)
    five = Robot.from_urdf(robot.urdf, locked_joints=["panda_joint1", "panda_joint2", *PANDA_FINGERS])
    with pytest.raises(InputError, match="6 rows for 5 joints"):
        ManipulabilityTask(five, "panda_hand")


#: the Panda with its elbow nearly stretched (m = 0.012, a sixth of what the hand's position allows)
STRETCHED = np.array([0.0, -0.785, 0.0, -0.6, 0.0, 1.571, 0.785])


def _loop(problem_or_gpm, robot, hand, manip, steps=200):
    state = KinematicState(robot, STRETCHED)
    hand.set_target_from_state(state)
    m0 = manip.manipulability(state)
    drift = 0.0
    for _ in range(steps):
        state.update(pin.integrate(robot.model, state.q, problem_or_gpm.solve(state, 0.01).dq))
        drift = max(drift, float(np.linalg.norm(hand.error(state))))
    return manip.manipulability(state) / m0, drift


def test_the_index_climbs_at_a_lower_level_while_the_hand_holds():
    robot = panda()
    hand = FrameTask(robot, "panda_hand", rows="position")
    manip = ManipulabilityTask(robot, "panda_hand", step=1.0)
    ratio, drift = _loop(Problem(robot, [Level(tasks=[hand]), Level(tasks=[manip])]), robot, hand, manip)
    hand = FrameTask(robot, "panda_hand", rows="position")
    still, _ = _loop(Problem(robot, [Level(tasks=[hand]), Level(tasks=[PostureTask(robot, STRETCHED)])]),
                     robot, hand, manip)  # fmt: skip
    assert ratio > 5 and drift < 1e-4 and abs(still - 1.0) < 1e-6, (ratio, drift, still)
    hand = FrameTask(robot, "panda_hand", rows="position")
    manip.weight = 0.0  # disabled: nothing moves
    off, _ = _loop(Problem(robot, [Level(tasks=[hand, manip])]), robot, hand, manip, steps=20)
    assert abs(off - 1.0) < 1e-6


def test_the_index_climbs_as_gpm_null_space_objective():
    robot = panda()
    hand = FrameTask(robot, "panda_hand", rows="position")
    manip = ManipulabilityTask(robot, "panda_hand", step=1.0)
    gpm = GradientProjection(robot, hand, objective=manip, limit_step=False)
    ratio, drift = _loop(gpm, robot, hand, manip)
    assert ratio > 5 and drift < 2e-3, (ratio, drift)
    with pytest.raises(InputError, match="joint-space step"):
        GradientProjection(robot, hand, objective=FrameTask(robot, "panda_link4"))
