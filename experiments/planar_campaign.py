"""The randomised campaign on the planar arm (docs/experiments_sweep.md).

    python experiments/planar_campaign.py [--scenes 200] [--seed 2026] [--workers 2]
                                          [--controllers pinv,gpm,ejm-newton,qp,hqp] [--out docs/figures/campaign]

Draws the scenes (random circle centre, radius, α0 and self-motion of q0; fixed seed), classifies
them with the geometric reachability test, runs every controller on the reachable ones, and prints
the success rate per controller with its 95% Wilson interval and the medians of the metrics. The
transpose-Jacobian EJM is left out by default: at ≈7·10³ iterations per sample one run of the paper's
360 samples takes minutes, so 200 scenes would take hours on two cores (add it with --controllers).
Controllers that are not installed are reported and skipped.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from qpik.runs import controller_available
from qpik.studies.campaign import CampaignConfig, format_summary, run_campaign, write_outputs

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = "pinv,gpm,ejm-newton,qp,hqp"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controllers", default=DEFAULT)
    parser.add_argument("--run-infeasible", action="store_true", help="also run the ruled-out scenes (a check)")
    parser.add_argument("--out", default=str(ROOT / "docs" / "figures" / "campaign"))
    args = parser.parse_args(argv)
    names = []
    for name in args.controllers.split(","):
        if controller_available(name):
            names.append(name)
        else:
            print(f"controller {name!r} is not installed here, skipped")
    config = CampaignConfig(scenes=args.scenes, seed=args.seed)
    t0 = time.perf_counter()
    result = run_campaign(config, names, workers=args.workers, progress=True, run_infeasible=args.run_infeasible)
    wall = time.perf_counter() - t0
    files = write_outputs(result, args.out)
    print(format_summary(result))
    print(f"\n{len(result.rows)} runs on {args.workers} workers in {wall:.0f} s; {len(files)} files in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
