"""GPM's η × ρ0 on a tuning set of Panda campaign problems, and its best setting.

Run:  python experiments/panda_gpm_study.py --first 200 --problems 20 --seed 7 --workers 2 [--out DIR]
      [--etas 1e-7,...] [--rho0s 0.05,...]

The problems are the Panda campaign's (:mod:`qpik.studies.campaign.panda`, experiments/panda_campaign.py), drawn
with the same seed but with indices ``first .. first + problems − 1``: the campaign reports problems 0..199, so the
default tuning set (200..219) is never among the reported ones. Every run gets the campaign's settings (d_s =
0.02 m: GPM's safety filter on) with the grid's η and ρ0 over them. A setting is ranked by its successes, then its
safe runs (every body ≥ d_s − 1 mm from the sphere), then its runs within 2 mm of the reference far from the
sphere, then (lower first) the median of the runs' largest tracking errors. The best setting is printed as the
``--set`` to give the campaign (its defaults: ``qpik.scenarios.arms.PAPER_METHODS_3D``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from panda_campaign import failed, run_one

from qpik.studies.campaign.panda import draw
from qpik.studies.campaign.statistics import median
from qpik.studies.parallel import run_tasks

ETAS = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
RHO0S = (0.05, 0.1, 0.2, 0.3)


def score(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A setting's counts and medians over its runs (the ranking key last)."""
    far = [r for r in rows if r.get("far_tracking_error_max") is not None]
    out = {
        "runs": len(rows),
        "errors": sum(1 for r in rows if "error" in r),
        "successes": sum(1 for r in rows if r.get("success")),
        "safe": sum(1 for r in rows if r.get("safe")),
        "penetrating": sum(1 for r in rows if (r.get("penetration_steps") or 0) > 0),
        "far_within_2mm": sum(1 for r in far if r["far_tracking_error_max"] <= 2e-3),
        "median_error_max": median(r.get("tracking_error_max") for r in rows),
        "median_min_clearance": median(r.get("min_clearance_obstacle") for r in rows),
        "limited_share": float(
            np.mean([r.get("statuses", {}).get("limited", 0) / max(r.get("steps") or 1, 1) for r in rows])
        ),
    }
    out["key"] = (out["successes"], out["safe"], out["far_within_2mm"], -(out["median_error_max"] or np.inf))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--first", type=int, default=200, help="first problem index (the campaign reports 0..199)")
    parser.add_argument("--problems", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--etas", default=",".join(f"{e:g}" for e in ETAS), help="η values, comma-separated")
    parser.add_argument("--rho0s", default=",".join(f"{r:g}" for r in RHO0S), help="ρ0 values [m], comma-separated")
    parser.add_argument("--out", type=Path, help="write study.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    problems = [draw(args.seed, i) for i in range(args.first, args.first + args.problems)]
    grid = list(itertools.product(*([float(v) for v in text.split(",")] for text in (args.etas, args.rho0s))))
    tasks = [(p, "gpm", "trajectory", "pose", {"eta": eta, "rho0": rho0}) for eta, rho0 in grid for p in problems]
    batch = run_tasks(run_one, tasks, failure=failed, workers=args.workers, progress=True, label="gpm η × ρ0")
    rows = [r for r in batch.results if r is not None]
    results = []
    for eta, rho0 in grid:
        mine = [r for r in rows if r.get("params", {}).get("eta") == eta and r.get("params", {}).get("rho0") == rho0]
        results.append({"eta": eta, "rho0": rho0, **score(mine)})
    best = max(results, key=lambda r: r["key"])
    print(
        f"GPM η × ρ0 on problems {args.first}..{args.first + args.problems - 1} (seed {args.seed}), "
        f"{len(tasks)} runs, {args.workers} workers: {time.perf_counter() - t0:.0f} s"
    )
    print("| η | ρ0 [m] | success | safe | penetrating | far ≤ 2 mm | median max error [mm] "
          "| median min clearance [mm] | share of limited steps |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        n = r["runs"]
        print(
            f"| {r['eta']:g} | {r['rho0']:g} | {r['successes']}/{n} | {r['safe']}/{n} | {r['penetrating']}/{n} "
            f"| {r['far_within_2mm']}/{n} | {1e3 * (r['median_error_max'] or np.nan):.1f} "
            f"| {1e3 * (r['median_min_clearance'] or np.nan):.1f} | {r['limited_share']:.2f} |"
        )
    print(f"best: --set eta={best['eta']:g} --set rho0={best['rho0']:g}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        for r in results:
            r["key"] = list(r["key"])
        (args.out / "study.json").write_text(json.dumps({"results": results, "runs": rows}, indent=1, default=str))


if __name__ == "__main__":
    main()
