"""Time per step of path following against trajectory tracking, on the same one-level Problem.

The scene is ``peer-panda-sphere`` (the Panda of example-robot-data, pose task along a circle, a sphere on
the path, posture, dampers, joint and velocity limits: the problem of ``bench_peers.py``). Trajectory:
a FrameTask whose target is the path's point k. Path: a PathTask on the same path (qpik.tasks.path), stepped
by its cycle (on schedule the clock's step, and a second solve with the progress free when it leaves more
than the lag tolerance; behind the schedule one solve with the progress free). The two runs go in lockstep, a
cycle of one then a cycle of the other, pinned to one core; the figures are medians per step.

    python benchmarks/bench_path_following.py [--passes 5]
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
from qpik.tasks import FrameTask, PathTask, PostureTask


def build(follow: str):
    scenario, controller = prepare_run("peer-panda-sphere", "qp", None, {})
    p, robot = controller.params, scenario.robot
    rotation0 = np.array(
        KinematicState(robot, scenario.q0).frame_placement(robot.frame_id(scenario.end_effector)).rotation
    )
    if follow == "path":
        hand = PathTask(robot, scenario.end_effector, scenario.path, rows="pose", start_rotation=rotation0)
    else:
        hand = FrameTask(robot, scenario.end_effector, rows="pose")
    bodies = scenario.link_distances().body_names
    damper = VelocityDamper(robot, list(scenario.obstacles), d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, bodies=bodies)
    tasks = [hand, PostureTask(robot, scenario.q0, weight=p.posture, gain=p.posture_gain)] if p.posture > 0 else [hand]
    level = Level(tasks=tasks, constraints=[damper, JointPositionLimits(robot), VelocityLimits(robot)])
    return scenario, hand, Problem(robot, [level], damping=p.damping), rotation0


def cycles(follow: str):
    """One run, a cycle per ``next``: yields (cycle time [s], whether the progress was free)."""
    scenario, hand, problem, rotation0 = build(follow)
    model, dt = scenario.robot.model, scenario.dt
    state = KinematicState(scenario.robot, scenario.q0)
    for k in range(1, 2 * scenario.samples + 1):
        if follow == "path":
            t0 = time.perf_counter()
            result = hand.step(problem, state, dt)
            hand.advance(result)
            state.update(pin.integrate(model, state.q, result.dq))
            t1 = time.perf_counter()
            yield t1 - t0, hand.free
            if hand.completed:
                return
        else:
            ref = scenario.path.reference(min(k, scenario.samples))
            hand.set_target(position=ref.position, rotation=ref.rotation @ rotation0)
            t0 = time.perf_counter()
            result = problem.solve(state, dt)
            state.update(pin.integrate(model, state.q, result.dq))
            t1 = time.perf_counter()
            yield t1 - t0, False
            if k == scenario.samples:
                return


def run_pass() -> dict[str, tuple[float, float, int]]:
    """Both runs in lockstep, a cycle of one then a cycle of the other (so that both see the same load of a
    shared machine): per run (median step [µs], fraction of cycles with the progress free, cycles)."""
    runs = {follow: cycles(follow) for follow in ("trajectory", "path")}
    times: dict[str, list[float]] = {follow: [] for follow in runs}
    free: dict[str, int] = dict.fromkeys(runs, 0)
    while runs:
        for follow in list(runs):
            step = next(runs[follow], None)
            if step is None:
                del runs[follow]
                continue
            times[follow].append(step[0])
            free[follow] += step[1]
    return {f: (float(np.median(t) * 1e6), free[f] / len(t), len(t)) for f, t in times.items()}


def same_states() -> tuple[float, float]:
    """(trajectory solve, path solve with the progress free) [µs], medians at the trajectory run's own
    configurations: what the extra variable costs where the arm is the same."""
    scenario, hand, clock, rotation0 = build("trajectory")
    _, follow, along, _ = build("path")
    model, dt = scenario.robot.model, scenario.dt
    state = KinematicState(scenario.robot, scenario.q0)
    a, b = [], []
    for k in range(1, scenario.samples + 1):
        ref = scenario.path.reference(k)
        hand.set_target(position=ref.position, rotation=ref.rotation @ rotation0)
        follow.cycle, follow.s = k - 1, float(k - 1)
        follow.begin()
        follow.free = True
        t0 = time.perf_counter()
        along.solve(state, dt)
        t1 = time.perf_counter()
        result = clock.solve(state, dt)
        t2 = time.perf_counter()
        b.append(t1 - t0)
        a.append(t2 - t1)
        state.update(pin.integrate(model, state.q, result.dq))
    return float(np.median(a) * 1e6), float(np.median(b) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=5)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    figures: dict[str, list[tuple[float, float, int]]] = {"trajectory": [], "path": []}
    for _ in range(args.passes):
        for follow, figure in run_pass().items():
            figures[follow].append(figure)
    same = [same_states() for _ in range(args.passes)]
    clock = float(np.median([f[0] for f in figures["trajectory"]]))
    for follow, runs in figures.items():
        step = float(np.median([f[0] for f in runs]))
        print(
            f"{follow:>10}: {step:7.1f} µs per step (passes: {', '.join(f'{f[0]:.0f}' for f in runs)}); "
            f"progress free in {runs[0][1]:.0%} of {runs[0][2]} cycles; {step / clock:.2f}× the trajectory step"
        )
    a, b = float(np.median([f[0] for f in same])), float(np.median([f[1] for f in same]))
    print(f"at the trajectory run's configurations: one solve {a:.1f} µs, with the progress variable {b:.1f} µs "
          f"({b / a:.2f}×)")  # fmt: skip


if __name__ == "__main__":
    main()
