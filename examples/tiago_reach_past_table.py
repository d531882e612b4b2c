"""TIAGo on its mobile base reaches past a table: the base drives up to the table, the arm reaches over it.

Run:  python examples/tiago_reach_past_table.py

example-robot-data's TIAGo loaded with a planar root (``root_joint="planar"``: the base moves in x, y and turns)
and its collision meshes as convex hulls. A table (1.0 × 0.8 m, 0.75 m high) stands 1.2 m in front of the robot;
the target lies above its middle, 1.6 m away: out of the arm's reach from where the base starts. One level: the
hand's position task, a posture that leaves the base out (its default), velocity dampers that keep every
collision body 3 cm from the table (the base's included), the joints' position and velocity limits and the
base's own velocity limits (0.5 m/s, 1 rad/s, by joint name). The script prints how far the base drove, how
close the hand came to its target and the smallest clearance to the table.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem
from qpik.collision import load_arm
from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.geometry import Box
from qpik.scenarios.arms import example_robot_data_dir, example_robot_package_dirs
from qpik.tasks import FrameTask, PostureTask

DT = 0.02
TABLE = Box("table", center=(1.7, 0.0, 0.375), size=(1.0, 0.8, 0.75))  # its near edge 1.2 m ahead [m]
TARGET = np.array([1.6, 0.0, 0.95])  # 20 cm above the table's top, 0.4 m past its near edge [m]


def main() -> None:
    robot = load_arm(example_robot_data_dir() / "tiago_description/robots/tiago.urdf", example_robot_package_dirs(),
                     root_joint="planar")  # fmt: skip
    q = pin.neutral(robot.model)  # the base at the origin, facing +x; the arm folded
    state = KinematicState(robot, q)
    hand = FrameTask(robot, "arm_tool_link", rows="position")
    hand.set_target(position=TARGET)
    avoid = VelocityDamper(robot, obstacles=[TABLE], d_s=0.03, d_infl=0.15, xi=0.02)
    base = VelocityLimits(robot, limits={"root_joint": [0.5, 0.5, 1.0]})
    posture = PostureTask(robot, q, weight=1e-3)  # the arm's and torso's posture; the base is left out
    problem = Problem(robot, [Level(tasks=[hand, posture], constraints=[avoid, JointPositionLimits(robot), base])])
    start = state.frame_position(robot.frame_id("base_footprint"))
    closest, statuses = np.inf, {}
    for _ in range(500):  # 10 s
        result = problem.solve(state, DT)
        statuses[result.status] = statuses.get(result.status, 0) + 1
        state.update(pin.integrate(robot.model, state.q, result.dq))
        closest = min(closest, float(avoid.last_d.min()))
    drove = np.linalg.norm(state.frame_position(robot.frame_id("base_footprint")) - start)
    reach = np.linalg.norm(TARGET - state.frame_position(robot.frame_id("torso_lift_link")))
    print(f"statuses {statuses}")
    print(f"base drove {drove:.3f} m; the target is {reach:.3f} m from the torso now")
    error = np.linalg.norm(hand.error(state))
    print(f"hand {error * 1e3:.1f} mm from its target; closest to the table {closest * 1e3:.1f} mm (d_s = 30 mm)")


if __name__ == "__main__":
    main()
