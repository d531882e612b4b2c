"""Parameter sweeps: one run per point of a grid over controller parameters and scenario settings.

A grid (:mod:`qpik.studies.grid`) is the Cartesian product of axes ``name=values``; every point is
run exactly as ``qpik run SCENARIO --controller C --set name=value ...`` would run it
(:func:`qpik.runs.prepare_run`, :func:`qpik.runs.execute`), so a sweep row and a single run with the
same settings give the same numbers (timings aside).

Runs are independent, so they are spread by the studies' executor (:mod:`qpik.studies.parallel`)
over local processes or a Dask distributed cluster (``scheduler=ADDRESS``; needs the ``dask``
extra). Each run is deterministic, so every backend gives the same metrics; only the step times
(``step_time_median_us``, ``step_time_p95_us``) depend on the machine and its load. Ctrl-C stops a
sweep: the points that finished are kept, the others are marked ``cancelled``.

Outputs (:func:`write_outputs`): ``sweep.json`` (a list of the DESIGN §2 run objects, each with its
``grid`` point, ``index`` and ``settings``), ``sweep.csv`` (one row per point, scalar metrics) and the
figures of :mod:`qpik.plots.sweep` (heatmaps over the first two axes, curves for one axis).
"""

from __future__ import annotations

import csv
import itertools
import json
import logging
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpik import runs
from qpik.exceptions import InputError, QpikError, UnknownNameError
from qpik.runs import RUN_KEYS
from qpik.studies.grid import GridAxis, axis_label
from qpik.studies.parallel import run_tasks

log = logging.getLogger(__name__)

#: scalar metrics written to the CSV, in order (the run keys without the identifying ones)
CSV_METRICS = tuple(k for k in RUN_KEYS if k not in ("scenario", "controller", "solver", "params"))


@dataclass(frozen=True)
class RunTask:
    """Everything one worker needs for one grid point (plain data, so it pickles).

    Attributes:
        scenario: built-in scenario name or scenario file path (absolute, so remote workers on a
            shared file system find it).
        controller: controller name (None: the scenario's default).
        solver: QP backend (None: the controller's default).
        settings: ``--set`` values merged with this point's values (text).
        steps: samples to run (None: the whole path).
        grid: this point's values, typed.
        index: the point's position in the grid (one index per axis).
    """

    scenario: str
    controller: str | None
    solver: str | None
    settings: Mapping[str, str]
    steps: int | None
    grid: Mapping[str, Any] = field(default_factory=dict)
    index: tuple[int, ...] = ()


def failed_row(task: RunTask, message: str) -> dict[str, Any]:
    """The row of a point whose run raised: every DESIGN §2 key present, metrics None."""
    row = runs.failed_row(task.scenario, task.controller, task.solver, task.grid, message)
    return point_row(task, row)


def point_row(task: RunTask, row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with the point's ``grid``, ``index`` and ``settings`` added."""
    row["grid"] = dict(task.grid)
    row["index"] = list(task.index)
    row["settings"] = dict(task.settings)
    return row


def run_task(task: RunTask) -> dict[str, Any]:
    """Run one grid point; returns its DESIGN §2 object with ``grid``, ``index`` and ``settings`` added.

    An exception inside the run does not stop the sweep: the row says ``success: false`` and carries
    the message in ``error`` (and ``failure_reason``).
    """
    try:
        prepared = runs.prepare_run(task.scenario, task.controller, task.solver, dict(task.settings))
        row = runs.execute(prepared, steps=task.steps).metrics
    except Exception as err:  # one bad point must not lose the others
        message = f"{type(err).__name__}: {err}"
        log.warning("grid point %s failed: %s", dict(task.grid), message)
        return failed_row(task, message)
    return point_row(task, row)


@dataclass(frozen=True)
class Sweep:
    """A grid of runs of one controller on one scenario.

    Attributes:
        scenario: built-in scenario name or scenario file.
        controller: controller name (None: the scenario's default).
        axes: the grid axes (the product is swept, the last axis fastest).
        settings: fixed ``--set`` values for every point (text).
        solver: QP backend (None: the controller's default).
        steps: samples per run (None: the whole path).
    """

    scenario: str
    controller: str | None
    axes: tuple[GridAxis, ...]
    settings: Mapping[str, str] = field(default_factory=dict)
    solver: str | None = None
    steps: int | None = None

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values per axis."""
        return tuple(len(a) for a in self.axes)

    def tasks(self) -> list[RunTask]:
        """One task per grid point, row-major (the last axis varies fastest)."""
        scenario = self.scenario
        if Path(scenario).is_file():
            scenario = str(Path(scenario).resolve())
        out = []
        for index in itertools.product(*(range(len(a)) for a in self.axes)):
            point = {a.name: a.texts[i] for a, i in zip(self.axes, index, strict=True)}
            grid = {a.name: a.values[i] for a, i in zip(self.axes, index, strict=True)}
            out.append(
                RunTask(
                    scenario=scenario,
                    controller=self.controller,
                    solver=self.solver,
                    settings={**self.settings, **point},
                    steps=self.steps,
                    grid=grid,
                    index=tuple(index),
                )
            )
        return out

    def validate(self, skip_invalid: bool = False) -> dict[tuple[int, ...], str]:
        """Build every point's scenario and controller here, so that a bad name or value is an
        InputError before any worker starts.

        Args:
            skip_invalid: points whose values the controller refuses (e.g. QP's ξ > d_infl − d_s) are
                returned instead of raised; unknown names are always errors.

        Returns:
            grid index → message, for the points refused (empty unless ``skip_invalid``).

        Raises:
            InputError: (or a subclass) for the first point whose settings are refused, or when
                every point is.
        """
        if self.steps is not None and self.steps < 1:
            raise InputError(f"--steps must be at least 1, got {self.steps}")
        refused: dict[tuple[int, ...], str] = {}
        tasks = self.tasks()
        for task in tasks:
            try:
                runs.prepare_run(task.scenario, task.controller, task.solver, dict(task.settings))
            except QpikError as err:
                if not task.grid:
                    raise
                point = ", ".join(f"{k}={v}" for k, v in task.grid.items())
                if not skip_invalid or isinstance(err, UnknownNameError):
                    raise InputError(f"grid point {point}: {err}") from None
                refused[task.index] = f"invalid parameters: {err}"
        if refused and len(refused) == len(tasks):
            raise InputError(f"every grid point is refused, e.g. {next(iter(refused.values()))}")
        return refused


def run_sweep(
    sweep: Sweep,
    workers: int | None = 1,
    scheduler: Any = None,
    progress: bool = False,
    skip_invalid: bool = False,
) -> list[dict[str, Any]]:
    """Validate and run every grid point; returns the run objects in grid order.

    Args:
        sweep: what to run.
        skip_invalid: do not run the points whose values the controller refuses; their rows say
            ``skipped: true`` (and ``error``) and their heatmap cells stay empty.
        workers: local processes (1: in this process; 0 or None: one per CPU).
        scheduler: a Dask scheduler address or Client (overrides ``workers``).
        progress: draw a progress bar on stderr (on a terminal only).

    Returns:
        One row per grid point, in grid order. When Ctrl-C stopped the sweep, the points that did not
        finish have rows with ``cancelled: true`` (and ``error``): the results are partial.
    """
    refused = sweep.validate(skip_invalid)
    every = sweep.tasks()
    tasks = [t for t in every if t.index not in refused]
    label = f"sweep {sweep.controller or ''} {'x'.join(map(str, sweep.shape))}".replace("  ", " ")
    t0 = time.perf_counter()
    batch = run_tasks(
        run_task,
        tasks,
        failure=failed_row,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        label=label,
        describe=lambda t: " ".join(f"{k}={v}" for k, v in t.grid.items()),
    )
    log.info("sweep: %d runs in %.1f s", batch.done, time.perf_counter() - t0)
    by_index = {t.index: row for t, row in zip(tasks, batch.results, strict=True)}
    rows: list[dict[str, Any]] = []
    for task in every:
        done = by_index.get(task.index)
        if task.index in refused:
            row = failed_row(task, refused[task.index])
            row["skipped"] = True
        elif done is None:
            row = failed_row(task, "not run: the sweep was interrupted")
            row["cancelled"] = True
        else:
            row = done
        rows.append(row)
    return rows


def write_json(rows: Sequence[Mapping[str, Any]], target: str | Path) -> None:
    """The run objects as a JSON list in the file ``target``."""
    Path(target).write_text(json.dumps(list(rows), indent=2) + "\n")


def write_csv(rows: Sequence[Mapping[str, Any]], axes: Sequence[GridAxis], path: str | Path) -> None:
    """One CSV row per grid point: the axis values, then CSV_METRICS."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([a.name for a in axes] + list(CSV_METRICS))
        for row in rows:
            grid = row.get("grid", {})
            writer.writerow([grid.get(a.name) for a in axes] + [_csv_value(row.get(k)) for k in CSV_METRICS])


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.9g}"
    return v


def write_outputs(
    rows: Sequence[Mapping[str, Any]], sweep: Sweep, out_dir: str | Path, figures: bool = True
) -> list[Path]:
    """Write ``sweep.json``, ``sweep.csv`` and the figures into ``out_dir``; returns the files."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create output folder {out}: {err}") from None
    write_json(rows, out / "sweep.json")
    write_csv(rows, sweep.axes, out / "sweep.csv")
    files = [out / "sweep.json", out / "sweep.csv"]
    if figures:
        title = f"{Path(sweep.scenario).stem if Path(sweep.scenario).is_file() else sweep.scenario} / "
        title += f"{rows[0].get('controller') if rows else sweep.controller}"
        if sweep.steps:
            title += f", {sweep.steps} samples"
        from qpik.plots.sweep import plot_heatmaps

        files += plot_heatmaps(rows, sweep.axes, out, title)
    return files


def format_table(rows: Iterable[Mapping[str, Any]], axes: Sequence[GridAxis]) -> str:
    """A plain-text table: the axis values, success, arc, min clearance, path length, step time."""
    head = [a.name for a in axes] + ["success", "arc_deg", "min_clear_m", "path_rad", "step_us"]
    lines = []
    for row in rows:
        grid = row.get("grid", {})

        def num(key: str, fmt: str, r: Mapping[str, Any] = row) -> str:
            v = r.get(key)
            return "-" if v is None else format(v, fmt)

        lines.append(
            [axis_label(grid.get(a.name)) for a in axes]
            + [
                "skip" if row.get("skipped") else ("yes" if row.get("success") else "no"),
                num("arc_deg", ".1f"),
                num("min_clearance_links", ".4f"),
                num("joint_path_length", ".3f"),
                num("step_time_median_us", ".0f"),
            ]
        )
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(head)]
    text = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    text += ["  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) for line in lines]
    return "\n".join(text)
