"""The meshcat server: meshcat's zmq ↔ websocket bridge in a child process, bound to 127.0.0.1.

meshcat's own ``Visualizer()`` serves HTTP on all interfaces; this one listens on loopback only. The
child lives in its own session (Ctrl-C in a terminal reaches the caller, which closes it), and its
lifetime is tied to its parent however the parent ends, SIGKILL included:

- on Linux the child asks the kernel for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``
  through ctypes) and checks that the parent it was started by is still its parent;
- its stdin is a pipe from the parent, which nobody else holds: end of file (the parent closed it or
  died) ends the child;
- it also polls its parent's pid twice a second (other systems, or a parent that is a thread).
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import time
import weakref
from typing import Any

from qpik.exceptions import QpikError

#: seconds between two checks of the parent's pid in the server
PARENT_POLL = 0.5

_SERVER_SOURCE = r"""
import os, signal, sys, threading, time
parent = int(sys.argv[1])
poll = float(sys.argv[2])

def _end(*_):
    os._exit(0)

signal.signal(signal.SIGTERM, _end)
if sys.platform.startswith("linux"):
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass
if os.getppid() != parent:  # the parent died before the request took effect
    _end()

def _watch_stdin():
    while sys.stdin.buffer.read(1):
        pass
    _end()

def _watch_parent():
    while os.getppid() == parent:
        time.sleep(poll)
    _end()

threading.Thread(target=_watch_stdin, daemon=True).start()
threading.Thread(target=_watch_parent, daemon=True).start()

import tornado.web
from meshcat.servers import zmqserver as zs

class LoopbackApplication(tornado.web.Application):
    def listen(self, port, address=None, **kwargs):
        return super().listen(port, address="127.0.0.1", **kwargs)

class LoopbackBridge(zs.ZMQWebSocketBridge):
    def make_app(self):
        return LoopbackApplication([
            (r"/static/(.*)", zs.StaticFileHandlerNoCache,
             {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}),
            (r"/", zs.WebSocketHandler, {"bridge": self}),
        ])

bridge = LoopbackBridge(host="127.0.0.1")
# handshake with the parent process, which reads these two lines from this child's stdout
sys.stdout.write("zmq_url=" + bridge.zmq_url + "\nweb_url=" + bridge.web_url + "\n")
sys.stdout.flush()
devnull = open(os.devnull, "w")
sys.stdout = sys.stderr = devnull
bridge.run()
"""


class MeshcatServer:
    """The meshcat server process (module docstring); ``close`` stops it, and so does the parent's end.

    Args:
        timeout: seconds to wait for the server to print its addresses.

    Raises:
        QpikError: the server exited or did not start in time.
    """

    def __init__(self, timeout: float = 20.0):
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _SERVER_SOURCE, str(os.getpid()), str(PARENT_POLL)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            text=True,
        )
        self._finalizer = weakref.finalize(self, _stop_process, self.proc)
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        stdout = self.proc.stdout
        while stdout is not None and len(urls) < 2:
            line = stdout.readline()
            if not line:
                self.close()
                raise QpikError("the meshcat server exited before it printed its address")
            key, sep, value = line.strip().partition("=")
            if sep and key in ("zmq_url", "web_url"):
                urls[key] = value
            if time.monotonic() > deadline:
                self.close()
                raise QpikError(f"the meshcat server did not start within {timeout:.0f} s")
        self.zmq_url = urls["zmq_url"]
        self.web_url = urls["web_url"]

    @property
    def pid(self) -> int:
        """Process id of the server."""
        return self.proc.pid

    def alive(self) -> bool:
        """True while the server process runs."""
        return self.proc.poll() is None

    def close(self) -> None:
        """Stop the server (its stdin closed and SIGTERM, then SIGKILL after 5 s); idempotent."""
        self._finalizer()


def _stop_process(proc: subprocess.Popen[str]) -> None:
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def connect(server: MeshcatServer) -> Any:
    """A ``meshcat.Visualizer`` talking to ``server`` (meshcat prints the URL on stdout: kept quiet)."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer(zmq_url=server.zmq_url)


def disconnect(vis: Any) -> None:
    """Close a visualizer's socket without waiting for unsent messages."""
    with contextlib.suppress(Exception):
        vis.window.zmq_socket.close(linger=0)
