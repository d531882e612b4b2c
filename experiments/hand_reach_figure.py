"""Why far tracking within 2 mm is out of reach on most Panda campaign problems: a figure.

Run:  python experiments/hand_reach_figure.py [--problem 9] [--problems 200] [--out docs/figures/hand_reach.png]

"Far" samples are those whose path point (the hand frame's target) is farther than d_infl from the sphere.
The hand's body reaches beyond that point (the fingers end 0.1 m below the frame), so the body, placed exactly
on the path with the orientation held (:func:`qpik.studies.campaign.panda.hand_on_path_clearance`), may still
be within d_s of the sphere there. Top: along one problem's path, the frame point's distance and the body's.
Bottom: for every problem of the campaign (seed 7), the body's smallest clearance over the far samples,
sorted; below d_s − 2 mm no controller that holds the orientation and keeps d_s tracks within 2 mm.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from qpik.plots.style import plt, save_figure
from qpik.studies.campaign.panda import SETTINGS, draw, hand_on_path_clearance, problem_scenario


def along_path(index: int) -> tuple[np.ndarray, np.ndarray]:
    """(the path point's distance to the sphere, the hand's body's on the path) per sample [m]."""
    problem = draw(7, index)
    scene = problem_scenario(problem)
    body = hand_on_path_clearance(problem)
    points = np.array([scene.path.at(float(k))[0] for k in range(len(body))])
    return scene.obstacles[0].segment_distance(points, points).d, body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", type=int, default=9)
    parser.add_argument("--problems", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/hand_reach.png"))
    args = parser.parse_args()
    d_s, d_infl = SETTINGS["d_s"], SETTINGS["d_infl"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 7.0))

    point, body = along_path(args.problem)
    far = point > d_infl
    k = np.arange(len(body))
    top.plot(k, point * 1e3, label="the hand frame's path point")
    top.plot(k, body * 1e3, label="the hand's body on the path (orientation held)")
    top.fill_between(k, -100, 250, where=far & (body < d_s - 2e-3), color="C3", alpha=0.15, step="mid",
                     label="far, yet the body is within d_s − 2 mm")  # fmt: skip
    top.axhline(d_infl * 1e3, color="k", lw=0.8, ls="--", label="d_infl")
    top.axhline(d_s * 1e3, color="k", lw=0.8, ls=":", label="d_s")
    top.set_ylim(-60, 220)
    top.set_xlabel("path sample k")
    top.set_ylabel("distance to the sphere [mm]")
    blocked = int((far & (body < d_s - 2e-3)).sum())
    top.set_title(f"problem {args.problem}: {blocked} of {int(far.sum())} far samples out of reach")

    lowest = []
    for i in range(args.problems):
        point, body = along_path(i)
        far = point > d_infl
        lowest.append(body[far].min() if far.any() else np.inf)
    lowest = np.sort(np.array(lowest))
    out = int((lowest < d_s - 2e-3).sum())
    bottom.plot(np.arange(1, len(lowest) + 1), np.clip(lowest, -0.1, 0.2) * 1e3, ".", ms=3)
    bottom.axhline((d_s - 2e-3) * 1e3, color="C3", lw=0.8, label="d_s − 2 mm")
    bottom.axvline(out + 0.5, color="C3", lw=0.6, ls=":")
    bottom.set_xlabel("problems, sorted")
    bottom.set_ylabel("the body's least clearance\nover the far samples [mm]")
    bottom.set_title(f"{out} of {len(lowest)} problems: far tracking within 2 mm out of reach")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    print(f"{out} of {len(lowest)} problems out of reach; wrote {save_figure(fig, args.out)}")


if __name__ == "__main__":
    main()
