"""The ``qpik`` command: it parses the arguments, calls the library and prints.

Exit status: 0 when a run reached its end or a reported failure (the JSON's ``success`` says which),
2 for bad input (one line on stderr, no traceback), 1 for an internal error, 130 when Ctrl-C stopped
the command (a sweep or campaign writes what finished, marked partial, first).

Only this module prints; the library logs. Python warnings are routed into logging and shown with
``--verbose`` only, so that an error stays one line.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from qpik.exceptions import InputError, QpikError
from qpik.outputs import FIGURE_SUFFIXES, check_distinct, check_output_file, check_output_folder

log = logging.getLogger("qpik")

#: controllers a campaign runs by default: all but the transpose EJM (tens of seconds per scene)
CAMPAIGN_CONTROLLERS = ("pinv", "gpm", "ejm-newton", "qp", "hqp")
#: exit status when Ctrl-C stopped a command
INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of a usage dump."""

    def error(self, message: str) -> NoReturn:
        command = " ".join(self.prog.split()[1:])  # the subcommand ('' for qpik itself)
        self.exit(2, f"qpik: error: {message} (see '{' '.join(['qpik', command]).strip()} --help')\n")


class _StdoutFailed(Exception):
    """Standard output could not be written (a full disk, a closed pipe)."""


def _out(*values: Any, end: str = "\n") -> None:
    """print to standard output; its failure is a :class:`_StdoutFailed`, told apart from a file's."""
    try:
        print(*values, end=end)
    except OSError as err:
        raise _StdoutFailed(err) from None


def _write_json(obj: Any, target: str) -> None:
    text = json.dumps(obj, indent=2)
    if target == "-":
        _out(text)
    else:
        Path(target).write_text(text + "\n")


def _check_outputs(args: argparse.Namespace) -> None:
    """Every output path of the command checked before it runs (exit 2, nothing written)."""
    from qpik.trajectory import npz_path, sidecar_path

    files: list[tuple[str, Path]] = []
    if getattr(args, "json", None) is not None and args.json != "-":
        files.append(("--json", check_output_file(args.json, "--json")))
    if getattr(args, "save", None) is not None:
        if not args.save.strip():
            raise InputError("--save is empty; expected a file name")
        if Path(args.save).exists() and not Path(args.save).is_file() and not Path(args.save).is_dir():
            raise InputError(f"--save {args.save!r} is not a regular file (a device?); expected a file name")
        npz = npz_path(args.save)
        files.append(("--save", check_output_file(npz, "--save")))
        files.append(("--save (its sidecar)", check_output_file(sidecar_path(npz), "--save")))
    if getattr(args, "plot", None) is not None:
        files.append(("--plot", check_output_file(args.plot, "--plot", FIGURE_SUFFIXES)))
    if getattr(args, "html", None) is not None:
        files.append(("--html", check_output_file(args.html, "--html")))
    if getattr(args, "out", None) is not None:
        if not args.out.strip():
            raise InputError("--out is empty; expected a folder name")
        check_output_folder(args.out, "--out")
    check_distinct(files)


#: the signals that stopped the command (SIGTERM, SIGHUP), in order; empty for Ctrl-C
_STOPPED_BY: list[int] = []


def _stop(signum: int, frame: Any) -> None:
    """SIGTERM or SIGHUP: stop as Ctrl-C does (the work done is written, marked partial); a second signal while
    the partial results are written is recorded only, so that the writing ends."""
    _STOPPED_BY.append(signum)
    if len(_STOPPED_BY) == 1:
        raise KeyboardInterrupt


def _exit_status() -> int:
    """128 + the number of the signal that stopped the command (130 for Ctrl-C)."""
    return 128 + _STOPPED_BY[0] if _STOPPED_BY else INTERRUPTED


def _interrupted(done: int, what: str, total: int | None = None) -> int:
    of = f" of {total}" if total is not None else ""
    by = f" by {signal.Signals(_STOPPED_BY[0]).name}" if _STOPPED_BY else ""
    print(f"qpik: interrupted{by}: {done}{of} {what} finished; the results written are partial", file=sys.stderr)
    return _exit_status()


def cmd_run(args: argparse.Namespace) -> int:
    """``qpik run``: one controller on one scene."""
    from qpik.controllers.base import params_dict
    from qpik.runs import execute, prepare_run, split_settings

    _check_outputs(args)
    run = prepare_run(args.scenario, args.controller, args.solver, split_settings(args.set))
    viewer = None
    if args.view:
        from qpik.viewer import LiveViewer

        path_task = getattr(run.controller, "path_task", None)
        reference = path_task.reference_position if path_task is not None else None
        viewer = LiveViewer(run.scenario, params=params_dict(run.controller.params), reference=reference)
        print(f"meshcat viewer at {viewer.url}", file=sys.stderr)
    callback = viewer.update if viewer else None
    traj, metrics = execute(run, steps=args.steps, progress=not args.no_progress, callback=callback)
    # the files first, standard output last: a failing stdout loses no file
    if args.json and args.json != "-":
        _write_json(metrics, args.json)
    if args.save:
        log.info("trajectory saved to %s", traj.save(args.save))
    if args.plot:
        from qpik.plots.run import plot_run

        plot_run(run.scenario, traj, args.plot)
    if args.html:
        from qpik.viewer import export_html

        export_html(run.scenario, [traj], args.html)
    if args.json == "-":
        _write_json(metrics, "-")
    else:
        _out(run_summary(metrics))
    if viewer is not None:
        viewer.wait_for_interrupt()
    return 0


def run_summary(m: dict[str, Any]) -> str:
    """The human summary of a run object (metrics a scene lacks, e.g. clearances without obstacles, as –)."""
    from qpik.runs import format_value as v

    verdict = "success" if m["success"] else f"FAILED ({m['failure_reason']})"
    cp = m["min_clearance_control_points"]
    return (
        f"{m['scenario']} / {m['controller']}: {m['completed_steps']}/{m['steps']} samples, {verdict}\n"
        f"  arc {v(m['arc_deg'], '.1f')} deg, tracking error max {v(m['tracking_error_max'], '.3e')} m "
        f"rms {v(m['tracking_error_rms'], '.3e')} m\n"
        f"  min clearance links {v(m['min_clearance_links'], '.4f', 'none (no obstacle)')}"
        + (
            f" m, control points {cp:.4f} m"
            if cp is not None
            else (" m" if m["min_clearance_links"] is not None else "")
        )
        + f", penetration samples {m['penetration_steps']}\n"
        f"  joint path {v(m['joint_path_length'], '.3f')} rad, max step {v(m['max_joint_step'], '.4f')} rad, "
        f"step time median {v(m['step_time_median_us'], '.1f')} us p95 {v(m['step_time_p95_us'], '.1f')} us, "
        f"iterations mean {v(m['iterations_mean'], '.1f')} max {m['iterations_max']}"
    )


def cmd_compare(args: argparse.Namespace) -> int:
    """``qpik compare``: several controllers on one scene."""
    from qpik.runs import controller_names, split_settings
    from qpik.studies.compare import compare, summary_table, write_report

    names = controller_names(args.controllers)
    _check_outputs(args)
    scenario, runs = compare(
        args.scenario, names, split_settings(args.set), args.solver, args.steps, progress=not args.no_progress
    )
    written = write_report(scenario, runs, args.out, html=True) if args.out else []
    if args.html:
        from qpik.viewer import export_html

        export_html(scenario, [r.trajectory for r in runs], args.html)
    if args.json and args.json != "-":
        _write_json([r.metrics for r in runs], args.json)
    # standard output last (a failing stdout loses no file); with --json - it holds the JSON only
    if args.json == "-":
        _write_json([r.metrics for r in runs], "-")
    else:
        _out(summary_table(runs), end="")
    if args.out:
        print(f"wrote {len(written)} files to {args.out}", file=sys.stderr if args.json == "-" else sys.stdout)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """``qpik view``: replay saved trajectories (meshcat, or a standalone HTML page)."""
    from qpik.viewer import LiveViewer, export_html, load_replay

    _check_outputs(args)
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
    """``qpik scenarios``: the built-in scenes."""
    from qpik.scenarios import BUILTIN

    for name, factory in BUILTIN.items():
        doc = next(iter((factory.__doc__ or "").strip().splitlines()), "")
        _out(f"{name:20s} {doc}")
    return 0


def cmd_pairs(args: argparse.Namespace) -> int:
    """``qpik pairs``: a scene's self pairs, those checked and those left out with their reasons."""
    from qpik.scenarios import load_scenario

    report = getattr(load_scenario(args.scenario).link_distances(), "self_pair_report", None)
    if report is None:
        print(f"scenario {args.scenario!r} checks no self pairs (no self-collision)")
        return 0
    if args.json:
        rows = {
            "checked": [list(n) for n in report.names],
            "left_out": [{"a": p.a, "b": p.b, "reason": p.reason} for p in report.left_out],
            "counts": report.counts(),
        }
        _write_json(rows, args.json)
    else:
        print(report.table())
    return 0


def cmd_solvers(args: argparse.Namespace) -> int:
    """``qpik solvers``: the QP backends found."""
    from qpik.solvers import solver_table

    for row in solver_table():
        _out(row)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``qpik sweep``: one controller over a parameter grid."""
    from qpik.runs import split_settings
    from qpik.studies.grid import parse_grids
    from qpik.studies.sweep import Sweep, format_table, run_sweep, write_outputs

    _check_outputs(args)
    settings = split_settings(args.set)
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
        files = write_outputs(rows, sweep, args.out, figures=not args.no_figures)
        log.info("sweep: wrote %s", ", ".join(str(f) for f in files))
    if args.json:
        _write_json(rows, args.json)
    if args.json != "-":
        _out(format_table(rows, axes))
        ok = sum(bool(r.get("success")) for r in rows)
        skipped = sum(bool(r.get("skipped")) for r in rows)
        _out(
            f"{ok}/{len(rows)} grid points succeeded"
            + (f" ({skipped} skipped as invalid)" if skipped else "")
            + (f"; results in {args.out}" if args.out else "")
        )
    cancelled = sum(bool(r.get("cancelled")) for r in rows)
    return _interrupted(len(rows) - cancelled, "grid points", len(rows)) if cancelled else 0


def cmd_campaign(args: argparse.Namespace) -> int:
    """``qpik campaign``: every controller on many random planar scenes."""
    from qpik.runs import controller_names, split_settings
    from qpik.studies.campaign import CampaignConfig, format_summary, run_campaign, write_outputs

    controllers = controller_names(args.controllers)
    _check_outputs(args)
    result = run_campaign(
        CampaignConfig(scenes=args.scenes, seed=args.seed, base=args.scenario),
        controllers,
        settings=split_settings(args.set),
        solver=args.solver,
        steps=args.steps,
        run_infeasible=args.run_infeasible,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )
    if args.out:
        files = write_outputs(result, args.out)
        log.info("campaign: wrote %s", ", ".join(str(f) for f in files))
    if args.json:
        _write_json(result.summary_dict(), args.json)
    if args.json != "-":
        _out(format_summary(result))
    return _interrupted(len(result.rows), "runs") if result.partial else 0


def _add_run_options(parser: argparse.ArgumentParser, set_help: str) -> None:
    """Options shared by `run` and `compare`."""
    parser.add_argument("--solver", help="QP backend for the QP controllers (see 'qpik solvers')")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    parser.add_argument("--steps", type=int, help="run only the first N samples")
    parser.add_argument("--json", metavar="PATH", help="write the metrics as JSON ('-' for stdout)")
    parser.add_argument("--html", metavar="FILE.html", help="write a standalone HTML animation")


def build_parser() -> argparse.ArgumentParser:
    """The ``qpik`` command's parser: run, compare, view, scenarios, solvers, pairs, sweep, campaign."""
    parser = _Parser(prog="qpik", description="Redundant-arm control around obstacles: GPM, EJM and QP controllers.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress (and Python warnings)")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    _add_run_parser(sub)
    _add_compare_parser(sub)
    _add_view_parser(sub)
    sub.add_parser("scenarios", help="list the built-in scenarios").set_defaults(func=cmd_scenarios)
    sub.add_parser("solvers", help="list the QP backends found").set_defaults(func=cmd_solvers)
    pairs = sub.add_parser("pairs", help="list a scene's self pairs: those checked, those left out and why")
    pairs.add_argument("scenario", help="built-in scenario name or a .toml file")
    pairs.add_argument("--json", metavar="FILE", help="write the listing as JSON ('-': stdout)")
    pairs.set_defaults(func=cmd_pairs)
    _add_sweep_parser(sub)
    _add_campaign_parser(sub)
    return parser


def _add_run_parser(sub: Any) -> None:
    run = sub.add_parser("run", help="run one controller on a scenario")
    run.add_argument("scenario", help="built-in scenario name (see 'qpik scenarios') or a .toml file")
    run.add_argument("--controller", "-c", help="pinv, gpm, ejm, ejm-newton, qp, hqp, mpc")
    _add_run_options(run, "set a controller parameter or scenario setting (repeatable)")
    run.add_argument("--save", metavar="TRAJ.npz", help="save the trajectory (TRAJ.npz + TRAJ.traj.json)")
    run.add_argument("--plot", metavar="FILE.png", help="draw the arm around the path and the clearance")
    run.add_argument("--view", action="store_true", help="show the run live in meshcat")
    run.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    run.set_defaults(func=cmd_run)


def _add_compare_parser(sub: Any) -> None:
    cmp = sub.add_parser("compare", help="run several controllers on one scenario and compare them")
    cmp.add_argument("scenario", nargs="?", default="paper", help="built-in scenario or .toml file (default: paper)")
    cmp.add_argument("--controllers", default="pinv,gpm,ejm,ejm-newton,qp,hqp", help="comma-separated names")
    _add_run_options(cmp, "set a parameter for every controller that has it (repeatable)")
    cmp.add_argument("--out", metavar="DIR", help="write summary.json, summary.md, figures and animation.html")
    cmp.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    cmp.set_defaults(func=cmd_compare)


def _add_view_parser(sub: Any) -> None:
    view = sub.add_parser("view", help="replay saved trajectories in meshcat (several: one arm each)")
    view.add_argument("trajectory", nargs="+", help="TRAJ.npz written by 'qpik run --save' (TRAJ.traj.json beside it)")
    view.add_argument("--html", metavar="FILE.html", help="write a standalone HTML animation instead of serving")
    view.set_defaults(func=cmd_view)


def _add_sweep_parser(sub: Any) -> None:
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
    swp.add_argument("--controller", "-c", help="pinv, gpm, ejm, ejm-newton, qp, hqp, mpc")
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


def _add_campaign_parser(sub: Any) -> None:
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
    cpg.add_argument(
        "--controllers",
        default=",".join(CAMPAIGN_CONTROLLERS),
        help="comma-separated names (default: %(default)s; the transpose EJM 'ejm' is left out: "
        "tens of seconds per scene, most of an hour for 200 scenes on two cores)",
    )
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


def _configure_logging(verbose: bool) -> None:
    """Log lines on stderr; Python warnings go into logging, shown with ``--verbose`` only."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, format="qpik: %(message)s", stream=sys.stderr
    )
    logging.captureWarnings(True)
    logging.getLogger("py.warnings").setLevel(logging.INFO if verbose else logging.CRITICAL)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    _configure_logging(args.verbose)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    _STOPPED_BY.clear()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        status = int(args.func(args))
        try:
            sys.stdout.flush()  # a failing stdout (a full disk, a closed pipe) shows here, after the files
        except OSError as err:
            raise _StdoutFailed(err) from None
        return status
    except _StdoutFailed as err:
        return _stdout_failed(err)
    except QpikError as err:
        print(f"qpik: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qpik: interrupted", file=sys.stderr)
        return _exit_status()
    except Exception as err:
        if args.debug:
            raise
        print(
            f"qpik: internal error: {type(err).__name__}: {err} (run with --debug for a traceback)",
            file=sys.stderr,
        )
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _stdout_failed(err: _StdoutFailed) -> int:
    """Standard output failed (a full disk, a closed pipe): said on stderr, exit status 1; its later writes are
    dropped, so that the interpreter's last flush at exit does not fail once more."""
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - stdout for the rest of the process
    print(f"qpik: error: cannot write to standard output ({err}); the files were written", file=sys.stderr)
    return 1


def entry_point() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry_point()
