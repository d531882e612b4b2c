"""A relative frame task and a centre-of-mass task, qpik beside Pink: the time of one control step, side by side.

    python benchmarks/bench_relative_com.py [--steps 300] [--repeat 5] [--core 1]

Each case is the same one-level problem in both libraries, on the same Pinocchio model, with daqp: the task, a
posture (qpik weight w, Pink cost √w) and the joint position and velocity limits, stepped from the same q along
the same moving target, one step = solve, integrate, update the kinematics (Pink's ``solve_ik`` and
``Configuration.integrate_inplace``; qpik's ``Problem.solve``, ``pin.integrate`` and ``KinematicState.update``).

- relative: Baxter (fingers locked, 15 joints), the right gripper's pose in the left gripper's frame (Pink's
  ``RelativeFrameTask`` with position and orientation costs 1, qpik's ``RelativeFrameTask`` rows "pose"), its
  target turning slowly about the left gripper's z axis.
- com: Talos on a free flyer (38 velocity coordinates), the centre of mass (Pink's ``ComTask`` cost 1, qpik's
  ``CenterOfMassTask``) moving on a small circle, the feet held by frame tasks (both libraries: weighted tasks).

The runs are interleaved (qpik, Pink, qpik, …) after a warm-up, pinned to one core; the figures are the medians
of every timed step and their ratio Pink / qpik. Both libraries' steps are checked to agree (the same QP, up to
the peers' conventions: Pink's error is x − x*, its Jacobian the local one), by the distance between the two
runs' final configurations.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import JointPositionLimits, VelocityLimits
from qpik.scenarios.arms import example_robot_data_dir
from qpik.tasks import CenterOfMassTask, FrameTask, PostureTask, RelativeFrameTask

DT = 0.01
FINGERS = [f"{side}_gripper_{finger}_finger_joint" for side in "lr" for finger in "lr"]


def pin_to_core(core: int) -> int:
    cores = sorted(os.sched_getaffinity(0))
    chosen = core if core in cores else cores[-1]
    os.sched_setaffinity(0, {chosen})
    return chosen


def baxter() -> tuple[Robot, np.ndarray]:
    robot = Robot.from_urdf(example_robot_data_dir() / "baxter_description/urdf/baxter.urdf", locked_joints=FINGERS)
    q = np.zeros(robot.nq)
    q[1:8] = [0.3, -0.5, -1.0, 1.6, 0.6, 0.6, -0.5]
    q[8:15] = [-0.3, -0.5, 1.0, 1.6, -0.6, 0.6, 0.5]
    return robot, q


def talos() -> tuple[Robot, np.ndarray]:
    robot = Robot.from_urdf(example_robot_data_dir() / "talos_data/robots/talos_reduced.urdf", root_joint="floating")
    model = robot.model.copy()
    pin.loadReferenceConfigurations(model, str(example_robot_data_dir() / "talos_data/srdf/talos.srdf"), False)
    return robot, np.array(model.referenceConfigurations["half_sitting"])


def relative_target(T0: pin.SE3, k: int) -> pin.SE3:
    """The right gripper's pose in the left one's, turned by 0.2 rad·sin about the left gripper's z axis."""
    return pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.2 * np.sin(0.02 * k)])), np.zeros(3)) * T0


def com_target(c0: np.ndarray, k: int) -> np.ndarray:
    return c0 + 0.02 * np.array([np.cos(0.02 * k) - 1.0, np.sin(0.02 * k), 0.0])


class QpikCase:
    def __init__(self, case: str):
        self.case = case
        self.robot, self.q0 = baxter() if case == "relative" else talos()
        robot = self.robot
        state = KinematicState(robot, self.q0)
        posture = PostureTask(robot, self.q0, weight=1e-3)
        tasks: list = [posture]
        if case == "relative":
            self.task = RelativeFrameTask(robot, "right_gripper", "left_gripper")
            self.task.set_target_from_state(state)
            self.T0 = pin.SE3(self.task.target_rotation, self.task.target_position)
        else:
            self.task = CenterOfMassTask(robot)
            self.c0 = self.task.com(state)
            for side in ("left", "right"):
                foot = FrameTask(robot, f"{side}_sole_link")
                foot.set_target_from_state(state)
                tasks.append(foot)
        tasks.insert(0, self.task)
        self.problem = Problem(
            robot, [Level(tasks=tasks, constraints=[JointPositionLimits(robot), VelocityLimits(robot)])]
        )

    def run(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        robot, task, problem = self.robot, self.task, self.problem
        model = robot.model
        state = KinematicState(robot, self.q0)
        problem.reset()
        times = []
        for k in range(1, steps + 1):
            if self.case == "relative":
                task.set_target(relative_target(self.T0, k))
            else:
                task.set_target(com_target(self.c0, k))
            t0 = time.perf_counter()
            result = problem.solve(state, DT)
            state.update(pin.integrate(model, state.q, result.dq))
            times.append(time.perf_counter() - t0)
        return np.array(times), np.array(state.q)


class PinkCase:
    def __init__(self, case: str):
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit

        self.pink, self.case = pink, case
        self.robot, self.q0 = baxter() if case == "relative" else talos()
        model = self.robot.model
        conf = pink.Configuration(model, model.createData(), self.q0)
        posture = pink.tasks.PostureTask(cost=np.sqrt(1e-3))
        posture.set_target(self.q0)
        self.tasks: list = [posture]
        if case == "relative":
            self.task = pink.tasks.RelativeFrameTask(
                "right_gripper", "left_gripper", position_cost=1.0, orientation_cost=1.0
            )
            self.task.set_target_from_configuration(conf)
            self.T0 = self.task.transform_target_to_root.copy()
        else:
            self.task = pink.tasks.ComTask(cost=1.0)
            self.c0 = pin.centerOfMass(model, model.createData(), self.q0)
            for side in ("left", "right"):
                foot = pink.tasks.FrameTask(f"{side}_sole_link", position_cost=1.0, orientation_cost=1.0)
                foot.set_target_from_configuration(conf)
                self.tasks.append(foot)
        self.tasks.insert(0, self.task)
        self.limits = [ConfigurationLimit(model, config_limit_gain=1.0), VelocityLimit(model)]

    def run(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        pink, model = self.pink, self.robot.model
        conf = pink.Configuration(model, model.createData(), self.q0)
        times = []
        for k in range(1, steps + 1):
            if self.case == "relative":
                self.task.set_target(relative_target(self.T0, k))
            else:
                self.task.set_target(com_target(self.c0, k))
            t0 = time.perf_counter()
            v = pink.solve_ik(conf, self.tasks, DT, solver="daqp", damping=1e-7, limits=self.limits, safety_break=False)
            conf.integrate_inplace(v, DT)
            times.append(time.perf_counter() - t0)
        return np.array(times), np.array(conf.q)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--core", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    core = pin_to_core(args.core)
    out = {}
    for case in ("relative", "com"):
        runners = {"qpik": QpikCase(case), "pink": PinkCase(case)}
        for r in runners.values():
            r.run(20)  # warm-up
        times: dict[str, list] = {name: [] for name in runners}
        final: dict[str, np.ndarray] = {}
        for _ in range(args.repeat):
            for name, r in runners.items():
                t, final[name] = r.run(args.steps)
                times[name].append(t)
        med = {name: float(np.median(np.concatenate(t))) * 1e6 for name, t in times.items()}
        gap = float(np.linalg.norm(pin.difference(runners["qpik"].robot.model, final["qpik"], final["pink"])))
        out[case] = {"qpik_us": med["qpik"], "pink_us": med["pink"], "pink_over_qpik": med["pink"] / med["qpik"],
                     "final_q_gap": gap}  # fmt: skip
        ratio = med["pink"] / med["qpik"]
        print(f"{case:9s} qpik {med['qpik']:7.1f} µs  Pink {med['pink']:7.1f} µs  Pink/qpik {ratio:.2f}"
              f"   (final configurations {gap:.2e} apart)")  # fmt: skip
    print(f"(core {core}, {args.repeat} × {args.steps} steps each, medians)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
