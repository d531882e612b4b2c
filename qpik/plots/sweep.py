"""Figures of a sweep: heatmaps over the first two grid axes, curves over a single axis.

Heatmaps of success (cells annotated with the arc tracked [deg]), minimum link clearance [m], joint
path length Σ‖Δθ_k‖₁ [rad] and median time per control step [µs]; with more than two axes, one set
per combination of the other axes' values; a one-axis grid gets the same four metrics as curves.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpik.plots.style import plt, save_figure
from qpik.studies.grid import GridAxis, axis_label

#: heatmaps: (file stem, metric key, title, colour map)
HEATMAPS = (
    ("success", "success", "success (cells: arc tracked [deg])", "RdYlGn"),
    ("min_clearance", "min_clearance_links", "min link clearance [m]", "RdBu"),
    ("joint_path_length", "joint_path_length", "joint path length Σ‖Δθ‖₁ [rad]", "viridis"),
    ("step_time", "step_time_median_us", "median time per step [µs]", "magma"),
)


def metric_array(rows: Sequence[Mapping[str, Any]], shape: Sequence[int], key: str) -> np.ndarray:
    """The metric ``key`` of every row as an array of the grid's shape (NaN where missing)."""
    out = np.full(tuple(shape), np.nan)
    for row in rows:
        v = row.get(key)
        if v is None or row.get("skipped"):
            continue
        out[tuple(row["index"])] = float(v)
    return out


def _annotation(key: str, value: float, arc: float) -> str:
    if not np.isfinite(value):
        return "–"
    if key == "success":
        return f"{arc:.0f}" if np.isfinite(arc) else "–"
    if key == "step_time_median_us":
        return f"{value:.0f}"
    if key == "min_clearance_links":
        return f"{value:.2f}"
    return f"{value:.3g}"


def plot_heatmaps(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[GridAxis], out_dir: str | Path, title: str = ""
) -> list[Path]:
    """Heatmaps of success, min clearance, joint path length and step time over the first two axes.

    With more than two axes, one set of figures is drawn per combination of the other axes' values
    (their values are in the file names); a single axis gives one figure of four curves
    (``sweep_curves.png``).

    Returns:
        The PNG files written.
    """
    out_dir = Path(out_dir)
    if len(axes) == 1:
        return [plot_curves(rows, axes[0], out_dir / "sweep_curves.png", title)]
    shape = tuple(len(a) for a in axes)
    written: list[Path] = []
    for rest in itertools.product(*(range(n) for n in shape[2:])):
        suffix = "".join(f"_{a.name}={axis_label(a.values[i])}" for a, i in zip(axes[2:], rest, strict=True))
        sub_title = ", ".join(f"{a.name} = {axis_label(a.values[i])}" for a, i in zip(axes[2:], rest, strict=True))
        cut: tuple[Any, ...] = (slice(None), slice(None), *rest)
        arc = metric_array(rows, shape, "arc_deg")[cut]
        for stem, key, name, cmap in HEATMAPS:
            data = metric_array(rows, shape, key)[cut]
            heading = "\n".join(t for t in (title, sub_title, name) if t)
            path = out_dir / f"heatmap_{stem}{suffix}.png"
            written.append(plot_heatmap(data, arc, key, cmap, axes[0], axes[1], heading, path))
    return written


def plot_curves(rows: Sequence[Mapping[str, Any]], axis: GridAxis, path: Path, title: str = "") -> Path:
    """The four metrics of HEATMAPS against a single grid axis (success as the arc, coloured)."""
    shape = (len(axis),)
    fig, panels = plt.subplots(1, 4, figsize=(15, 3.4))
    x = np.arange(shape[0])
    success = metric_array(rows, shape, "success")
    for ax, (_, key, name, _cmap) in zip(panels, HEATMAPS, strict=True):
        if key == "success":  # the arc tracked, marked by success (green) or failure (red)
            key, name = "arc_deg", "arc tracked [deg] (green: success, red: failure)"
        values = metric_array(rows, shape, key)
        ax.plot(x, values, "-", color="0.6")
        ax.scatter(x, values, c=np.where(success > 0.5, "tab:green", "tab:red"), zorder=3)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_xticks(x, [axis_label(v) for v in axis.values], rotation=45)
        ax.set_xlabel(axis.name)
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def plot_heatmap(
    data: np.ndarray,
    arc: np.ndarray,
    key: str,
    cmap: str,
    y_axis: GridAxis,
    x_axis: GridAxis,
    title: str,
    path: Path,
) -> Path:
    """One heatmap of metric ``key`` over two axes, every cell annotated (success cells: the arc)."""
    fig, ax = plt.subplots(figsize=(1.1 * len(x_axis) + 2.6, 0.75 * len(y_axis) + 1.8))
    kwargs: dict[str, Any] = {"cmap": cmap, "origin": "lower", "aspect": "auto"}
    if key == "success":
        kwargs.update(vmin=0.0, vmax=1.0)
    elif key == "min_clearance_links" and np.any(np.isfinite(data)):
        span = float(np.nanmax(np.abs(data))) or 1.0
        kwargs.update(vmin=-span, vmax=span)
    image = ax.imshow(data, **kwargs)
    fig.colorbar(image, ax=ax, shrink=0.85)
    for (i, j), value in np.ndenumerate(data):
        ax.text(j, i, _annotation(key, value, arc[i, j]), ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(x_axis)), [axis_label(v) for v in x_axis.values], rotation=45)
    ax.set_yticks(range(len(y_axis)), [axis_label(v) for v in y_axis.values])
    ax.set_xlabel(x_axis.name)
    ax.set_ylabel(y_axis.name)
    ax.set_title(title, fontsize=9)
    return save_figure(fig, path)
