"""The paper's parameter study, redone and extended: one sweep per controller family on the paper scene.

    python experiments/paper_sweep.py [--out docs/figures/sweep] [--workers 2] [--only gpm,qp] [--dask-check]

Sweeps (each writes DIR/<name>/sweep.json, sweep.csv and heatmaps):

- ``gpm``: GPM's η × ρ0, 5 × 5 (the paper gives neither value);
- ``ejm-newton-eps``: the Newton EJM's imposed error ε_d, 5 values (1-D);
- ``ejm-step``: the transpose EJM's step rule (optimal, fixed, unit) × ε_d, on the first 20 samples only
  (a full run costs minutes: ≈7·10³ iterations per sample);
- ``qp``: the velocity-damper QP's ξ × d_infl, 5 × 5 (points with ξ > d_infl − d_s skipped);
- ``qp-ds``: the QP's safety distance d_s (1-D);
- ``hqp``: the strict-priority QP's ξ × d_infl, 5 × 5.

Controllers that are not installed are reported and skipped. ``--dask-check`` runs the first sweep a
second time through a ``dask.distributed.LocalCluster`` on 127.0.0.1 and prints whether every metric
except the step times is identical.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from qpik.runs import comparable, controller_available
from qpik.studies.grid import parse_grid
from qpik.studies.sweep import Sweep, format_table, run_sweep, write_outputs

ROOT = Path(__file__).resolve().parent.parent

#: name → (controller, grid specs, fixed settings, steps)
SWEEPS: dict[str, tuple[str, list[str], dict[str, str], int | None]] = {
    "gpm": ("gpm", ["eta=0.05,0.1,0.2,0.5,1", "rho0=0.8,1.0,1.5,2.0,2.5"], {}, None),
    "ejm-newton-eps": ("ejm-newton", ["eps_d=logspace:1e-6:1e-2:5"], {}, None),
    "ejm-step": ("ejm", ["step_rule=optimal,fixed,unit", "eps_d=1e-3,1e-2"], {}, 20),
    "qp": ("qp", ["xi=0.01,0.02,0.05,0.1,0.2", "d_infl=0.1,0.2,0.3,0.5,0.8"], {}, None),
    "qp-ds": ("qp", ["d_s=0.0,0.02,0.05,0.1,0.2"], {"d_infl": "0.5", "xi": "0.1"}, None),
    "hqp": ("hqp", ["xi=0.01,0.02,0.05,0.1,0.2", "d_infl=0.1,0.2,0.3,0.5,0.8"], {}, None),
}


def dask_check(sweep: Sweep, rows: list[dict], workers_threads: int = 2) -> bool:
    """Run ``sweep`` on a local Dask cluster (loopback only) and compare with ``rows``."""
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=1,
        threads_per_worker=workers_threads,
        processes=False,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address=None,
    ) as cluster:
        t0 = time.perf_counter()
        again = run_sweep(sweep, scheduler=cluster.scheduler_address, skip_invalid=True)
        wall = time.perf_counter() - t0
    same = [comparable(a) == comparable(b) for a, b in zip(rows, again, strict=True)]
    print(
        f"dask check ({cluster.scheduler_address}): {sum(same)}/{len(same)} grid points identical "
        f"(all metrics but step times), {wall:.1f} s"
    )
    return all(same)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "docs" / "figures" / "sweep"), help="output folder")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes")
    parser.add_argument("--only", help="comma-separated sweep names (default: all)")
    parser.add_argument("--dask-check", action="store_true", help="repeat the first sweep on a LocalCluster")
    args = parser.parse_args(argv)
    names = args.only.split(",") if args.only else list(SWEEPS)
    unknown = [n for n in names if n not in SWEEPS]
    if unknown:
        parser.error(f"unknown sweep(s) {unknown}; known: {', '.join(SWEEPS)}")
    checked = not args.dask_check
    status = 0
    for name in names:
        controller, grids, settings, steps = SWEEPS[name]
        if not controller_available(controller):
            print(f"== {name}: controller {controller!r} is not installed here, skipped")
            continue
        sweep = Sweep("paper", controller, tuple(parse_grid(g) for g in grids), settings=settings, steps=steps)
        t0 = time.perf_counter()
        rows = run_sweep(sweep, workers=args.workers, progress=True, skip_invalid=True)
        wall = time.perf_counter() - t0
        files = write_outputs(rows, sweep, Path(args.out) / name)
        ran = [r for r in rows if not r.get("skipped")]
        ok = sum(bool(r["success"]) for r in ran)
        print(
            f"== {name}: {controller} over {' x '.join(g.split('=')[0] for g in grids)} "
            f"({len(rows)} points, {len(rows) - len(ran)} skipped), {steps or 'all'} samples, "
            f"{args.workers} workers, {wall:.1f} s; {ok}/{len(ran)} succeeded; {len(files)} files in {files[0].parent}"
        )
        print(format_table(rows, sweep.axes))
        if not checked:
            checked = True
            if not dask_check(sweep, rows):
                status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
