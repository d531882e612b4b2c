"""Figures of a planar campaign: success rates with Wilson intervals, the random scenes, the arcs.

campaign_success.png (rate per controller with its 95% Wilson interval; the bars are clamped at the
rate, so 0/n and n/n draw even when rounding puts a bound a hair past it), campaign_scenes.png (every
scene's circle and path start, coloured by the reachability verdict) and campaign_arc.png (the arc
tracked before the first failure, per reachable scene).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpik.plots.style import plt, save_figure
from qpik.studies.campaign.reach import REASONS, arm_geometry, chain_points
from qpik.studies.campaign.result import CampaignResult
from qpik.studies.campaign.scenes import Scene, base_scenario

#: colours of the verdicts after "reachable" (green), in the order of REASONS
VERDICT_PALETTE = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive")


def plot_campaign(result: CampaignResult, out_dir: str | Path) -> list[Path]:
    """The campaign's three figures (module docstring), written into ``out_dir``."""
    out = Path(out_dir)
    s = result.summary
    title = f"{s['feasible']} reachable of {s['scenes']} random scenes (seed {result.config.seed})"
    names = [r["controller"] for r in s["controllers"]]
    arcs = [
        [
            r["arc_deg"]
            for r in result.rows
            if r.get("controller") == n and r.get("feasible") and r.get("arc_deg") is not None
        ]
        for n in names
    ]
    return [
        success_figure(s["controllers"], title, out / "campaign_success.png"),
        scenes_figure(result.scenes, result.config.base, out / "campaign_scenes.png"),
        arc_figure(names, arcs, out / "campaign_arc.png"),
    ]


def error_bars(rates: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Wilson intervals as matplotlib's (2, n) ``yerr``: distances below and above each rate, never
    negative (the bound of 0/n is 0 up to rounding, e.g. 3.5e-18), 0 where the rate is undefined."""
    below = np.where(np.isfinite(rates), np.maximum(rates - low, 0.0), 0.0)
    above = np.where(np.isfinite(rates), np.maximum(high - rates, 0.0), 0.0)
    return np.vstack([below, above])


def success_figure(rows: Sequence[dict[str, Any]], title: str, path: Path) -> Path:
    """Success rate per controller with its 95% Wilson interval and the count k/n above each bar."""
    names = [r["controller"] for r in rows]
    rates = np.array([r["success_rate"] if r["success_rate"] is not None else np.nan for r in rows], dtype=float)
    lo = np.array([r["wilson_95"][0] for r in rows], dtype=float)
    hi = np.array([r["wilson_95"][1] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 3, 3.6))
    x = np.arange(len(names))
    ax.bar(x, np.nan_to_num(rates), color="tab:blue", alpha=0.7)
    ax.errorbar(x, np.nan_to_num(rates), yerr=error_bars(rates, lo, hi), fmt="none", ecolor="k", capsize=4)
    for i, r in enumerate(rows):
        ax.text(i, min(1.02, hi[i] + 0.02), f"{r['successes']}/{r['runs']}", ha="center", fontsize=8)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("success rate (95% Wilson)")
    ax.set_title(title, fontsize=9)
    return save_figure(fig, path)


def scenes_figure(scenes: Sequence[Scene], base_name: str, path: Path) -> Path:
    """Every scene's circle (ring) and path start (dot), coloured by verdict, with the arm at θ0."""
    base = base_scenario(base_name)
    arm = arm_geometry(base)
    colours = {"": "tab:green"}
    for i, reason in enumerate(REASONS):
        colours[reason] = VERDICT_PALETTE[i % len(VERDICT_PALETTE)]
    fig, ax = plt.subplots(figsize=(6.5, 6))
    seen = set()
    for scene in scenes:
        reason = scene.reach.reason
        label = None if reason in seen else (reason or "reachable")
        seen.add(reason)
        ring = plt.Circle(scene.center, scene.radius, fill=False, color=colours[reason], lw=0.6, alpha=0.6, label=label)
        ax.add_patch(ring)
        start = np.array(scene.center) + scene.path_radius * np.array([math.cos(scene.alpha0), math.sin(scene.alpha0)])
        ax.plot(*start, ".", color=colours[reason], ms=4)
    chain = chain_points(base, base.q0)
    ax.plot(chain[:, 0], chain[:, 1], "-o", color="k", lw=1.5, ms=3, label="θ0")
    ax.plot([arm.root[0], arm.base[0]], [arm.root[1], arm.base[1]], "-", color="0.3", lw=3)
    ax.set_aspect("equal")
    if scenes:
        pts = np.array([[*s.center, s.radius + s.path_radius] for s in scenes])
        lo_xy = np.minimum((pts[:, :2] - pts[:, 2:]).min(axis=0), arm.root) - 0.3
        hi_xy = np.maximum((pts[:, :2] + pts[:, 2:]).max(axis=0), arm.base) + 0.3
        ax.set_xlim(lo_xy[0], hi_xy[0])
        ax.set_ylim(lo_xy[1], hi_xy[1])
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("random circles (rings) and path starts (dots), by verdict", fontsize=9)
    return save_figure(fig, path)


def arc_figure(names: Sequence[str], arcs: Sequence[Sequence[float]], path: Path) -> Path:
    """Box plots of the arc tracked before the first failure [deg], one per controller."""
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 3, 3.6))
    if any(arcs):
        ax.boxplot([list(d) if d else [np.nan] for d in arcs])
        ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("arc tracked before the first failure [deg]")
    ax.set_title("per reachable scene", fontsize=9)
    return save_figure(fig, path)
