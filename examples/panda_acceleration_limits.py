"""The Panda chases targets that jump, within its published joint acceleration limits.

Run:  python examples/panda_acceleration_limits.py

example-robot-data's Panda (fingers locked). Every second the hand's target jumps to the next corner of a 30 cm
square (a step input); the hand's task corrects a fifth of its error per sample (gain 0.2). A velocity-level
controller with only position and velocity limits answers a jump with accelerations many times what the arm can
give. ``AccelerationLimits`` (Franka's published q̈_max = 15, 7.5, 10,
12.5, 15, 20, 20 rad/s², with the braking bound before the position limits) keeps every joint's acceleration
within them, from the previous step's velocity, which the constraint remembers by itself. The script prints each
joint's peak acceleration against its limit, with and without the constraint, and how far the hand was from each
corner when the target left it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import PANDA_ACCELERATION_LIMITS, AccelerationLimits, JointPositionLimits, VelocityLimits
from qpik.scenarios.arms import PANDA_FINGERS, PANDA_Q0, example_robot_data_dir
from qpik.tasks import FrameTask, PostureTask

DT = 0.01


def run(robot: Robot, limited: bool) -> tuple[np.ndarray, float]:
    """(each joint's peak |q̈| [rad/s²], the hand's largest error when the target jumps on [m]) over 8 s."""
    state = KinematicState(robot, np.array(PANDA_Q0))
    hand = FrameTask(robot, "panda_hand", rows="position", gain=0.2)
    corner = state.frame_position(robot.frame_id("panda_hand"))
    hard = [JointPositionLimits(robot), VelocityLimits(robot)]
    if limited:
        hard.append(AccelerationLimits(robot, PANDA_ACCELERATION_LIMITS))
    problem = Problem(
        robot, [Level(tasks=[hand, PostureTask(robot, np.array(PANDA_Q0), weight=1e-5)], constraints=hard)]
    )
    square = [np.array(v) for v in ((0.0, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.3, -0.3), (0.0, 0.0, -0.3))]
    v_prev, peak, errors = np.zeros(robot.nv), np.zeros(robot.nv), []
    for k in range(800):
        if k % 100 == 0:
            errors.append(float(np.linalg.norm(hand.error(state))) if k else 0.0)  # where the hand got to
            hand.set_target(position=corner + square[(k // 100 + 1) % 4])
        dq = problem.solve(state, DT).dq
        state.update(pin.integrate(robot.model, state.q, dq))
        v = dq / DT
        peak = np.maximum(peak, np.abs(v - v_prev) / DT)
        v_prev = v
    errors.append(float(np.linalg.norm(hand.error(state))))
    return peak, max(errors)


def main() -> None:
    robot = Robot.from_urdf(example_robot_data_dir() / "panda_description/urdf/panda.urdf", locked_joints=PANDA_FINGERS)
    limits = np.array(PANDA_ACCELERATION_LIMITS)
    for limited in (True, False):
        peak, error = run(robot, limited)
        label = "with AccelerationLimits" if limited else "position and velocity limits only"
        ratios = " ".join(f"{r:5.2f}" for r in peak / limits)
        print(f"{label:34s} peak |q̈| / q̈_max per joint: {ratios}  (max {np.max(peak / limits):.4f}); "
              f"hand ≤ {error * 1e3:.1f} mm from each corner when the target moved on")  # fmt: skip


if __name__ == "__main__":
    main()
