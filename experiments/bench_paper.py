"""Per-sample time of every controller, and of qp with every installed QP backend, on the paper scene.

A sample's time is the whole control step as the simulation measures it (controller step,
integration and kinematics update). Each configuration runs ``--repeat`` full passes of the
scene (360 samples on paper), interleaved round-robin with the other configurations after one warm-up
pass each; the figures are the median and 95th percentile over all samples of all passes, in
microseconds, and the ratios to qp with the default backend.

    python experiments/bench_paper.py [--repeat 3] [--scenario paper] [--steps N] [--controllers a,b]
        [--no-backends]

``--steps`` shortens the slow iterative controllers' runs (ejm iterates ~10³ times per sample).
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from qpik.runs import CONTROLLER_NAMES, controller_available, prepare_run, uses_solver
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.solvers import DEFAULT_SOLVER, NATIVE_SOLVERS, installed_solvers

Config = tuple[str, "str | None", "int | None", dict]


def _pass(name: str, scenario, solver: str | None, steps: int | None, settings: dict) -> np.ndarray:
    """One full pass of a fresh controller, with the scene's own controller parameters (its d_s, posture, …,
    as ``qpik run`` applies them) and ``settings``: every sample's step time [µs]."""
    scene, ctrl = prepare_run(scenario, name, solver, settings)
    return simulate(ctrl, scene, steps=steps).step_time * 1e6


def _interleaved(configs: list[Config], scenario: str, repeat: int) -> list[np.ndarray]:
    """Step times of every configuration, passes interleaved round-robin (one warm-up pass each first).

    Interleaving spreads the machine's slow phases over every configuration alike, so the ratios between
    configurations hold even when the absolute figures drift.
    """
    for config in configs:
        _pass(config[0], scenario, *config[1:])
    times: list[list[np.ndarray]] = [[] for _ in configs]
    for _ in range(repeat):
        for i, (name, solver, steps, settings) in enumerate(configs):
            times[i].append(_pass(name, scenario, solver, steps, settings))
    return [np.concatenate(t) for t in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=None, help="samples per pass (default: the whole path)")
    parser.add_argument("--slow-steps", type=int, default=60, help="samples per pass for ejm (default 60)")
    parser.add_argument("--controllers", default=",".join(CONTROLLER_NAMES), help="comma-separated controller names")
    parser.add_argument("--no-backends", action="store_true", help="only the default backend (no qp [solver] rows)")
    parser.add_argument(
        "--general", action="store_true", help="also qp, hqp and gpm on the general (Pinocchio) path, with ratios"
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    scenario = load_scenario(args.scenario)

    configs: list[Config] = []
    labels: list[str] = []
    notes: list[str] = []
    for name in [c.strip() for c in args.controllers.split(",") if c.strip()]:
        if name not in CONTROLLER_NAMES:
            notes.append(f"{name}: not a registered controller")
            continue
        if not controller_available(name):
            notes.append(f"{name}: skipped (its module is not installed)")
            continue
        solver = DEFAULT_SOLVER if uses_solver(name) else None
        steps = args.slow_steps if name.startswith("ejm") and args.steps is None else args.steps
        configs.append((name, solver, steps, {}))
        labels.append(name if solver is None else f"{name} [{solver}]")
        if args.general and name in ("qp", "hqp", "gpm"):
            configs.append((name, solver, steps, {"kinematics": "pinocchio"}))
            labels.append(f"{labels[-1]} pinocchio")
    if not args.no_backends:
        backends = installed_solvers() + [f"qpsolvers:{b}" for b in NATIVE_SOLVERS if b in installed_solvers()]
        for solver in backends:
            if solver != DEFAULT_SOLVER:
                configs.append(("qp", solver, args.steps, {}))
                labels.append(f"qp [{solver}]")
    times = _interleaved(configs, args.scenario, args.repeat)
    rows = [(label, float(np.median(t)), float(np.percentile(t, 95))) for label, t in zip(labels, times, strict=True)]

    ref = next((r for r in rows if r[0] == f"qp [{DEFAULT_SOLVER}]"), rows[0])
    print(f"scene {scenario.name}: {scenario.samples} samples x {args.repeat} passes; times in microseconds")
    print(f"{'controller [solver]':28s} {'median':>9s} {'p95':>9s} {'/ qp':>7s}")
    for label, med, p95 in rows:
        print(f"{label:28s} {med:9.1f} {p95:9.1f} {med / ref[1]:7.2f}")
    hqp = next((r for r in rows if r[0].startswith("hqp")), None)
    if hqp is not None:
        print(f"hqp (3 levels) / qp = {hqp[1] / ref[1]:.2f} (target <= 2); qp median {ref[1]:.1f} us")
    medians = dict((label, med) for label, med, _ in rows)
    for label in [r[0] for r in rows if r[0].endswith(" pinocchio")]:
        base = label.removesuffix(" pinocchio")
        print(f"{base}: general path / planar path = {medians[label] / medians[base]:.2f}")
    for note in notes:
        print("note:", note)


if __name__ == "__main__":
    main()
