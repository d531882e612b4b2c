"""What the calls of a user's control cycle cost beside one solve, on the peers' Panda scene, pinned to one core.

A loop sets its targets, updates the state and solves once per cycle. The calls that set targets and update
the state check what they are given (FrameTask.set_target: a finite position and a rotation matrix;
PostureTask.set_target: a configuration within the limits; KinematicState.update: a configuration of the
robot). This prints each call's time beside one ``Problem.solve`` of the scene (pose task, posture, limits),
measured in batches interleaved round by round, as the median over the batches of the per-call time, and
each call's share of the solve.

    python benchmarks/bench_cycle_calls.py [--rounds 200] [--batch 100] [--core 1]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from qpik import KinematicState, Level, Problem
from qpik.constraints import JointPositionLimits, VelocityLimits
from qpik.scenarios import load_scenario
from qpik.tasks import FrameTask, PostureTask


def calls(scene: str):
    """(name, zero-argument call) of the cycle's calls and of one solve, on ``scene``."""
    scenario = load_scenario(scene)
    robot, q0, dt = scenario.robot, np.array(scenario.q0), scenario.dt
    state = KinematicState(robot, q0)
    hand = FrameTask(robot, scenario.end_effector, rows="pose")
    posture = PostureTask(robot, q0, weight=1e-3, gain=0.1)
    problem = Problem(
        robot, [Level(tasks=[hand, posture], constraints=[JointPositionLimits(robot), VelocityLimits(robot)])]
    )
    placement = state.frame_placement(hand.frame_id)
    position, rotation = np.array(placement.translation) + np.array([0.05, 0.0, 0.0]), np.array(placement.rotation)
    hand.set_target(position=position, rotation=rotation)
    problem.solve(state, dt)
    return [
        ("Problem.solve (pose task, posture, limits)", lambda: problem.solve(state, dt)),
        ("FrameTask.set_target(position=, rotation=)", lambda: hand.set_target(position=position, rotation=rotation)),
        ("FrameTask.set_target(position=)", lambda: hand.set_target(position=position)),
        ("FrameTask.set_target_from_state(state)", lambda: hand.set_target_from_state(state)),
        ("PostureTask.set_target(q)", lambda: posture.set_target(q0)),
        ("KinematicState.update(q)", lambda: state.update(q0)),
    ]


def measure(named, rounds: int, batch: int) -> dict[str, float]:
    """Median over ``rounds`` of the per-call time [µs] of a batch of ``batch`` calls, the calls interleaved."""
    times: dict[str, list[float]] = {name: [] for name, _ in named}
    for r in range(rounds):
        order = named[r % len(named) :] + named[: r % len(named)]
        for name, call in order:
            t0 = time.perf_counter()
            for _ in range(batch):
                call()
            times[name].append((time.perf_counter() - t0) / batch * 1e6)
    return {name: float(np.median(t)) for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="peer-panda")
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--core", type=int, default=1)
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    core = args.core if args.core in cores else cores[-1]
    os.sched_setaffinity(0, {core})
    named = calls(args.scene)
    result = measure(named, args.rounds, args.batch)
    solve = result[named[0][0]]
    print(f"{args.scene}, pinned to core {core}, load average {os.getloadavg()[0]:.2f}; median per call [us]")
    for name, _ in named:
        share = "" if name == named[0][0] else f"  {100 * result[name] / solve:5.1f} % of a solve"
        print(f"  {name:45s} {result[name]:7.2f}{share}")


if __name__ == "__main__":
    main()
