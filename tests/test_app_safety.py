"""Bad input, lost output and stopping at the application layer, through the command ``python -m qpik.cli``.

Each test names the case of docs/reliability.md it holds.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qpik.studies.campaign import CampaignConfig, run_campaign
from qpik.studies.parallel import run_tasks


def qpik(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qpik.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def refused(proc: subprocess.CompletedProcess[str]) -> str:
    """The one line of a clean refusal (exit 2, no traceback, nothing else on stderr)."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


# --------------------------------------------------------------------------- case 1: no obstacles
def test_run_and_compare_on_a_scene_without_obstacles():
    run = qpik("run", "peer-panda", "-c", "qp", "--set", "samples=20")
    assert run.returncode == 0 and "Traceback" not in run.stderr, run.stderr
    assert "min clearance links none (no obstacle)" in run.stdout
    cmp = qpik("compare", "peer-panda", "--controllers", "pinv,qp", "--set", "samples=10")
    assert cmp.returncode == 0, cmp.stderr
    assert "| pinv | yes |" in cmp.stdout


# --------------------------------------------------------------------------- case 10: json + save
def test_json_and_save_keep_both_files(tmp_path):
    proc = qpik("run", "paper", "-c", "pinv", "--steps", "5", "--json", "run.json", "--save", "run.npz", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "run.json").read_text())
    sidecar = json.loads((tmp_path / "run.traj.json").read_text())
    assert metrics["success"] is True and "success" not in sidecar and sidecar["steps"] == 5
    view = qpik("view", "run.npz", "--html", "run.html", cwd=tmp_path)
    assert view.returncode == 0, view.stderr


# --------------------------------------------------------------------------- case 11: outputs checked first
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["run", "paper", "--save", "/nonexistent/d/t.npz"], "does not exist"),
        (["run", "paper", "--json", "."], "is a folder"),
        (["run", "paper", "--plot", "x.unknownext"], "unknown file type '.unknownext'"),
        (["run", "paper", "--html", "/sys/qpik.html"], "cannot write in folder '/sys'"),
        (["run", "paper", "--json", "t.traj.json", "--save", "t.npz"], "both name"),
        (["compare", "--controllers", "pinv", "--out", "file.txt"], "is a file"),
        (["sweep", "-c", "pinv", "--grid", "damping=0,0.1", "--out", "file.txt/sub"], "is a file, not a folder"),
        (["campaign", "--controllers", "pinv", "--scenes", "2", "--out", "/proc/qpik"], "cannot write in folder"),
    ],
)
def test_output_paths_are_checked_before_running(tmp_path, args, words):
    (tmp_path / "file.txt").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    t0 = time.monotonic()
    line = refused(qpik(*args, cwd=tmp_path))
    assert words in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    assert time.monotonic() - t0 < 20  # refused before the run, not after it


def test_a_failed_save_leaves_no_npz_without_its_sidecar(tmp_path):
    from qpik.runs import execute, prepare_run

    traj = execute(prepare_run("paper", "pinv", None, {}), steps=3).trajectory
    (tmp_path / "run.traj.json").mkdir()  # the sidecar's name is taken by a folder: the save fails
    with pytest.raises(OSError):
        traj.save(tmp_path / "run.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.traj.json"]


# --------------------------------------------------------------------------- case 14: Ctrl-C
def _session_processes(sid: int) -> list[int]:
    """The live processes of session ``sid`` (a command started with ``start_new_session``: its workers and
    the multiprocessing resource tracker included)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def _interrupt_when_running(
    args: list[str], wait: float, sig: signal.Signals = signal.SIGINT
) -> tuple[int, str, float, list[int]]:
    """Start ``qpik ARGS`` in its own session; once its two workers run, wait ``wait`` s, then send ``sig``:
    SIGINT to the process group (Ctrl-C in a terminal), SIGTERM or SIGHUP to the command's process (a
    process manager, a closed terminal); returns (exit status, stderr, seconds from the signal to the exit,
    the session's processes still alive 5 s after the signal)."""
    cmd = [sys.executable, "-m", "qpik.cli", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (children.exists() and len(children.read_text().split()) >= 2):
            time.sleep(0.2)
        time.sleep(wait)
        t0 = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
        stopped = time.monotonic() - t0
        left = _session_processes(proc.pid)
        while left and time.monotonic() < t0 + 5:
            time.sleep(0.1)
            left = _session_processes(proc.pid)
        return proc.returncode, err, stopped, left
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in _session_processes(proc.pid):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_a_signal_stops_a_parallel_sweep_and_keeps_what_finished(tmp_path, sig):
    out = tmp_path / "sweep"
    args = ["sweep", "paper", "-c", "ejm", "--grid", "max_iter=1,2,20000,20001", "--workers", "2"]
    code, err, stopped, left = _interrupt_when_running(
        [*args, "--no-progress", "--no-figures", "--out", str(out)], 8.0, sig
    )
    assert code == 128 + sig and stopped < 5 and not left, (code, stopped, left, err)
    assert "interrupted" in err and "partial" in err and "Traceback" not in err
    rows = json.loads((out / "sweep.json").read_text())
    assert len(rows) == 4
    assert [r.get("cancelled", False) for r in rows[:2]] == [False, False]
    assert all(r["completed_steps"] == 360 for r in rows[:2])
    assert any(r.get("cancelled") for r in rows[2:])


def test_sigterm_stops_a_parallel_campaign_and_writes_a_partial_summary(tmp_path):
    """The other signals take the same path (the sweep's tests above)."""
    out, sig = tmp_path / "campaign", signal.SIGTERM
    args = ["campaign", "--controllers", "pinv,ejm", "--scenes", "6", "--seed", "3", "--workers", "2"]
    code, err, stopped, left = _interrupt_when_running([*args, "--no-progress", "--out", str(out)], 12.0, sig)
    assert code == 128 + sig and stopped < 5 and not left, (code, stopped, left, err)
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    rows = json.loads((out / "runs.json").read_text())
    assert summary["partial"] is True
    assert rows and all(r["controller"] in ("pinv", "ejm") for r in rows)
    assert 2 * summary["feasible"] > len(rows)  # not every run finished
    assert (out / "campaign_success.png").stat().st_size > 0


def _fails_on_odd(task: int) -> int:
    if task % 2:
        raise ValueError(f"odd task {task}")
    return 10 * task


def test_executor_turns_failures_into_rows_on_every_backend():
    distributed = pytest.importorskip("dask.distributed")
    expected = (0, "ValueError: odd task 1", 20, "ValueError: odd task 3")
    for workers in (1, 2):
        batch = run_tasks(_fails_on_odd, [0, 1, 2, 3], failure=lambda t, m: m, workers=workers)
        assert batch.results == expected and batch.finished == (True,) * 4 and not batch.partial
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=None
    )
    with cluster, distributed.Client(cluster) as client:
        batch = run_tasks(_fails_on_odd, [0, 1, 2, 3], failure=lambda t, m: m, scheduler=client)
    assert batch.results == expected and not batch.partial


# --------------------------------------------------------------------------- case 18: lists and values
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["compare", "--controllers", ",", "--out", "D"], "expects a comma-separated list of controllers"),
        (["compare", "--controllers", "", "--out", "D"], "expects a comma-separated list of controllers"),
        (["compare", "--controllers", "pinv,,qp", "--out", "D"], "empty name"),
        (["compare", "--controllers", "gpm,gpm", "--out", "D"], "given twice"),
        (["campaign", "--controllers", "gpm,gpm", "--scenes", "2", "--out", "D"], "given twice"),
        (["campaign", "--seed", "-1", "--controllers", "pinv", "--scenes", "2"], "seed must be a whole number ≥ 0"),
        (["campaign", "--controllers", "gpm", "--set", "eta=-1", "--scenes", "2", "--out", "D"], "eta"),
        (["sweep", "-c", "gpm", "--grid", "eta=1,1.0", "--out", "D"], "is the same point as"),
    ],
)
def test_bad_lists_and_values_are_refused(tmp_path, args, words):
    line = refused(qpik(*args, cwd=tmp_path))
    assert words in line, line
    assert not (tmp_path / "D").exists()


# --------------------------------------------------------------------------- case 20: warnings
def test_warnings_do_not_reach_stderr_beside_the_error(tmp_path):
    """A huge obstacle makes numpy warn (overflow) while the scene is refused: one line only."""
    from helpers import paper_toml

    huge = '\n[[obstacles]]\ntype = "circle"\nname = "huge"\ncenter = [1e200, 0]\nradius = 1.0\n'
    scene = paper_toml(tmp_path, append=huge)
    proc = qpik("run", str(scene), "-c", "qp", "--steps", "3")
    assert "Warning" not in proc.stderr, proc.stderr
    assert proc.returncode in (0, 2) and len([line for line in proc.stderr.splitlines() if line.strip()]) <= 1


@pytest.mark.parametrize("verbose", [False, True])
def test_warnings_are_routed_into_logging(verbose):
    code = (
        "import warnings\n"
        "from qpik.cli import _configure_logging\n"
        f"_configure_logging(verbose={verbose})\n"
        "warnings.warn('a backend said something', UserWarning, stacklevel=1)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    if verbose:  # shown through logging, with the command's prefix
        assert proc.stderr.startswith("qpik: ") and "UserWarning: a backend said something" in proc.stderr
    else:
        assert proc.stderr == ""


# --------------------------------------------------------------------------- case 24: 0/n and n/n figures
def test_campaign_figures_on_zero_and_all_successes(tmp_path):
    from qpik.plots.campaign import error_bars
    from qpik.studies.campaign import write_outputs

    result = run_campaign(CampaignConfig(scenes=3, seed=5, samples=20, arc=0.3), ["pinv"], steps=20)
    rows = result.summary["controllers"]
    for successes in (0, rows[0]["runs"]):  # 0/n: the Wilson lower bound is 0 up to rounding, above the rate
        rows[0].update(successes=successes, success_rate=successes / max(rows[0]["runs"], 1))
        rows[0]["wilson_95"] = [3.5e-18, 0.5] if successes == 0 else [0.5, 1.0 - 1e-17]
        files = write_outputs(result, tmp_path / f"c{successes}")
        assert all(f.stat().st_size > 0 for f in files)
    bars = error_bars(np.array([0.0, 1.0, np.nan]), np.array([3.5e-18, 0.6, 0.0]), np.array([0.3, 1.0 - 1e-17, 1.0]))
    assert (bars >= 0).all() and bars[0, 0] == 0.0 and bars[1, 1] == 0.0


def test_campaign_leaves_the_transpose_ejm_out_by_default():
    from qpik.cli import CAMPAIGN_CONTROLLERS, build_parser

    assert "ejm" not in CAMPAIGN_CONTROLLERS and "ejm-newton" in CAMPAIGN_CONTROLLERS
    args = build_parser().parse_args(["campaign"])
    assert args.controllers == ",".join(CAMPAIGN_CONTROLLERS)
