"""`qpik sweep`: grid parsing, runs equal to single runs, process pool and Dask give identical results."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os

import numpy as np
import pytest

from qpik.cli import main
from qpik.exceptions import InputError
from qpik.progress import progress_bar
from qpik.runs import RUN_KEYS, TIMING_KEYS, comparable
from qpik.studies.grid import GridAxis, parse_grid, parse_grids
from qpik.studies.parallel import dask_client
from qpik.studies.sweep import RunTask, Sweep, failed_row, run_sweep

HAS_GPM = importlib.util.find_spec("qpik.controllers.gpm") is not None
STEPS = 40
# a 5 × 5 grid: GPM's η × ρ0 when GPM exists, else the baseline's damping × the path's arc
if HAS_GPM:
    CONTROLLER = "gpm"
    GRID = ["eta=0.05,0.1,0.2,0.5,1", "rho0=0.8,1.0,1.5,2.0,2.5"]
else:
    CONTROLLER = "pinv"
    GRID = ["damping=0,0.01,0.05,0.1,0.3", "arc=linspace:-6.283185307179586:6.283185307179586:5"]


def _grid_args():
    return [a for g in GRID for a in ("--grid", g)]


# --------------------------------------------------------------------------- parsing
def test_parse_list_keeps_text_and_types():
    axis = parse_grid("eta = 0.05, 0.1,1")
    assert axis.name == "eta"
    assert axis.texts == ("0.05", "0.1", "1")
    assert axis.values == (0.05, 0.1, 1)
    assert parse_grid("rule=optimal,fixed").values == ("optimal", "fixed")
    assert parse_grid("flag=true,false").values == (True, False)


def test_parse_linspace_and_logspace():
    lin = parse_grid("eta=linspace:0.05:1:5")
    np.testing.assert_allclose(lin.values, np.linspace(0.05, 1, 5))
    log = parse_grid("eta=logspace:0.01:1:3")
    np.testing.assert_allclose(log.values, [0.01, 0.1, 1.0])
    assert [float(t) for t in log.texts] == list(log.values)
    assert len(parse_grid("x=linspace:2:2:1")) == 1


@pytest.mark.parametrize(
    "spec",
    [
        "eta",
        "=1,2",
        "eta=",
        "eta=1,,2",
        "eta=1,1",
        "eta=linspace:0:1",
        "eta=linspace:a:1:3",
        "eta=linspace:0:1:x",
        "eta=linspace:0:1:0",
        "eta=logspace:0:1:3",
        "eta=logspace:-1:1:3",
        "eta=linspace:0:inf:3",
    ],
)
def test_bad_grid_specs_are_input_errors(spec):
    with pytest.raises(InputError):
        parse_grid(spec)


def test_grid_names_must_be_distinct_and_not_fixed():
    with pytest.raises(InputError, match="more than once"):
        parse_grids(["eta=1,2", "eta=3"])
    with pytest.raises(InputError, match="both swept"):
        parse_grids(["eta=1,2"], {"eta": "1"})
    with pytest.raises(InputError, match="at least one"):
        parse_grids([])


@pytest.mark.parametrize(
    "args",
    [
        ["--grid", "damping=linspace:0:1"],
        ["--grid", "dampin=0,1"],
        ["--grid", "damping=-1,0"],
        ["--grid", "damping=0,1", "--set", "damping=0"],
        ["--grid", "damping=0,1", "--workers", "-1"],
        [],
    ],
)
def test_cli_bad_input_exit_2_one_line(capsys, args):
    assert main(["sweep", "paper", "-c", "pinv", "--steps", "3", "--no-progress", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qpik: error:") and "\n" not in err and "Traceback" not in err


# --------------------------------------------------------------------------- runs
def test_task_order_is_row_major():
    sweep = Sweep("paper", "pinv", (parse_grid("damping=0,0.1"), parse_grid("arc=1,2,3")))
    tasks = sweep.tasks()
    assert sweep.shape == (2, 3)
    assert [t.index for t in tasks] == [(i, j) for i in range(2) for j in range(3)]
    assert tasks[4].settings == {"damping": "0.1", "arc": "2"} and tasks[4].grid == {"damping": 0.1, "arc": 2}


def test_a_sweep_row_equals_the_single_run(capsys):
    rows = run_sweep(Sweep("paper", "pinv", (parse_grid("damping=0,0.05"),), settings={"tolerance": "0.01"}, steps=25))
    assert main(["run", "paper", "-c", "pinv", "--set", "damping=0.05", "--set", "tolerance=0.01", "--steps", "25",
                 "--json", "-"]) == 0  # fmt: skip
    single = json.loads(capsys.readouterr().out)
    assert comparable(rows[1]) == {**comparable(single), "grid": {"damping": 0.05}, "index": [1],
                                   "settings": {"tolerance": "0.01", "damping": "0.05"}}  # fmt: skip
    assert rows[0]["params"]["damping"] == 0.0 and rows[1]["params"]["damping"] == 0.05


def test_failed_row_has_every_key():
    row = failed_row(RunTask("paper", "pinv", None, {}, 3, {"eta": 1}), "boom")
    assert set(RUN_KEYS) <= set(row) and row["success"] is False and row["error"] == "boom"


def test_progress_bar_shows_on_a_terminal_only():
    pipe = io.StringIO()
    bar = progress_bar(25, "sweep", stream=pipe)
    for _ in range(25):
        bar.update(1)
    bar.close()
    assert pipe.getvalue() == ""  # not a terminal: quiet
    leader, follower = os.openpty()
    with os.fdopen(follower, "w") as tty:
        bar = progress_bar(25, "sweep", stream=tty)
        for _ in range(25):
            bar.update(1)
        bar.close()
        off = progress_bar(3, "sweep", stream=tty, enabled=False)  # --no-progress
        off.update(3)
        off.close()
        tty.flush()
        os.set_blocking(leader, False)
        shown = os.read(leader, 65536).decode()
    os.close(leader)
    assert "sweep" in shown and "/25" in shown and "/3 " not in shown


def test_one_axis_writes_curves(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["sweep", "paper", "-c", "pinv", "--grid", "damping=0,0.1", "--steps", "5", "--out", str(out),
                 "--no-progress"]) == 0  # fmt: skip
    assert "2/2 grid points succeeded" in capsys.readouterr().out
    assert (out / "sweep_curves.png").stat().st_size > 5000


# --------------------------------------------------------------------------- 5 × 5 through both backends
@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    code = main(["sweep", "paper", "-c", CONTROLLER, *_grid_args(), "--steps", str(STEPS), "--workers", "2",
                 "--out", str(out), "--no-progress"])  # fmt: skip
    assert code == 0
    return out, json.loads((out / "sweep.json").read_text())


def test_pool_sweep_writes_json_csv_heatmaps(pool_sweep):
    from PIL import Image

    out, rows = pool_sweep
    assert len(rows) == 25
    axes = [parse_grid(g) for g in GRID]
    for row in rows:
        assert set(RUN_KEYS) <= set(row) and "error" not in row
        i, j = row["index"]
        assert row["grid"] == {axes[0].name: axes[0].values[i], axes[1].name: axes[1].values[j]}
        if axes[0].name in row["params"]:
            assert row["params"][axes[0].name] == pytest.approx(float(axes[0].values[i]))
        assert row["completed_steps"] == STEPS
    with open(out / "sweep.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 25 and table[0][axes[0].name] == str(axes[0].values[0])
    assert table[7]["min_clearance_links"] == f"{rows[7]['min_clearance_links']:.9g}"
    for stem in ("success", "min_clearance", "joint_path_length", "step_time"):
        with Image.open(out / f"heatmap_{stem}.png") as im:
            assert im.size[0] > 300 and im.size[1] > 200
    # the grid changes the runs: not every point gives the same joint path
    assert len({round(r["joint_path_length"], 9) for r in rows}) > 5


def test_dask_local_cluster_gives_identical_results(pool_sweep, capsys):
    distributed = pytest.importorskip("dask.distributed")
    _, pool_rows = pool_sweep
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        code = main(["sweep", "paper", "-c", CONTROLLER, *_grid_args(), "--steps", str(STEPS), "--scheduler",
                     address, "--json", "-", "--no-progress"])  # fmt: skip
    assert code == 0
    dask_rows = json.loads(capsys.readouterr().out)
    assert len(dask_rows) == len(pool_rows) == 25
    for a, b in zip(pool_rows, dask_rows, strict=True):
        assert comparable(a) == comparable(b)
        assert all(k in b for k in TIMING_KEYS)


def test_unreachable_scheduler_is_an_input_error():
    pytest.importorskip("dask.distributed")
    with pytest.raises(InputError, match="cannot connect to the Dask scheduler"):
        dask_client("tcp://127.0.0.1:9", timeout="0.5s")


def test_grid_axis_is_a_value_object():
    axis = GridAxis("eta", ("1",), (1,))
    with pytest.raises(AttributeError):
        axis.name = "rho0"  # type: ignore[misc]


@pytest.mark.skipif(importlib.util.find_spec("qpik.presets.qp") is None, reason="QP controller not present")
def test_skip_invalid_leaves_refused_points_empty(tmp_path, capsys):
    args = ["sweep", "paper", "-c", "qp", "--grid", "xi=0.1,0.3", "--grid", "d_infl=0.2,0.5", "--steps", "3"]
    assert main([*args, "--no-progress"]) == 2  # ξ = 0.3 > d_infl − d_s = 0.15 is refused
    assert "grid point xi=0.3, d_infl=0.2" in capsys.readouterr().err
    assert main([*args, "--skip-invalid", "--json", "-", "--no-progress", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    skipped = [r["grid"] for r in rows if r.get("skipped")]
    assert skipped == [{"xi": 0.3, "d_infl": 0.2}]
    assert all(r["completed_steps"] == 3 for r in rows if not r.get("skipped"))
    assert (tmp_path / "heatmap_success.png").is_file()
