"""Per-sample time of every controller, and of qp with every installed QP backend, on the paper scene.

A sample's time is the whole control step as the simulation measures it (controller step,
integration and kinematics update). Each configuration runs ``--repeat`` full passes of the
scene (360 samples); the figures are the median and 95th percentile over all samples of all
passes, in microseconds, and the ratios to qp with the default backend.

    python experiments/bench_paper.py [--repeat 3] [--scenario paper] [--steps N] [--controllers a,b]

``--steps`` shortens the slow iterative controllers' runs (ejm iterates ~10³ times per sample).
"""

from __future__ import annotations

import argparse
import importlib
import logging

import numpy as np

from qpik.controllers import CONTROLLERS, controller_class, make_controller
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.solvers import DEFAULT_SOLVER, NATIVE_SOLVERS, installed_solvers


def _times(name: str, scenario, solver: str | None, repeat: int, steps: int | None = None) -> np.ndarray:
    samples = []
    for _ in range(repeat):
        ctrl = make_controller(name, scenario, solver=solver)
        traj = simulate(ctrl, scenario, steps=steps)
        samples.append(traj.step_time)
    return np.concatenate(samples) * 1e6


def _available(name: str) -> str | None:
    module = CONTROLLERS[name].split(":")[0]
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as err:
        return f"module {err.name} not found"
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=None, help="samples per pass (default: the whole path)")
    parser.add_argument("--slow-steps", type=int, default=60, help="samples per pass for ejm (default 60)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated controller names")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    scenario = load_scenario(args.scenario)

    rows: list[tuple[str, float, float]] = []
    notes: list[str] = []
    for name in [c.strip() for c in args.controllers.split(",") if c.strip()]:
        if name not in CONTROLLERS:
            notes.append(f"{name}: not a registered controller")
            continue
        missing = _available(name)
        if missing:
            notes.append(f"{name}: skipped ({missing})")
            continue
        cls = controller_class(name)
        solver = DEFAULT_SOLVER if cls.uses_solver else None
        steps = args.slow_steps if name.startswith("ejm") and args.steps is None else args.steps
        t = _times(name, scenario, solver, args.repeat, steps)
        label = name if solver is None else f"{name} [{solver}]"
        rows.append((label, float(np.median(t)), float(np.percentile(t, 95))))
    backends = installed_solvers() + [f"qpsolvers:{b}" for b in NATIVE_SOLVERS if b in installed_solvers()]
    for solver in backends:
        if solver == DEFAULT_SOLVER:
            continue
        t = _times("qp", scenario, solver, args.repeat, args.steps)
        rows.append((f"qp [{solver}]", float(np.median(t)), float(np.percentile(t, 95))))

    ref = next((r for r in rows if r[0] == f"qp [{DEFAULT_SOLVER}]"), rows[0])
    print(f"scene {scenario.name}: {scenario.samples} samples x {args.repeat} passes; times in microseconds")
    print(f"{'controller [solver]':28s} {'median':>9s} {'p95':>9s} {'/ qp':>7s}")
    for label, med, p95 in rows:
        print(f"{label:28s} {med:9.1f} {p95:9.1f} {med / ref[1]:7.2f}")
    hqp = next((r for r in rows if r[0].startswith("hqp")), None)
    if hqp is not None:
        print(f"hqp (3 levels) / qp = {hqp[1] / ref[1]:.2f} (target <= 2.5); qp median {ref[1]:.1f} us (target <= 25)")
    for note in notes:
        print("note:", note)


if __name__ == "__main__":
    main()
