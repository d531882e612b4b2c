"""Matplotlib figures of runs, comparisons, sweeps and campaigns (imported only when a figure is asked for).

- :mod:`qpik.plots.run`: one run (the arm around the path, the clearance against α);
- :mod:`qpik.plots.compare`: several controllers on one scene;
- :mod:`qpik.plots.sweep`: heatmaps and curves over a parameter grid;
- :mod:`qpik.plots.campaign`: success rates with Wilson intervals, the random scenes, arcs.
"""

from __future__ import annotations

from qpik.plots.compare import comparison_figures
from qpik.plots.run import arm_polylines, draw_clearance, draw_obstacles, draw_scene, plot_run

__all__ = ["arm_polylines", "comparison_figures", "draw_clearance", "draw_obstacles", "draw_scene", "plot_run"]
