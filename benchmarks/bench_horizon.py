"""Cost per cycle of the horizon controller (``mpc``) against one ``qp`` step, on the same scene.

The scene is ``peer-panda-sphere`` (the Panda of example-robot-data, pose task along a circle, a sphere on the
path, posture, dampers on 15 pairs, joint and velocity limits) by default; ``--scene panda-sphere`` takes the
built-in scene with its SRDF self pairs (60 pairs, coal's general path). Each pass runs the whole path once per
controller, the controllers alternating pass by pass (interleaved), pinned to one core; a cycle's time is the
controller's step and the kinematics update, as in every run's ``step_time``. For each horizon N (stages, the
default stride) the figures are the median and p95 per cycle over all passes, the ratio of the medians to qp's,
and the share of cycles over 10 ms (100 Hz on one core: every cycle within its 10 ms sample), on the wall clock
and in CPU time (the process's own: a cycle another process preempts on a shared core costs wall time only).

    python benchmarks/bench_horizon.py [--passes 3] [--horizons 5,10,20] [--scene peer-panda-sphere]
"""

from __future__ import annotations

import os

# one core: BLAS on one thread (set before numpy loads it; the affinity set in main would pin this thread only,
# and OpenBLAS's own threads, spread over the other cores, make the larger horizons' products wait on them)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np
import pinocchio as pin

from qpik.runs import prepare_run
from qpik.state import KinematicState


def run_pass(scene: str, controller: str, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """The cycle times of one run of the whole path: wall-clock and CPU (this process's) [s]."""
    scenario, ctl = prepare_run(scene, controller, None, settings)
    model = scenario.robot.model
    state = KinematicState(scenario.robot, scenario.q0)
    ctl.reset(state)
    wall, cpu = np.empty(scenario.samples), np.empty(scenario.samples)
    for k in range(1, scenario.samples + 1):
        reference = scenario.path.reference(k)
        t0, c0 = time.perf_counter(), time.process_time()
        result = ctl.step(state, reference)
        state.update(pin.integrate(model, state.q, result.dq))
        wall[k - 1], cpu[k - 1] = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--horizons", default="5,10,20")
    parser.add_argument("--scene", default="peer-panda-sphere")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    configs = {"qp": ("qp", {})}
    for n in (int(v) for v in args.horizons.split(",")):
        configs[f"mpc N={n}"] = ("mpc", {"horizon": n})
    times: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {name: [] for name in configs}
    for _ in range(args.passes):
        for name, (controller, settings) in configs.items():
            times[name].append(run_pass(args.scene, controller, settings))
    qp_wall = float(np.median(np.concatenate([w for w, _ in times["qp"]])))
    qp_cpu = float(np.median(np.concatenate([c for _, c in times["qp"]])))
    print(f"{args.scene}, {args.passes} interleaved passes, one core (a shared machine: ratios, not absolutes); "
          "wall clock, then CPU time of this process")  # fmt: skip
    for name, runs in times.items():
        wall, cpu = np.concatenate([w for w, _ in runs]), np.concatenate([c for _, c in runs])
        median, p95, over = float(np.median(wall)), float(np.percentile(wall, 95)), float(np.mean(wall > 0.010))
        cpu_median, cpu_p95 = float(np.median(cpu)), float(np.percentile(cpu, 95))
        print(f"{name:>10}: wall median {median * 1e6:7.0f} µs, p95 {p95 * 1e6:7.0f} µs, {median / qp_wall:6.1f}× qp, "
              f"over 10 ms {over:6.1%}; CPU median {cpu_median * 1e6:7.0f} µs, p95 {cpu_p95 * 1e6:7.0f} µs, "
              f"{cpu_median / qp_cpu:6.1f}× qp")  # fmt: skip


if __name__ == "__main__":
    main()
