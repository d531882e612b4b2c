"""What pairs that cannot touch cost: a thousand self pairs, a hundred far spheres, against the few that matter.

- ``tiago``: TIAGo (example-robot-data's tiago.urdf; the torso and the 7-joint arm move, everything else is
  locked; no SRDF: about a thousand self pairs) with a pose task on ``arm_tool_link`` along a circle of radius
  0.12 m, a posture task, joint and velocity limits and a damper on a 0.05 m ball near the hand (d_s 0.02 m,
  d_infl 0.10 m, ξ 0.04 m); the same problem with ``self_collision`` on and off, solved at the same states
  (those of the run with self-collision), interleaved step by step.
- ``spheres``: the Panda of ``peer-panda-sphere`` (the peers' circle, pose task, posture, limits; d_s 0.02 m,
  d_infl 0.30 m, ξ 0.25 m) with its one sphere, and with that sphere and 99 more scattered 1.4–2.4 m from the
  base (every one beyond d_infl of every body at every state: checked and printed), interleaved the same way.

Each figure is the median over every timed solve (``Problem.solve``, the rows and the QP) of ``--passes``
passes, on one pinned core, with the ratio of the two medians; the machine's load is printed.

    python benchmarks/bench_pairs.py [--case tiago|spheres|both] [--passes 3] [--core 1] [--json FILE]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem
from qpik.collision import CoalDistanceModel, load_arm
from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.geometry import Sphere
from qpik.scenarios import load_scenario
from qpik.scenarios.arms import example_robot_data_dir, example_robot_package_dirs
from qpik.tasks import FrameTask, PostureTask

DT = 0.01


def pin_to_core(core: int) -> int:
    cores = sorted(os.sched_getaffinity(0))
    chosen = core if core in cores else cores[-1]
    os.sched_setaffinity(0, {chosen})
    return chosen


def interleave(problems: list, targets: list, robot, q0: np.ndarray, steps: int, passes: int, lead: int) -> list:
    """Per problem, every solve's time [s]: each step solves every problem at the same state (the order turned
    every step), the state moved by the step of problem ``lead``."""
    times: list[list[float]] = [[] for _ in problems]
    was = gc.isenabled()
    gc.disable()
    try:
        for _ in range(passes):
            q = q0.copy()
            states = [KinematicState(robot, q0) for _ in problems]
            for k in range(steps):
                for task, target in targets:
                    task.set_target(**target(k))
                order = range(len(problems)) if k % 2 else range(len(problems) - 1, -1, -1)
                for i in order:
                    states[i].update(q)
                    t0 = time.perf_counter()
                    result = problems[i].solve(states[i], DT)
                    times[i].append(time.perf_counter() - t0)
                    if i == lead:
                        dq = result.dq
                q = pin.integrate(robot.model, q, dq)
    finally:
        if was:
            gc.enable()
    return times


def tiago_case(passes: int) -> dict:
    urdf = example_robot_data_dir() / "tiago_description/robots/tiago.urdf"
    full = pin.buildModelFromUrdf(str(urdf))
    keep = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
    locked = [n for n in list(full.names)[1:] if n not in keep]
    robot = load_arm(urdf, example_robot_package_dirs(), locked_joints=locked)
    q0 = np.array([0.269, 0.575, -0.668, -1.254, 1.782, 1.097, 0.68, -1.289])
    M0 = KinematicState(robot, q0).frame_placement(robot.frame_id("arm_tool_link")).copy()
    ball = Sphere("ball", tuple(M0.translation + np.array([0.0, -0.12, 0.12])), 0.05)
    problems, targets, dampers = [], [], []
    for self_collision in (True, False):
        hand = FrameTask(robot, "arm_tool_link", rows="pose")
        avoid = VelocityDamper(robot, [ball], d_s=0.02, d_infl=0.10, xi=0.04, self_collision=self_collision)
        posture = PostureTask(robot, q0, weight=1e-3, gain=0.1)
        problems.append(Problem(robot, [Level(tasks=[hand, posture], constraints=[avoid, JointPositionLimits(robot),
                                                                                 VelocityLimits(robot)])]))  # fmt: skip
        dampers.append(avoid)

        def target(k, R=M0.rotation):
            a = 2 * np.pi * k / 300
            return {"position": M0.translation + 0.12 * np.array([0.0, np.cos(a) - 1.0, np.sin(a)]), "rotation": R}

        targets.append((hand, target))
    times = interleave(problems, targets, robot, q0, 300, passes, lead=0)
    on, off = (float(np.median(t)) * 1e6 for t in times)
    return {"self_pairs": len(dampers[0].distances.self_pairs), "rows": len(dampers[0].names),
            "solve_self_us": on, "solve_without_us": off, "ratio": on / off}  # fmt: skip


def far_spheres(count: int, seed: int = 3) -> list[Sphere]:
    """``count`` spheres (radius 0.03–0.08 m) 1.4–2.4 m from the Panda's base, above the floor."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        c = u * rng.uniform(1.4, 2.4)
        if c[2] > 0.05:
            out.append(Sphere(f"far{len(out)}", tuple(c), float(rng.uniform(0.03, 0.08))))
    return out


def spheres_case(passes: int) -> dict:
    scene = load_scenario("peer-panda-sphere")
    robot, q0 = scene.robot, np.array(scene.q0)
    bodies = [b for b in scene.link_distances().body_names]
    sphere = scene.obstacles[0]
    rotation0 = np.array(KinematicState(robot, q0).frame_placement(robot.frame_id(scene.end_effector)).rotation)
    problems, targets, dampers = [], [], []
    for obstacles in ([sphere, *far_spheres(99)], [sphere]):
        hand = FrameTask(robot, scene.end_effector, rows="pose")
        distances = CoalDistanceModel(robot, obstacles, bodies=bodies)
        avoid = VelocityDamper(robot, d_s=0.02, d_infl=0.30, xi=0.25, distances=distances)
        posture = PostureTask(robot, q0, weight=1e-3, gain=1.0)
        problems.append(Problem(robot, [Level(tasks=[hand, posture], constraints=[avoid, JointPositionLimits(robot),
                                                                                 VelocityLimits(robot)])]))  # fmt: skip
        dampers.append(avoid)

        def target(k, path=scene.path, R0=rotation0):
            ref = path.reference(min(k + 1, path.samples))
            return {"position": ref.position, "rotation": ref.rotation @ R0}

        targets.append((hand, target))
    steps = scene.path.samples
    times = interleave(problems, targets, robot, q0, steps, passes, lead=1)
    # the far spheres stay beyond d_infl at every state of the run
    state, nearest, q = KinematicState(robot, q0), np.inf, q0.copy()
    many = dampers[0].distances
    for k in range(steps):
        targets[1][0].set_target(**targets[1][1](k))
        state.update(q)
        d = many.evaluate(state, with_rows=False).d[len(bodies) :]
        nearest = min(nearest, float(d.min()))
        q = pin.integrate(robot.model, q, problems[1].solve(state, DT).dq)
    many_us, one_us = (float(np.median(t)) * 1e6 for t in times)
    return {"pairs": len(many.names), "far_nearest_m": nearest, "solve_100_us": many_us, "solve_1_us": one_us,
            "ratio": many_us / one_us}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", default="both", choices=("tiago", "spheres", "both"))
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--core", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    core = pin_to_core(args.core)
    print(f"pinned to core {core}; load average {os.getloadavg()[0]:.2f}")
    out = {}
    if args.case in ("tiago", "both"):
        out["tiago"] = r = tiago_case(args.passes)
        print(f"tiago: {r['self_pairs']} self pairs ({r['rows']} damper rows): one solve {r['solve_self_us']:.1f} us "
              f"against {r['solve_without_us']:.1f} us without self-collision: {r['ratio']:.2f}x")  # fmt: skip
    if args.case in ("spheres", "both"):
        out["spheres"] = r = spheres_case(args.passes)
        print(f"spheres: {r['pairs']} pairs (99 far spheres, the nearest {r['far_nearest_m']:.3f} m from a body): "
              f"one solve {r['solve_100_us']:.1f} us against {r['solve_1_us']:.1f} us with the one sphere: "
              f"{r['ratio']:.2f}x")  # fmt: skip
    print(f"load average after the run {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
