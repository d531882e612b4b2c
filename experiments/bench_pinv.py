"""Benchmark: the 360-sample pinv baseline on the paper scene (after import).

Run: python experiments/bench_pinv.py [--repeat 5]
Prints the wall time of a whole run (build + simulate + metrics) and the per-sample step time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qpik import make_controller
from qpik.metrics import compute_metrics
from qpik.scenarios import load_scenario
from qpik.simulation import simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    walls, medians, p95s = [], [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        scenario = load_scenario("paper")
        traj = simulate(make_controller("pinv", scenario))
        m = compute_metrics(traj)
        walls.append(time.perf_counter() - t0)
        medians.append(m.step_time_median_us)
        p95s.append(m.step_time_p95_us)
    print(f"pinv on paper, {m.completed_steps} samples, {args.repeat} runs")
    print(
        f"  whole run (load + simulate + metrics): median {np.median(walls) * 1e3:.1f} ms, "
        f"min {np.min(walls) * 1e3:.1f} ms"
    )
    print(f"  step time: median {np.median(medians):.1f} us, p95 {np.median(p95s):.1f} us")
    print(
        f"  control steps are {np.median(medians) * m.completed_steps / 1e3 / (np.median(walls) * 1e3):.0%} "
        "of the run's wall time (the rest: distances for metrics, bookkeeping, loading)"
    )


if __name__ == "__main__":
    main()
