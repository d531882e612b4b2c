"""What the cascade's check at the new configuration costs per step (``Problem(priority_tolerance=...)``).

A three-level Problem built by hand (dampers and limits; the scene's end-effector task; a posture towards q0,
gain 0.05), stepped along the scene's path with the check off (``priority_tolerance=None``, first-order
priorities, as the ``hqp`` preset runs) and on (the default 1e-4), interleaved, pinned to one core; medians
per step of three runs each.

    python benchmarks/bench_priority_check.py [--scenes paper,peer-panda,peer-panda-sphere]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem
from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.runs import prepare_run
from qpik.tasks import FrameTask, PostureTask


def build(name: str, tolerance: float | None):
    scenario, controller = prepare_run(name, "qp", None, {})
    p, robot = controller.params, scenario.robot
    frame = robot.frame_id(scenario.end_effector)
    rotation0 = np.array(KinematicState(robot, scenario.q0).frame_placement(frame).rotation)
    hand = FrameTask(robot, scenario.end_effector, rows=scenario.task_type)
    hard = [JointPositionLimits(robot), VelocityLimits(robot)]
    if scenario.obstacles:
        hard.insert(0, VelocityDamper(robot, d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, distances=scenario.link_distances()))
    levels = [Level(constraints=hard), Level(tasks=[hand]), Level(tasks=[PostureTask(robot, scenario.q0, gain=0.05)])]
    return scenario, hand, Problem(robot, levels, priority_tolerance=tolerance), rotation0


def run(name: str, tolerance: float | None) -> float:
    """Median step [µs] of one run along the scene's path."""
    scenario, hand, problem, rotation0 = build(name, tolerance)
    state, times = KinematicState(scenario.robot, scenario.q0), []
    for k in range(1, scenario.samples + 1):
        ref = scenario.path.reference(k)
        if hand.rotation_rows.size:
            hand.set_target(position=ref.position, rotation=ref.rotation @ rotation0)
        else:
            hand.set_target(position=ref.position)
        t0 = time.perf_counter()
        result = problem.solve(state, scenario.dt)
        state.update(pin.integrate(scenario.robot.model, state.q, result.dq))
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="paper,peer-panda,peer-panda-sphere")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    for name in args.scenes.split(","):
        off, on = [], []
        for _ in range(3):
            off.append(run(name, None))
            on.append(run(name, 1e-4))
        a, b = float(np.median(off)), float(np.median(on))
        print(f"{name}: first-order {a:.1f} µs, checked at q ⊕ Δq {b:.1f} µs per step (+{b - a:.1f} µs, {b / a:.2f}×)")


if __name__ == "__main__":
    main()
