"""The ``qpik`` command.

Exit status: 0 when a run reached its end or a reported failure (the JSON's ``success`` says which),
2 for bad input (one line on stderr, no traceback), 1 for an internal error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qpik.exceptions import InputError, QpikError

log = logging.getLogger("qpik")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of a usage dump."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"qpik: error: {message} (see 'qpik {self.prog.split()[-1]} --help')\n")


def _split_settings(pairs: Sequence[str]) -> dict[str, str]:
    settings: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set expects key=value, got {pair!r}")
        settings[key.strip()] = value.strip()
    return settings


def prepare_run(
    scenario_name: str, controller: str | None, solver: str | None, settings: dict[str, Any]
) -> tuple[Any, Any]:
    """Load the scenario, apply ``--set`` settings and build the controller; returns (scenario, controller)."""
    from qpik.exceptions import UnknownNameError
    from qpik.presets import controller_class
    from qpik.scenarios import SCENARIO_PARAMS, load_scenario

    scenario = load_scenario(scenario_name)
    defaults = dict(scenario.controller)
    default_type = defaults.pop("type", None)
    default_solver = defaults.pop("solver", None)
    name = controller or default_type or "pinv"
    cls = controller_class(name)
    fields = {f.name for f in dataclasses.fields(cls.Params)}
    if name != default_type:
        # the scene's parameters (e.g. its safety distance d_s) apply to every controller that has them
        defaults = {k: v for k, v in defaults.items() if k in fields}
    if solver is None and cls.uses_solver and name == default_type:
        solver = default_solver
    scenario_settings = {k: v for k, v in settings.items() if k in SCENARIO_PARAMS and k not in fields}
    controller_settings = {k: v for k, v in settings.items() if k not in scenario_settings}
    for key in controller_settings:
        if key not in fields:
            raise UnknownNameError(
                f"parameter of controller {name!r} or scenario setting",
                key,
                sorted(fields | set(SCENARIO_PARAMS)),
            )
    if scenario_settings:
        scenario = scenario.with_settings(scenario_settings)
    controller_obj = cls(scenario, {**defaults, **controller_settings}, solver)
    return scenario, controller_obj


def _write_json(obj: Any, target: str) -> None:
    text = json.dumps(obj, indent=2)
    if target == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(target).write_text(text + "\n")


def cmd_run(args: argparse.Namespace) -> int:
    from qpik.controllers.base import params_dict
    from qpik.metrics import compute_metrics
    from qpik.simulation import simulate

    scenario, controller = prepare_run(args.scenario, args.controller, args.solver, _split_settings(args.set))
    viewer = None
    if args.view:
        from qpik.viewer import LiveViewer

        viewer = LiveViewer(scenario, params=params_dict(controller.params))
        print(f"meshcat viewer at {viewer.url}", file=sys.stderr)
    traj = simulate(controller, scenario, steps=args.steps, progress=True, callback=viewer.update if viewer else None)
    metrics = compute_metrics(traj).to_dict()
    if args.json:
        _write_json(metrics, args.json)
    if args.json != "-":
        _print_summary(metrics)
    if args.save:
        saved = traj.save(args.save)
        log.info("trajectory saved to %s", saved)
    if args.plot:
        from qpik.plots import plot_run

        plot_run(scenario, traj, args.plot)
    if args.html:
        from qpik.viewer import export_html

        export_html(scenario, [traj], args.html)
    if viewer is not None:
        viewer.wait_for_interrupt()
    return 0


def _print_summary(m: dict[str, Any]) -> None:
    verdict = "success" if m["success"] else f"FAILED ({m['failure_reason']})"
    cp = m["min_clearance_control_points"]
    print(
        f"{m['scenario']} / {m['controller']}: {m['completed_steps']}/{m['steps']} samples, {verdict}\n"
        f"  arc {m['arc_deg']:.1f} deg, tracking error max {m['tracking_error_max']:.3e} m "
        f"rms {m['tracking_error_rms']:.3e} m\n"
        f"  min clearance links {m['min_clearance_links']:.4f} m"
        + (f", control points {cp:.4f} m" if cp is not None else "")
        + f", penetration samples {m['penetration_steps']}\n"
        f"  joint path {m['joint_path_length']:.3f} rad, max step {m['max_joint_step']:.4f} rad, "
        f"step time median {m['step_time_median_us']:.1f} us p95 {m['step_time_p95_us']:.1f} us, "
        f"iterations mean {m['iterations_mean']:.1f} max {m['iterations_max']}"
    )


def cmd_compare(args: argparse.Namespace) -> int:
    from qpik.compare import compare, summary_table, write_report

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    scenario, runs = compare(args.scenario, names, _split_settings(args.set), args.solver, args.steps)
    print(summary_table(runs), end="")
    if args.out:
        written = write_report(scenario, runs, args.out, html=True)
        print(f"wrote {len(written)} files to {args.out}")
    if args.html:
        from qpik.viewer import export_html

        export_html(scenario, [r.trajectory for r in runs], args.html)
    if args.json:
        _write_json([r.metrics for r in runs], args.json)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from qpik.viewer import LiveViewer, export_html, load_replay

    scenario, trajectories = load_replay(args.trajectory)
    if args.html:
        export_html(scenario, trajectories, args.html)
        return 0
    viewer = LiveViewer(scenario, params=trajectories[0].params)
    print(f"meshcat viewer at {viewer.url} (Ctrl-C to stop)", file=sys.stderr)
    viewer.play(trajectories)
    viewer.wait_for_interrupt()
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from qpik.scenarios import BUILTIN

    for name, factory in BUILTIN.items():
        doc = next(iter((factory.__doc__ or "").strip().splitlines()), "")
        print(f"{name:20s} {doc}")
    return 0


def cmd_solvers(args: argparse.Namespace) -> int:
    from qpik.solvers import solver_table

    for row in solver_table():
        print(row)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from qpik.sweep import Sweep, format_table, parse_grids, run_sweep, write_json
    from qpik.sweep import write_outputs as write_sweep

    settings = _split_settings(args.set)
    axes = parse_grids(args.grid, settings)
    sweep = Sweep(args.scenario, args.controller, axes, dict(settings), args.solver, args.steps)
    rows = run_sweep(
        sweep,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        skip_invalid=args.skip_invalid,
    )
    if args.out:
        files = write_sweep(rows, sweep, args.out, figures=not args.no_figures)
        log.info("sweep: wrote %s", ", ".join(str(f) for f in files))
    if args.json:
        write_json(rows, args.json)
    if args.json != "-":
        print(format_table(rows, axes))
        ok = sum(bool(r.get("success")) for r in rows)
        skipped = sum(bool(r.get("skipped")) for r in rows)
        print(
            f"{ok}/{len(rows)} grid points succeeded"
            + (f" ({skipped} skipped as invalid)" if skipped else "")
            + (f"; results in {args.out}" if args.out else "")
        )
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from qpik.campaign import CampaignConfig, format_summary, run_campaign
    from qpik.campaign import write_outputs as write_campaign

    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    result = run_campaign(
        CampaignConfig(scenes=args.scenes, seed=args.seed, base=args.scenario),
        controllers,
        settings=_split_settings(args.set),
        solver=args.solver,
        steps=args.steps,
        run_infeasible=args.run_infeasible,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )
    if args.out:
        files = write_campaign(result, args.out)
        log.info("campaign: wrote %s", ", ".join(str(f) for f in files))
    if args.json:
        _write_json(result.summary_dict(), args.json)
    if args.json != "-":
        print(format_summary(result))
    return 0


def _add_run_options(parser: argparse.ArgumentParser, set_help: str) -> None:
    """Options shared by `run` and `compare`."""
    parser.add_argument("--solver", help="QP backend for the QP controllers (see 'qpik solvers')")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    parser.add_argument("--steps", type=int, help="run only the first N samples")
    parser.add_argument("--json", metavar="PATH", help="write the metrics as JSON ('-' for stdout)")
    parser.add_argument("--html", metavar="FILE.html", help="write a standalone HTML animation")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="qpik", description="Redundant-arm control around obstacles: GPM, EJM and QP controllers.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    run = sub.add_parser("run", help="run one controller on a scenario")
    run.add_argument("scenario", help="built-in scenario name (see 'qpik scenarios') or a .toml file")
    run.add_argument("--controller", "-c", help="pinv, gpm, ejm, ejm-newton, qp, hqp")
    _add_run_options(run, "set a controller parameter or scenario setting (repeatable)")
    run.add_argument("--save", metavar="TRAJ.npz", help="save the trajectory (.npz + .json)")
    run.add_argument("--plot", metavar="FILE.png", help="draw the arm around the path and the clearance")
    run.add_argument("--view", action="store_true", help="show the run live in meshcat")
    run.set_defaults(func=cmd_run)

    cmp = sub.add_parser("compare", help="run several controllers on one scenario and compare them")
    cmp.add_argument("scenario", nargs="?", default="paper", help="built-in scenario or .toml file (default: paper)")
    cmp.add_argument("--controllers", default="pinv,gpm,ejm,ejm-newton,qp,hqp", help="comma-separated names")
    _add_run_options(cmp, "set a parameter for every controller that has it (repeatable)")
    cmp.add_argument("--out", metavar="DIR", help="write summary.json, summary.md, figures and animation.html")
    cmp.set_defaults(func=cmd_compare)

    view = sub.add_parser("view", help="replay saved trajectories in meshcat (several: one arm each)")
    view.add_argument("trajectory", nargs="+", help="TRAJ.npz written by 'qpik run --save' (its .json beside it)")
    view.add_argument("--html", metavar="FILE.html", help="write a standalone HTML animation instead of serving")
    view.set_defaults(func=cmd_view)

    sc = sub.add_parser("scenarios", help="list the built-in scenarios")
    sc.set_defaults(func=cmd_scenarios)
    so = sub.add_parser("solvers", help="list the QP backends found")
    so.set_defaults(func=cmd_solvers)
    swp = sub.add_parser(
        "sweep",
        help="run one controller over a grid of parameters (heatmaps, CSV, JSON)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run SCENARIO once per point of a grid over controller parameters and scenario settings.\n"
        "Each --grid NAME=VALUES adds an axis; VALUES is a list v1,v2,... or linspace:START:STOP:N or\n"
        "logspace:START:STOP:N (N geometric steps from START to STOP, both > 0). NAME is a parameter as\n"
        "named in the run JSON's params, or a scenario setting (samples, dt, tolerance, arc).",
        epilog="example:\n  qpik sweep paper --controller gpm --grid eta=0.05,0.1,0.2,0.5,1 "
        "--grid rho0=0.8,1.0,1.5,2.0,2.5 --workers 2 --out sweep-gpm\n"
        "writes sweep-gpm/sweep.json (a list of run objects, each with its grid point), sweep.csv and\n"
        "heatmap_{success,min_clearance,joint_path_length,step_time}.png (2-D grids).",
    )
    swp.add_argument("scenario", nargs="?", default="paper", help="built-in scenario or .toml file (default: paper)")
    swp.add_argument("--controller", "-c", help="pinv, gpm, ejm, ejm-newton, qp, hqp")
    swp.add_argument("--solver", help="QP backend (see 'qpik solvers')")
    swp.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="NAME=VALUES",
        help="a grid axis: NAME=v1,v2,... | NAME=linspace:A:B:N | NAME=logspace:A:B:N (repeatable)",
    )
    swp.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="a fixed setting for every point (repeatable)"
    )
    swp.add_argument("--steps", type=int, help="run only the first N samples of each point")
    swp.add_argument("--workers", type=int, default=1, help="local worker processes (default 1; 0 = one per CPU)")
    swp.add_argument(
        "--scheduler", metavar="ADDRESS", help="run on a Dask distributed scheduler (e.g. tcp://host:8786)"
    )
    swp.add_argument("--out", metavar="DIR", help="write sweep.json, sweep.csv and heatmaps into DIR")
    swp.add_argument("--json", metavar="PATH", help="write the list of run objects as JSON ('-' for stdout)")
    swp.add_argument("--no-figures", action="store_true", help="with --out, skip the PNG heatmaps")
    swp.add_argument("--skip-invalid", action="store_true", help="leave out points whose values the controller refuses")
    swp.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    swp.set_defaults(func=cmd_sweep)

    cpg = sub.add_parser(
        "campaign",
        help="randomised scenes on the planar arm: success rates with Wilson intervals",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Draw random scenes around the planar arm (circle centre, radius, start angle alpha0 and a\n"
        "self-motion of q0 that keeps M_E on the start of the path), classify each as reachable or not by a\n"
        "geometric test, run every controller on the reachable ones, and report the success rate per\n"
        "controller with a 95% Wilson interval and the medians of the metrics.",
        epilog="example:\n  qpik campaign --controllers pinv,gpm --scenes 200 --seed 1 --workers 2 --out campaign",
    )
    cpg.add_argument("scenario", nargs="?", default="paper", help="planar base scene (default: paper)")
    cpg.add_argument("--controllers", default="pinv,gpm,ejm,ejm-newton,qp,hqp", help="comma-separated names")
    cpg.add_argument("--scenes", type=int, default=200, help="number of random scenes (default 200)")
    cpg.add_argument("--seed", type=int, default=2026, help="random seed (default 2026)")
    cpg.add_argument("--solver", help="QP backend for the QP controllers")
    cpg.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="a parameter for every controller that has it"
    )
    cpg.add_argument("--steps", type=int, help="run only the first N samples of each scene")
    cpg.add_argument("--run-infeasible", action="store_true", help="also run the scenes classified unreachable")
    cpg.add_argument("--workers", type=int, default=1, help="local worker processes (default 1; 0 = one per CPU)")
    cpg.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed scheduler")
    cpg.add_argument("--out", metavar="DIR", help="write scenes.json, runs.json, summary.json/.md, figures")
    cpg.add_argument("--json", metavar="PATH", help="write the summary as JSON ('-' for stdout)")
    cpg.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    cpg.set_defaults(func=cmd_campaign)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="qpik: %(message)s", stream=sys.stderr
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except QpikError as err:
        print(f"qpik: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qpik: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            raise
        print(
            f"qpik: internal error: {type(err).__name__}: {err} (run with --debug for a traceback)",
            file=sys.stderr,
        )
        return 1


def entry_point() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry_point()
