"""The live viewer: a meshcat session on 127.0.0.1 that the simulation's callback draws, step by step."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory
from qpik.state import KinematicState
from qpik.viewer.export import animation
from qpik.viewer.scene import ArmDrawing, Scene, arm_points, check_trajectories, line, show_initial
from qpik.viewer.server import MeshcatServer, connect, disconnect

log = logging.getLogger(__name__)


class LiveViewer:
    """A live meshcat session on 127.0.0.1: the simulation's callback draws every step.

    Args:
        scenario: the scene to show (arm at q0, obstacles, path).
        params: the controller's parameters (for the influence radius: ``d_infl`` or ``rho0``).
        pace: playback speed of ``update`` relative to real time (sample time dt); 0 draws as fast as
            the simulation runs.
        trace_every: re-send the end-effector trace every this many samples.
        reference: the moving reference point [m] of sample k (default: the path's point k; a controller
            that follows the path gives its own, ``controller.path_task.reference_position``).

    Raises:
        QpikError: the meshcat server did not start.
    """

    def __init__(
        self,
        scenario: Scenario,
        params: Mapping[str, Any] | None = None,
        pace: float = 1.0,
        trace_every: int = 5,
        reference: Callable[[], np.ndarray] | None = None,
    ):
        if not (math.isfinite(pace) and pace >= 0):
            raise InputError(f"pace must be a non-negative speed factor, got {pace!r}")
        self.scenario = scenario
        self.pace = float(pace)
        self.trace_every = max(1, int(trace_every))
        self.reference = reference
        self._server = MeshcatServer()
        self._vis = connect(self._server)
        self._closed = False
        try:
            self._scene = Scene(self._vis, scenario, [("robot", params)])
            self._trace: list[np.ndarray] = []
            self._visible: dict[str, bool] = {}
            self._last = 0.0
            state = KinematicState(scenario.robot, scenario.q0)
            self._draw(state, scenario.obstacles)
            self._trace.append(self._arm.ee_position(state))
        except BaseException:
            self.close()
            raise
        log.info("meshcat viewer at %s (server pid %d)", self.url, self._server.pid)

    @property
    def url(self) -> str:
        """The page to open (loopback)."""
        return self._server.web_url

    @property
    def server_pid(self) -> int:
        """Process id of the meshcat server."""
        return self._server.pid

    @property
    def _arm(self) -> ArmDrawing:
        return self._scene.arms[0]

    def _draw(self, state: KinematicState, obstacles: tuple) -> None:
        vis = self._vis
        for node, T, visible in self._arm.poses(state, obstacles):
            if T is not None:
                vis[node].set_transform(T)
            if visible is not None and self._visible.get(node) is not visible:
                vis[node].set_property("visible", visible)
                self._visible[node] = visible
        if obstacles is not self.scenario.obstacles:
            for node, T in self._scene.obstacle_poses(obstacles):
                vis[node].set_transform(T)

    def update(self, state: KinematicState, k: int, obstacles: tuple) -> None:
        """Draw sample ``k``: the arm at ``state``, the (moved) obstacles, the distances and the trace.

        Meant as ``simulate(..., callback=viewer.update)``; with ``pace`` > 0 it waits so that
        samples are drawn dt / pace seconds apart.
        """
        if self._closed:
            return
        if self.pace > 0:
            wait = self._last + self.scenario.dt / self.pace - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._draw(state, tuple(obstacles))
        point = np.eye(4)
        point[:3, 3] = self.reference() if self.reference else self.scenario.path.reference(k).position
        self._vis[self._arm.reference_node].set_transform(point)
        self._trace.append(self._arm.ee_position(state))
        if k % self.trace_every == 0 or k >= self.scenario.samples:
            self._vis[self._arm.trace_node].set_object(line(np.array(self._trace), self._arm.trace_rgb))
        self._last = time.monotonic()

    def play(self, trajectories: Sequence[Trajectory], fps: float = 30.0, max_frames: int = 1500) -> None:
        """Replace the live arm by the recorded ``trajectories`` (one arm each) playing as an animation."""
        trajectories = check_trajectories(self.scenario, trajectories)
        self._vis["arms"].delete()
        self._scene.arms.clear()
        scene = Scene(
            self._vis,
            self.scenario,
            [(t.controller or f"run{i}", t.params) for i, t in enumerate(trajectories)],
            [arm_points(self.scenario.robot, t.q) for t in trajectories],
        )
        self._scene = scene
        show_initial(scene, trajectories)
        self._vis.set_animation(animation(scene, trajectories, fps, max_frames), play=True, repetitions=1)

    def wait_for_interrupt(self, timeout: float | None = None) -> None:
        """Serve the page until Ctrl-C (or ``timeout`` seconds), then close the server."""
        log.info("serving %s until Ctrl-C", self.url)
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while self._server.alive() and (deadline is None or time.monotonic() < deadline):
                time.sleep(0.2)
            if not self._server.alive():
                log.warning("the meshcat server stopped")
        except KeyboardInterrupt:
            log.info("interrupted: closing the viewer")
        finally:
            self.close()

    def close(self) -> None:
        """Disconnect and stop the server (idempotent)."""
        self._closed = True
        disconnect(self._vis)
        self._server.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
