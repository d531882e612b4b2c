"""Regenerate docs/figures/viewer_paper.png and docs/figures/viewer_panda.png.

Each scene is run through the CLI with ``--html`` (the standalone meshcat page) and the page is
photographed by headless Chromium (SwiftShader WebGL, no network). Prints the HTML sizes and the
time each step took.

    python experiments/viewer_screenshots.py [--controller qp] [--out docs/figures]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from qpik.cli import main as qpik_main

ROOT = Path(__file__).resolve().parent.parent
SCENES = {
    # name: (scenario, samples, virtual time of the screenshot [ms]: mid-way through the animation)
    "paper": ("paper", None, 7000),
    "panda": ("panda-sphere", None, 7000),
}


def screenshot(chrome: str, html: Path, png: Path, budget_ms: int, profile: Path) -> None:
    """Headless Chromium screenshot of a local page."""
    cmd = [
        chrome,
        "--headless",
        "--no-sandbox",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--disable-gpu",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={png}",
        "--window-size=1000,750",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        html.as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if not png.is_file():
        sys.exit(f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-500:]}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="qp", help="controller to run (default qp)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args()
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    if chrome is None:
        sys.exit("no chromium on PATH")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="qpik-shots-") as tmp:
        for key, (scenario, samples, budget) in SCENES.items():
            html = Path(tmp) / f"{key}.html"
            argv = ["run", scenario, "--controller", args.controller, "--html", str(html)]
            if samples:
                argv += ["--steps", str(samples)]
            t0 = time.perf_counter()
            if qpik_main(argv) != 0:
                return 1
            t1 = time.perf_counter()
            png = args.out / f"viewer_{key}.png"
            screenshot(chrome, html, png, budget, Path(tmp) / f"profile-{key}")
            t2 = time.perf_counter()
            print(
                f"{key}: {scenario} / {args.controller}: HTML {html.stat().st_size / 1e6:.1f} MB "
                f"(run + export {t1 - t0:.1f} s), screenshot {png} ({t2 - t1:.1f} s)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
