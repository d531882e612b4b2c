"""The meshcat viewer: HTML export rendered by headless Chromium, a live session over loopback, replays.

Everything here is real: the meshcat server (a subprocess bound to 127.0.0.1), its websocket
messages, Debian's chromium with SwiftShader WebGL, Pillow for the screenshots.
"""

from __future__ import annotations

import asyncio
import base64
import colorsys
import dataclasses
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from qpik.cli import main
from qpik.geometry import Obstacle, PrimitiveDistance, Sphere
from qpik.presets import make_controller
from qpik.simulation import Trajectory, simulate

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary on PATH to render the page with")

#: the arm's link colour in urdf/planar4.urdf (link_orange) and the viewer's obstacle colour
ARM_RGB = (0.95, 0.55, 0.10)


def _hue(rgb) -> float:
    return colorsys.rgb_to_hsv(*rgb)[0] * 360.0


def count_hue(png: Path, rgb, tolerance_deg: float = 8.0, min_saturation: float = 0.55) -> int:
    """Pixels whose hue is within ``tolerance_deg`` of ``rgb``'s and that are saturated and not dark.

    Lighting scales a material's colour (shading), which keeps its hue: the hue is what identifies it.
    """
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=float) / 255.0
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mx, mn = img.max(axis=2), img.min(axis=2)
    delta = np.where(mx - mn > 1e-9, mx - mn, 1.0)
    hue = (
        np.select(
            [mx == r, mx == g],
            [((g - b) / delta) % 6.0, (b - r) / delta + 2.0],
            (r - g) / delta + 4.0,
        )
        * 60.0
    )
    sat = np.where(mx > 0, (mx - mn) / np.where(mx > 0, mx, 1.0), 0.0)
    diff = np.abs((hue - _hue(rgb) + 180.0) % 360.0 - 180.0)
    return int(np.count_nonzero((diff < tolerance_deg) & (sat > min_saturation) & (mx > 0.25)))


def screenshot(url: str, png: Path, budget_ms: int = 2500, attempts: int = 5) -> Path:
    """Headless Chromium screenshot of ``url`` (SwiftShader WebGL, no network, fresh profile).

    Headless Chromium now and then hangs (about one start in ten here, writing nothing; on a busy machine with
    ``--virtual-time-budget`` several in a row): each attempt gets 15 s and a fresh profile, its process group
    is killed on time-out, and a screenshot written before the hang counts. The first attempt runs the page on
    virtual time; the retries on real time (``--timeout``, the budget plus 2 s to render), which does not hang.
    """
    errors = []
    for attempt in range(attempts):
        profile = png.parent / f"profile-{png.stem}-{attempt}"
        cmd = [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            f"--virtual-time-budget={budget_ms}" if attempt == 0 else f"--timeout={budget_ms + 2000}",
            f"--screenshot={png}",
            "--window-size=900,700",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            url,
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            errors.append(f"attempt {attempt + 1} timed out")
        else:
            errors.append(f"attempt {attempt + 1} exit {proc.returncode}: {err.decode(errors='replace')[-300:]}")
        if png.is_file() and png.stat().st_size > 0:
            return png
    raise AssertionError("chromium wrote no screenshot: " + "; ".join(errors))


def html_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page (base64 msgpack blobs)."""
    import umsgpack

    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _pinv_run(paper, steps: int) -> Trajectory:
    return simulate(make_controller("pinv", paper), paper, steps=steps)


def _listening_addresses(port: int) -> set[str]:
    """Local addresses of the sockets listening on ``port`` (from /proc/net/tcp and tcp6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, hex_port = fields[1].split(":")
            if fields[3] == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


LOOPBACK = {"0100007F", "00000000000000000000000001000000"}  # 127.0.0.1, ::1 as /proc/net writes them


# ----------------------------------------------------------------------------- core stays meshcat-free
def test_core_runs_without_importing_meshcat(tmp_path):
    argv = ["run", "paper", "--controller", "pinv", "--steps", "5"]
    argv += ["--json", str(tmp_path / "m.json"), "--save", str(tmp_path / "t.npz")]
    code = (
        "import sys, qpik, qpik.cli\n"
        f"rc = qpik.cli.main({argv!r})\n"
        "bad = sorted(m for m in sys.modules\n"
        "             if m.split('.')[0] in ('meshcat', 'tornado', 'zmq', 'umsgpack') or m == 'qpik.viewer')\n"
        "print(rc, bad)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "0 []"


# ----------------------------------------------------------------------------- HTML export
@needs_chromium
def test_html_export_of_the_paper_scene_renders_arm_and_obstacle(tmp_path):
    """The exported page, opened from disk by headless Chromium, shows the arm's and the obstacle's colours."""
    from qpik.viewer import OBSTACLE_RGB

    html = tmp_path / "paper.html"
    assert main(["run", "paper", "--controller", "pinv", "--steps", "40", "--html", str(html)]) == 0
    text = html.read_text()
    assert 0.8e6 < len(text) < 5e6
    assert "http://" not in text.split("<script>")[0]  # nothing to fetch: the viewer is inlined
    png = screenshot(html.as_uri(), tmp_path / "paper.png")
    arm = count_hue(png, ARM_RGB)
    obstacle = count_hue(png, OBSTACLE_RGB)
    # the arm's four links are bars about 2 m x 0.12 m, the obstacle a disc of radius 1 m, in a
    # 900 x 700 view of about 12 m: some 3,000 and 30,000 pixels; meshcat's empty scene has neither hue
    assert arm > 1500, f"arm colour: {arm} pixels"
    assert obstacle > 10000, f"obstacle colour: {obstacle} pixels"

    # negative control of the counts: the same page with the scene's commands removed
    start = text.index("var viewer = new MeshCat.Viewer")
    end = text.index("</script>", start)
    empty = tmp_path / "empty.html"
    empty.write_text(
        text[:start] + 'var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));\n' + text[end:]
    )
    png = screenshot(empty.as_uri(), tmp_path / "empty.png", budget_ms=1500)
    assert count_hue(png, ARM_RGB) < 200
    assert count_hue(png, OBSTACLE_RGB) < 200


def test_export_of_several_runs_animates_one_arm_each(paper, tmp_path):
    from qpik.viewer import export_html

    first = _pinv_run(paper, 30)
    # the same motion labelled as a second controller with an influence radius of 0.9 m: its
    # closest-point segments turn active (the arm comes within 0.73 m of the circle)
    second = dataclasses.replace(_pinv_run(paper, 20), controller="qp", params={"d_infl": 0.9})
    out = export_html(paper, [first, second], tmp_path / "both.html", fps=20)
    cmds = html_commands(out.read_text())
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for arm in ("pinv", "qp"):
        assert f"/meshcat/arms/{arm}/visuals/link1_0" in objects
        assert f"/meshcat/arms/{arm}/control_points/J3/marker" in objects
    assert "/meshcat/arms/qp/control_points/J3/influence" in objects  # d_infl known
    assert "/meshcat/arms/pinv/control_points/J3/influence" not in objects  # pinv has none
    assert "/meshcat/scene/obstacles/circle0/shape" in objects and "/meshcat/scene/path" in objects
    ghost = next(c for c in cmds if c["type"] == "set_object" and c["path"] == "/meshcat/arms/qp/visuals/link1_0")
    assert ghost["object"]["materials"][0]["opacity"] < 1.0  # the second arm is a translucent ghost

    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    link = clips["/meshcat/arms/pinv/visuals/link2_0"]
    assert link["fps"] == 20
    positions = next(t for t in link["tracks"] if t["name"] == ".position")["keys"]
    assert len(positions) == 31  # samples 0..30, the shorter run held at its end
    assert not np.allclose(positions[0]["value"], positions[-1]["value"])
    held = next(t for t in clips["/meshcat/arms/qp/visuals/link2_0"]["tracks"] if t["name"] == ".position")["keys"]
    assert held[20]["value"] == held[30]["value"]

    def visible(path):
        track = next(t for t in clips[path]["tracks"] if t["name"] == ".visible")
        return [k["value"] for k in track["keys"]]

    # link4 starts 0.73 m from the circle and leaves d_infl = 0.9 m after ~16 samples: shown, then hidden
    assert visible("/meshcat/arms/qp/distances/link4_circle0/active") == [True, False, False]
    # without a radius a segment is never active: no track, hidden in the static scene
    assert "/meshcat/arms/pinv/distances/link4_circle0/active" not in clips
    hidden = [
        c["value"]
        for c in cmds
        if c["path"] == "/meshcat/arms/pinv/distances/link4_circle0/active" and c["type"] == "set_property"
    ]
    assert hidden == [False]
    assert "/meshcat/arms/pinv/visuals/link0_0" not in clips  # the fixed pedestal needs no track
    trace = visible("/meshcat/arms/pinv/trace/000")
    assert trace[0] is False and trace[-1] is True  # the trace grows with the motion


@dataclass(frozen=True)
class Torus(Obstacle):
    """An obstacle type the viewer does not know (a point-like stand-in for its distance)."""

    center: np.ndarray = dataclasses.field(default_factory=lambda: np.array([5.0, 5.0, 0.0]))

    def segment_distance(self, a, b):
        p = np.asarray(a, dtype=float)
        diff = p - self.center
        d = np.linalg.norm(diff, axis=1)
        return PrimitiveDistance(d=d, p_robot=p, p_obstacle=np.tile(self.center, (len(p), 1)), normal=diff / d[:, None])

    def moved(self, displacement):
        return Torus(self.name, self.center + np.asarray(displacement))


def test_unknown_obstacle_types_are_skipped_with_a_warning(paper, tmp_path, caplog):
    from qpik.viewer import export_html

    scene = dataclasses.replace(paper, obstacles=(*paper.obstacles, Torus("odd"), Sphere("ball", [0.0, 6.0, 0.0], 0.4)))
    traj = simulate(make_controller("pinv", scene), scene, steps=3)
    with caplog.at_level(logging.WARNING, logger="qpik.viewer"):
        out = export_html(scene, [traj], tmp_path / "odd.html")
    assert any("odd" in r.getMessage() and "Torus" in r.getMessage() for r in caplog.records)
    objects = {c["path"] for c in html_commands(out.read_text()) if c["type"] == "set_object"}
    assert "/meshcat/scene/obstacles/ball/shape" in objects
    assert not any("obstacles/odd" in p for p in objects)


def test_export_rejects_a_trajectory_of_another_robot(paper, tmp_path):
    from qpik.exceptions import InputError
    from qpik.viewer import export_html

    traj = _pinv_run(paper, 2)
    wrong = dataclasses.replace(traj, q=np.zeros((3, 7)))
    with pytest.raises(InputError, match=r"\(samples, 4\)"):
        export_html(paper, [wrong], tmp_path / "x.html")
    with pytest.raises(InputError, match="no trajectory"):
        export_html(paper, [], tmp_path / "x.html")


# ----------------------------------------------------------------------------- live session
class WebSocketListener(threading.Thread):
    """A websocket client of the meshcat server, keeping every (decoded) message it receives."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url = url
        self.messages: list[dict] = []
        self.connected = threading.Event()
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self):
        try:
            asyncio.run(self._listen())
        except BaseException as err:  # reported by the test
            self.error = err
            self.connected.set()

    async def _listen(self):
        import tornado.websocket
        import umsgpack

        conn = await tornado.websocket.websocket_connect(self.url)
        self.connected.set()
        while not self.stop.is_set():
            try:
                msg = await asyncio.wait_for(conn.read_message(), 0.2)
            except asyncio.TimeoutError:
                continue
            if msg is None:
                break
            self.messages.append(umsgpack.unpackb(msg))
        conn.close()


def _fetch(url: str) -> str:
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback, never a proxy
    with opener.open(url, timeout=10) as response:
        return response.read().decode()


def _wait_for(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def test_live_session_streams_the_run_over_loopback(paper):
    from qpik.viewer import LiveViewer

    viewer = LiveViewer(paper, params={"d_infl": 0.9}, pace=0)
    try:
        match = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/static/", viewer.url)
        assert match, viewer.url
        port = int(match.group(1))
        addresses = _listening_addresses(port)
        assert addresses and addresses <= LOOPBACK, addresses  # bound to loopback only
        page = _fetch(viewer.url)
        assert "main.min.js" in page and "MeshCat" in page

        listener = WebSocketListener(f"ws://127.0.0.1:{port}/")
        listener.start()
        assert listener.connected.wait(10) and listener.error is None, listener.error
        # on connection the server sends the scene as it stands: the arm at q0
        assert _wait_for(lambda: any(m.get("path") == "/meshcat/arms/robot/visuals/link1_0" for m in listener.messages))
        before = len(listener.messages)

        steps = 25
        simulate(make_controller("pinv", paper), paper, steps=steps, callback=viewer.update)
        node = "/meshcat/arms/robot/visuals/link3_0"

        def moves():
            return [
                m["matrix"] for m in listener.messages[before:] if m["type"] == "set_transform" and m["path"] == node
            ]

        assert _wait_for(lambda: len(moves()) >= steps), len(moves())
        first, last = np.array(moves()[0]), np.array(moves()[-1])
        assert np.linalg.norm(first - last) > 0.1  # the link moved during the run

        def traces():
            trace = "/meshcat/arms/robot/trace"
            return [m for m in listener.messages[before:] if m["type"] == "set_object" and m["path"] == trace]

        assert _wait_for(lambda: len(traces()) >= steps // 5), len(traces())  # re-sent every 5 samples

        def references():
            ref = "/meshcat/arms/robot/reference"
            return [
                m["matrix"] for m in listener.messages[before:] if m["type"] == "set_transform" and m["path"] == ref
            ]

        assert _wait_for(lambda: len(references()) >= steps), len(references())  # the reference point, each sample
        last_ref = np.array(references()[-1]).reshape(4, 4).T  # meshcat's column-major matrix
        np.testing.assert_allclose(last_ref[:3, 3], paper.path.reference(steps).position, atol=1e-6)
        # link4 starts 0.73 m from the circle (active, d < d_infl = 0.9 m) and leaves it after ~16 samples
        pair = "/meshcat/arms/robot/distances/link4_circle0/active"
        shown = [m["value"] for m in listener.messages if m["type"] == "set_property" and m["path"] == pair]
        assert shown[0] is True and shown[-1] is False, shown

        trajectory = simulate(make_controller("pinv", paper), paper, steps=10)
        viewer.play([trajectory])
        assert _wait_for(lambda: any(m["type"] == "set_animation" for m in listener.messages[before:]))
        listener.stop.set()
        listener.join(5)
    finally:
        viewer.close()
    assert _wait_for(lambda: not _listening_addresses(port), 5)


@needs_chromium
def test_live_page_in_chromium_shows_the_streamed_arm(paper, tmp_path):
    from qpik.viewer import LiveViewer

    with LiveViewer(paper, pace=0) as viewer:
        simulate(make_controller("pinv", paper), paper, steps=15, callback=viewer.update)
        png = screenshot(viewer.url, tmp_path / "live.png", budget_ms=2500)
    assert count_hue(png, ARM_RGB) > 1500


def test_cli_view_serves_until_ctrl_c(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-c", "import sys; from qpik.cli import main; sys.exit(main(sys.argv[1:]))"]
    cmd += ["run", "paper", "--controller", "pinv", "--steps", "10", "--view"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stderr.readline()
        match = re.search(r"http://127\.0\.0\.1:(\d+)/static/", line)
        assert match, line
        port = int(match.group(1))
        assert "samples" in proc.stdout.readline()  # the run is over, the page still served
        assert "MeshCat" in _fetch(match.group(0))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert _wait_for(lambda: not _listening_addresses(port), 5)
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
        pass


# ----------------------------------------------------------------------------- replays
def test_view_subcommand_replays_a_saved_run_as_html(tmp_path):
    npz = tmp_path / "run.npz"
    assert main(["run", "paper", "--controller", "pinv", "--steps", "12", "--save", str(npz)]) == 0
    html = tmp_path / "replay.html"
    assert main(["view", str(npz), "--html", str(html)]) == 0
    cmds = html_commands(html.read_text())
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clip = next(a["clip"] for a in anim["animations"] if a["path"] == "/meshcat/arms/pinv/visuals/link1_0")
    assert len(clip["tracks"][0]["keys"]) == 13


def test_view_subcommand_rejects_missing_files(tmp_path, capsys):
    assert main(["view", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the server ends with its parent
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_meshcat_server_ends_with_qpik(sig):
    """Issue 14 case 15: however qpik ends, its meshcat server's port closes within a few seconds."""
    cmd = [sys.executable, "-m", "qpik.cli", "run", "paper", "-c", "qp", "--view"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        match = re.search(r"http://127\.0\.0\.1:(\d+)/static/", proc.stderr.readline())
        assert match
        port = int(match.group(1))
        assert _listening_addresses(port)
        proc.send_signal(sig)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert _wait_for(lambda: not _listening_addresses(port), 5)


# ----------------------------------------------------------------------------- damaged and moved replays
def _saved_run(tmp_path: Path, *settings: str) -> Path:
    npz = tmp_path / "run.npz"
    sets = [a for s in settings for a in ("--set", s)]
    assert main(["run", "paper", "-c", "pinv", "--steps", "6", *sets, "--save", str(npz), "--no-progress"]) == 0
    return npz


def _view_refused(npz: Path, tmp_path: Path) -> str:
    proc = subprocess.run(
        [sys.executable, "-m", "qpik.cli", "view", str(npz), "--html", str(tmp_path / "v.html")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "v.html").exists()
    return lines[0]


def test_view_refuses_a_truncated_npz(tmp_path):
    """Issue 14 case 12: a truncated .npz is exit 2 with one line."""
    npz = _saved_run(tmp_path)
    npz.write_bytes(npz.read_bytes()[:1000])
    assert "cannot read trajectory" in _view_refused(npz, tmp_path)


def test_view_refuses_a_text_file_named_npz(tmp_path):
    npz = _saved_run(tmp_path)
    npz.write_text("not an archive\n")
    line = _view_refused(npz, tmp_path)
    assert "not an .npz archive" in line and "allow_pickle" not in line


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        (lambda meta: [meta], "must be a JSON object"),
        (lambda meta: {**meta, "extra": 1}, "unknown key 'extra'"),
        (lambda meta: {k: v for k, v in meta.items() if k != "steps"}, "lacks the key 'steps'"),
        (lambda meta: {**meta, "steps": "ten"}, "'steps' must be int"),
    ],
)
def test_view_refuses_a_damaged_sidecar(tmp_path, damage, words):
    import json

    from qpik.trajectory import sidecar_path

    npz = _saved_run(tmp_path)
    meta_path = sidecar_path(npz)
    meta_path.write_text(json.dumps(damage(json.loads(meta_path.read_text()))))
    assert words in _view_refused(npz, tmp_path)


def test_view_refuses_nan_in_q(tmp_path):
    npz = _saved_run(tmp_path)
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["q"][3, 1] = np.nan
    np.savez_compressed(npz, **arrays)
    assert "non-finite value at sample 3" in _view_refused(npz, tmp_path)


def test_replay_rebuilds_the_same_scene_from_another_folder(tmp_path, monkeypatch):
    """Issue 14 case 13: the scene file is stored absolute and the --set settings with it."""
    from helpers import paper_toml

    from qpik.viewer import load_replay

    scene = paper_toml(tmp_path)
    npz = tmp_path / "run.npz"
    monkeypatch.chdir(tmp_path)
    argv = ["run", "scene.toml", "-c", "pinv", "--set", "samples=30", "--set", "tolerance=0.02", "--save", "run.npz"]
    assert main([*argv, "--no-progress"]) == 0
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    scenario, (traj,) = load_replay(npz)
    assert traj.scenario_ref == str(scene.resolve())
    assert scenario.samples == 30 and scenario.tolerance == 0.02 and len(traj.q) == 31
