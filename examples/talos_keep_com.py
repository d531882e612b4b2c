"""Talos reaches forward with both hands while its centre of mass stays over its feet.

Run:  python examples/talos_keep_com.py

example-robot-data's Talos on a free-flyer root (``root_joint="floating"``), from its half-sitting posture. The
feet are contacts, held exactly (``TaskEquality`` of the soles' frame tasks); the upper body reaches a point
0.45 m in front of the chest and 0.25 m lower with both hands. A cascade: the contacts and the joint limits
first, then the centre of mass's ground projection held where it starts (``CenterOfMassTask(rows="xy")``),
then the hands, then a posture (the base left out). The same reach without the centre-of-mass task takes the
centre of mass forward, off the middle of the feet. The script prints the centre of mass's largest drift, the
hands' final error and the feet's drift, with and without the task.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import JointPositionLimits, TaskEquality, VelocityLimits
from qpik.scenarios.arms import example_robot_data_dir
from qpik.tasks import CenterOfMassTask, FrameTask, PostureTask

DT = 0.01


def half_sitting(robot: Robot) -> np.ndarray:
    """Talos' half-sitting configuration, from its SRDF."""
    model = robot.model.copy()
    pin.loadReferenceConfigurations(model, str(example_robot_data_dir() / "talos_data/srdf/talos.srdf"), False)
    return np.array(model.referenceConfigurations["half_sitting"])


def reach(robot: Robot, keep_com: bool) -> tuple[float, float, float]:
    """(largest CoM drift on the ground [m], final hand error [m], largest foot drift [m]) over 3 s."""
    q0 = half_sitting(robot)
    state = KinematicState(robot, q0)
    feet = [FrameTask(robot, f"{side}_sole_link") for side in ("left", "right")]
    for foot in feet:
        foot.set_target_from_state(state)
    com = CenterOfMassTask(robot, rows="xy")
    com.set_target_from_state(state)
    chest = state.frame_position(robot.frame_id("torso_2_link"))
    hands = [FrameTask(robot, f"arm_{side}_7_link", rows="position") for side in ("left", "right")]
    for hand, y in zip(hands, (0.15, -0.15), strict=True):
        hand.set_target(position=chest + np.array([0.45, y, -0.25]))
    levels = [Level(constraints=[*(TaskEquality(f) for f in feet), JointPositionLimits(robot), VelocityLimits(robot)])]
    if keep_com:
        levels.append(Level(tasks=[com]))
    levels += [Level(tasks=hands), Level(tasks=[PostureTask(robot, q0, weight=1e-2)])]
    problem = Problem(robot, levels)
    c0 = com.com(state)[:2]
    drift = foot_drift = 0.0
    for _ in range(300):
        state.update(pin.integrate(robot.model, state.q, problem.solve(state, DT).dq))
        drift = max(drift, float(np.linalg.norm(com.com(state)[:2] - c0)))
        foot_drift = max(foot_drift, *(float(np.linalg.norm(f.error(state))) for f in feet))
    return drift, max(float(np.linalg.norm(h.error(state))) for h in hands), foot_drift


def main() -> None:
    robot = Robot.from_urdf(example_robot_data_dir() / "talos_data/robots/talos_reduced.urdf", root_joint="floating")
    for keep_com in (True, False):
        drift, hand, feet = reach(robot, keep_com)
        label = "with the CoM task" if keep_com else "without it"
        print(f"{label:18s} CoM moved ≤ {drift * 1e3:6.2f} mm on the ground; hands {hand * 1e3:6.2f} mm from their "
              f"target; feet ≤ {feet * 1e3:.4f} mm off")  # fmt: skip


if __name__ == "__main__":
    main()
