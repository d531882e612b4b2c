"""Two Baxter hands carry a box: the grasp held exactly by a relative frame task while one hand moves the box.

Run:  python examples/baxter_carry_box.py

example-robot-data's Baxter (14 arm joints and the head; the grippers' fingers locked). First both hands take
the box, 0.30 m wide, by its sides (two frame tasks: the grippers pointing down, tilted back, on either side).
Then the grasp is a closed chain: ``TaskEquality(RelativeFrameTask(right_gripper in left_gripper))`` holds the
right hand's pose in the left hand's frame exactly, while the left hand alone carries the box 0.15 m up, 0.15 m
to the side and turns it 20° about the vertical over 3 s; the right hand has no task of its own. For comparison
the same carry runs with the relative task as a weighted objective beside the carrying task (weight 1, the
peers' way): the grasp then gives a little, the two tasks trading their errors. The script prints both grasps'
largest error over the carry and how closely the box followed its path.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import JointPositionLimits, TaskEquality, VelocityLimits
from qpik.scenarios.arms import example_robot_data_dir
from qpik.tasks import FrameTask, PostureTask, RelativeFrameTask

DT = 0.01
FINGERS = [f"{side}_gripper_{finger}_finger_joint" for side in "lr" for finger in "lr"]
BOX_CENTER = np.array([0.75, 0.0, 0.05])  # [m], world
HALF_WIDTH = 0.15  # [m]


def grasp_targets() -> tuple[pin.SE3, pin.SE3]:
    """The two grippers' grasp poses: on the box's sides, pointing down and tilted 0.5 rad back (the wrists then keep
    clear of their limits)."""
    down = pin.rpy.rpyToMatrix(np.pi, -0.5, 0.0)
    side = np.array([0.0, HALF_WIDTH, 0.0])
    return pin.SE3(down, BOX_CENTER + side), pin.SE3(down, BOX_CENTER - side)


def take_the_box(robot: Robot, state: KinematicState) -> float:
    """Bring both grippers to their grasp poses (300 samples); returns the larger remaining error [m or rad]."""
    left, right = FrameTask(robot, "left_gripper"), FrameTask(robot, "right_gripper")
    for task, target in zip((left, right), grasp_targets(), strict=True):
        task.set_target(target)
    posture = PostureTask(robot, state.q, weight=1e-4)
    limits = [JointPositionLimits(robot), VelocityLimits(robot)]
    problem = Problem(robot, [Level(tasks=[left, right, posture], constraints=limits)])
    for _ in range(300):
        state.update(pin.integrate(robot.model, state.q, problem.solve(state, DT).dq))
    return max(float(np.linalg.norm(left.error(state))), float(np.linalg.norm(right.error(state))))


def carry(robot: Robot, q_grasp: np.ndarray, hard: bool) -> tuple[float, float, float]:
    """The carry from the grasp (300 samples): (largest grasp position error [m], orientation error [rad], largest
    tracking error of the carried hand [m])."""
    state = KinematicState(robot, q_grasp)
    grasp = RelativeFrameTask(robot, "right_gripper", "left_gripper")
    grasp.set_target_from_state(state)
    hand = FrameTask(robot, "left_gripper")
    start = pin.SE3(state.frame_placement(robot.frame_id("left_gripper")))  # a copy: the placement is live
    posture = PostureTask(robot, q_grasp, weight=1e-5)
    limits = [JointPositionLimits(robot), VelocityLimits(robot)]
    if hard:
        problem = Problem(robot, [Level(tasks=[hand, posture], constraints=[TaskEquality(grasp), *limits])])
    else:
        problem = Problem(robot, [Level(tasks=[hand, grasp, posture], constraints=limits)])
    worst_p = worst_r = worst_track = 0.0
    for k in range(1, 301):
        s = 0.5 - 0.5 * np.cos(np.pi * k / 300)  # 0 → 1, smooth
        rotation = pin.rpy.rpyToMatrix(0.0, 0.0, np.radians(20.0) * s) @ start.rotation  # 20° about the vertical
        hand.set_target(pin.SE3(rotation, start.translation + s * np.array([0.0, 0.15, 0.15])))
        result = problem.solve(state, DT)
        state.update(pin.integrate(robot.model, state.q, result.dq))
        e = grasp.error(state)
        worst_p, worst_r = max(worst_p, float(np.linalg.norm(e[:3]))), max(worst_r, float(np.linalg.norm(e[3:])))
        worst_track = max(worst_track, float(np.linalg.norm(hand.error(state)[:3])))
    return worst_p, worst_r, worst_track


def main() -> None:
    robot = Robot.from_urdf(example_robot_data_dir() / "baxter_description/urdf/baxter.urdf", locked_joints=FINGERS)
    q = np.zeros(robot.nq)
    q[1:8] = [0.3, -0.5, -1.0, 1.6, 0.6, 0.6, -0.5]  # the left arm in front
    q[8:15] = [-0.3, -0.5, 1.0, 1.6, -0.6, 0.6, 0.5]  # the right arm, mirrored
    state = KinematicState(robot, q)
    reach = take_the_box(robot, state)
    print(f"grasp taken: both grippers on the box's sides to {reach * 1e3:.2f} mm / mrad")
    for hard, label in ((True, "relative task held exactly (TaskEquality)"), (False, "relative task weighted (w = 1)")):
        p, r, track = carry(robot, np.array(state.q), hard)
        print(f"{label:44s} grasp off by ≤ {p * 1e3:7.3f} mm, {np.degrees(r):6.3f}°; "
              f"carried hand ≤ {track * 1e3:6.2f} mm off its path")  # fmt: skip


if __name__ == "__main__":
    main()
