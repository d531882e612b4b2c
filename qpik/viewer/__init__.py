"""Meshcat viewer: live sessions, replays and standalone HTML animations of any URDF arm.

- :mod:`~qpik.viewer.server`: the meshcat server, a child process on 127.0.0.1 that ends with its parent;
- :mod:`~qpik.viewer.shapes` and :mod:`~qpik.viewer.scene`: what is drawn (arms, obstacles, the
  path, traces, closest points, ghosts);
- :mod:`~qpik.viewer.export`: the animation of recorded runs and the standalone HTML page;
- :mod:`~qpik.viewer.live`: :class:`LiveViewer`, the simulation's callback;
- :mod:`~qpik.viewer.replay`: :func:`load_replay`, the trajectories of ``qpik view`` and their scene.

meshcat is imported only when a viewer is asked for: nothing below the viewer imports it.
"""

from __future__ import annotations

from qpik.viewer.export import export_html
from qpik.viewer.live import LiveViewer
from qpik.viewer.replay import load_replay
from qpik.viewer.shapes import OBSTACLE_RGB, influence_radius

__all__ = ["OBSTACLE_RGB", "LiveViewer", "export_html", "influence_radius", "load_replay"]
