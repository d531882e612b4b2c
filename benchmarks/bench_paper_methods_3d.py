"""Time per step of the paper's methods in 3D against the QP controller, on ``peer-panda-sphere``.

The scene is the peers' benchmark (the Panda, pose task along a circle, a sphere on the path, 15 link pairs,
d_s = 0.02 m): ``gpm`` with the links' closest points and its safety filter (the scene's defaults, as
``qpik run`` builds it), ``qp`` (dampers, posture, joint and velocity limits), and optionally ``ejm-newton``.
A step is the whole control step as the simulation times it (the controller's step and the state's update).
Passes alternate between the controllers in one process, pinned to one core; the figures are medians per step
over each pass and their ratio to qp's in the same pass.

    taskset -c 1 python benchmarks/bench_paper_methods_3d.py [--passes 5] [--controllers gpm,qp]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pinocchio as pin

from qpik import KinematicState
from qpik.runs import prepare_run


def run_pass(name: str, steps: int | None) -> tuple[float, float, int]:
    """(median step [µs], p95 [µs], samples where the safety filter held a pair) of one full run."""
    scenario, controller = prepare_run("peer-panda-sphere", name, None, {})
    model = scenario.robot.model
    state = KinematicState(scenario.robot, scenario.q0)
    controller.reset(state)
    times, held = [], 0
    for k in range(1, (steps or scenario.samples) + 1):
        reference = scenario.path.reference(k)
        t0 = time.perf_counter()
        result = controller.step(state, reference)
        state.update(pin.integrate(model, state.q, result.dq))
        times.append(time.perf_counter() - t0)
        held += result.info.get("held_pairs", 0.0) > 0
    return float(np.median(times) * 1e6), float(np.percentile(times, 95) * 1e6), held


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=5)
    parser.add_argument("--controllers", default="gpm,qp")
    parser.add_argument("--steps", type=int, help="samples per pass (default: the whole path)")
    args = parser.parse_args()
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if "qp" not in names:
        names.append("qp")
    cores = sorted(os.sched_getaffinity(0))
    load = os.getloadavg()[0]
    medians: dict[str, list[float]] = {n: [] for n in names}
    ratios: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(args.passes):
        this = {}
        for name in names:
            this[name] = run_pass(name, args.steps)
            medians[name].append(this[name][0])
        for name in names:
            ratios[name].append(this[name][0] / this["qp"][0])
    print(f"peer-panda-sphere, {args.passes} passes interleaved, cores {cores}, load {load:.1f} at the start")
    print("| controller | median step per pass [µs] | p95 of the last pass [µs] | × qp per pass | samples held |")
    print("|---|---|---|---|---|")
    for name in names:
        last = this[name]
        print(
            f"| {name} | {', '.join(f'{m:.0f}' for m in medians[name])} | {last[1]:.0f} "
            f"| {', '.join(f'{r:.2f}' for r in ratios[name])} | {last[2]} |"
        )


if __name__ == "__main__":
    main()
