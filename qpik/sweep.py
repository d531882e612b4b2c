"""Parameter sweeps: one run per point of a grid over controller parameters and scenario settings.

A grid is the Cartesian product of axes ``name=values``; every point is run exactly as
``qpik run SCENARIO --controller C --set name=value ...`` would run it (:func:`qpik.cli.prepare_run`,
:func:`qpik.simulation.simulate`, :func:`qpik.metrics.compute_metrics`), so a sweep row and a single
run with the same settings give the same numbers (timings aside).

Axis values are written as a list ``eta=0.05,0.1,0.2``, a linear range ``eta=linspace:START:STOP:N``
(N values from START to STOP inclusive, like ``numpy.linspace``) or a geometric range
``eta=logspace:START:STOP:N`` (N values from START to STOP inclusive, equal ratios, like
``numpy.geomspace``; START and STOP are the values themselves, not exponents). Values are handed to
the controller as text, exactly as ``--set`` does, and recorded typed (numbers as numbers).

Runs are independent, so they are spread over local processes (:class:`concurrent.futures.
ProcessPoolExecutor`) or over a Dask distributed cluster (``scheduler=ADDRESS``; needs the ``dask``
extra). Each run is deterministic, so every backend gives the same metrics; only the step times
(``step_time_median_us``, ``step_time_p95_us``) depend on the machine and its load.

Outputs (:func:`write_outputs`): ``sweep.json`` (a list of the DESIGN §2 run objects, each with its
``grid`` point, ``index`` and ``settings``), ``sweep.csv`` (one row per point, scalar metrics) and,
for grids of two or more axes, heatmaps over the first two axes of success (cells annotated with
the arc tracked [deg]), minimum link clearance [m], joint path length Σ‖Δθ_k‖₁ [rad] and median
time per control step [µs]; a one-axis grid gets the same four metrics as curves.
"""

from __future__ import annotations

import csv
import itertools
import json
import logging
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from qpik.exceptions import InputError

log = logging.getLogger(__name__)

#: keys of a run object that depend on the machine's speed and load, not on the computation
TIMING_KEYS = ("step_time_median_us", "step_time_p95_us")


#: the DESIGN §2 keys every run object carries (a run that raised has them too, as None)
RUN_KEYS = (
    "scenario",
    "controller",
    "solver",
    "params",
    "steps",
    "completed_steps",
    "success",
    "first_failure_step",
    "failure_reason",
    "arc_deg",
    "tracking_error_max",
    "tracking_error_rms",
    "min_clearance_links",
    "min_clearance_control_points",
    "penetration_steps",
    "joint_path_length",
    "max_joint_step",
    "step_time_median_us",
    "step_time_p95_us",
    "iterations_mean",
    "iterations_max",
)

#: scalar metrics written to the CSV, in order (the run keys without the identifying ones)
CSV_METRICS = tuple(k for k in RUN_KEYS if k not in ("scenario", "controller", "solver", "params"))

#: heatmaps: (file stem, metric key, title, colour map)
HEATMAPS = (
    ("success", "success", "success (cells: arc tracked [deg])", "RdYlGn"),
    ("min_clearance", "min_clearance_links", "min link clearance [m]", "RdBu"),
    ("joint_path_length", "joint_path_length", "joint path length Σ‖Δθ‖₁ [rad]", "viridis"),
    ("step_time", "step_time_median_us", "median time per step [µs]", "magma"),
)


# --------------------------------------------------------------------------- grid specification
@dataclass(frozen=True)
class GridAxis:
    """One axis of a grid.

    Attributes:
        name: the parameter or scenario setting (as named in the run JSON's ``params`` or in
            ``qpik.scenarios.SCENARIO_PARAMS``).
        texts: the values as handed to ``--set`` (text).
        values: the same values typed (int, float, bool or str) for JSON, CSV and axis labels.
    """

    name: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]

    def __len__(self) -> int:
        return len(self.texts)


def typed_value(text: str) -> Any:
    """``text`` as an int, float or bool when it reads as one, else the text itself."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        x = float(text)
    except ValueError:
        return text.strip()
    return x if math.isfinite(x) else text.strip()


def _number(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"grid {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise InputError(f"grid {spec!r}: {what} must be finite, got {text!r}")
    return x


def _format(x: float) -> str:
    """A float as the shortest text that reads back to a float rounded to 12 significant digits."""
    return repr(float(f"{x:.12g}"))


def parse_grid(spec: str) -> GridAxis:
    """Parse one ``--grid`` specification.

    Forms: ``name=v1,v2,...``; ``name=linspace:START:STOP:N``; ``name=logspace:START:STOP:N``
    (START, STOP > 0: geometric spacing between the values themselves).

    Raises:
        InputError: no ``=``, an empty name or value, a malformed range, N < 1, a non-positive
            logspace bound, or a value given twice.
    """
    name, sep, rest = spec.partition("=")
    name = name.strip()
    rest = rest.strip()
    if not sep or not name or not rest:
        raise InputError(
            f"--grid expects name=v1,v2,... or name=linspace:START:STOP:N or name=logspace:START:STOP:N, got {spec!r}"
        )
    kind = rest.split(":", 1)[0].strip().lower()
    if kind in ("linspace", "logspace"):
        parts = rest.split(":")
        if len(parts) != 4:
            raise InputError(f"grid {spec!r}: {kind} expects {kind}:START:STOP:N (three fields), got {rest!r}")
        start = _number(parts[1], "START", spec)
        stop = _number(parts[2], "STOP", spec)
        try:
            n = int(parts[3])
        except ValueError:
            raise InputError(f"grid {spec!r}: N must be a whole number, got {parts[3]!r}") from None
        if n < 1:
            raise InputError(f"grid {spec!r}: N must be at least 1, got {n}")
        if kind == "logspace":
            if start <= 0 or stop <= 0:
                raise InputError(f"grid {spec!r}: logspace bounds must be positive, got {start:g} and {stop:g}")
            numbers = np.geomspace(start, stop, n)
        else:
            numbers = np.linspace(start, stop, n)
        texts = tuple(_format(x) for x in numbers)
    else:
        texts = tuple(t.strip() for t in rest.split(","))
        if any(t == "" for t in texts):
            raise InputError(f"grid {spec!r}: empty value in the list {rest!r}")
    values = tuple(typed_value(t) for t in texts)
    seen = set()
    for v in values:
        key = repr(v)
        if key in seen:
            raise InputError(f"grid {spec!r}: value {v!r} appears twice")
        seen.add(key)
    return GridAxis(name=name, texts=texts, values=values)


def parse_grids(specs: Sequence[str], settings: Mapping[str, str] | None = None) -> tuple[GridAxis, ...]:
    """Parse every ``--grid``; names must be distinct and not also fixed by ``--set``.

    Raises:
        InputError: no axis, a bad specification, or a name given twice.
    """
    if not specs:
        raise InputError("a sweep needs at least one --grid name=values")
    axes = tuple(parse_grid(s) for s in specs)
    names = [a.name for a in axes]
    for name in names:
        if names.count(name) > 1:
            raise InputError(f"--grid {name!r} is given more than once")
        if settings and name in settings:
            raise InputError(f"{name!r} is both swept (--grid) and fixed (--set): keep one")
    return axes


# --------------------------------------------------------------------------- one run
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
    """A run object for a point whose run raised: every DESIGN §2 key present, metrics None."""
    row: dict[str, Any] = dict.fromkeys(RUN_KEYS)
    row.update(
        scenario=task.scenario,
        controller=task.controller,
        solver=task.solver,
        params=dict(task.grid),
        success=False,
        failure_reason=message,
        error=message,
    )
    return row


def run_task(task: RunTask) -> dict[str, Any]:
    """Run one grid point; returns its DESIGN §2 object with ``grid``, ``index`` and ``settings`` added.

    An exception inside the run does not stop the sweep: the row says ``success: false`` and carries
    the message in ``error`` (and ``failure_reason``).
    """
    from qpik.cli import prepare_run
    from qpik.metrics import compute_metrics
    from qpik.simulation import simulate

    try:
        scenario, controller = prepare_run(task.scenario, task.controller, task.solver, dict(task.settings))
        traj = simulate(controller, scenario, steps=task.steps)
        row = compute_metrics(traj).to_dict()
    except Exception as err:  # one bad point must not lose the others
        message = f"{type(err).__name__}: {err}"
        log.warning("grid point %s failed: %s", dict(task.grid), message)
        row = failed_row(task, message)
    row["grid"] = dict(task.grid)
    row["index"] = list(task.index)
    row["settings"] = dict(task.settings)
    return row


# --------------------------------------------------------------------------- progress bar
class Progress:
    """A progress bar on a text stream (stderr by default).

    On a terminal it redraws one line (``label [#####.....] 12/25  eta 0:07``); elsewhere (a pipe,
    a log file) it prints a line at every tenth of the work, so logs stay short.
    """

    def __init__(self, total: int, label: str = "", stream: TextIO | None = None, enabled: bool = True):
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and self.total > 0
        self.done = 0
        self.t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_tenth = -1

    def _line(self, note: str) -> str:
        width = 30
        filled = round(width * self.done / self.total) if self.total else width
        elapsed = time.monotonic() - self.t0
        rest = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        eta = f"{int(rest // 60)}:{int(rest % 60):02d}" if math.isfinite(rest) else "?"
        bar = "#" * filled + "." * (width - filled)
        text = f"{self.label} [{bar}] {self.done}/{self.total} {elapsed:.0f}s eta {eta}"
        return f"{text}  {note}" if note else text

    def update(self, n: int = 1, note: str = "") -> None:
        """Count ``n`` more finished items; ``note`` is shown after the bar."""
        if not self.enabled:
            return
        self.done = min(self.total, self.done + n)
        if self._tty:
            self.stream.write("\r" + self._line(note)[:150].ljust(100))
            self.stream.flush()
            return
        tenth = (10 * self.done) // self.total
        if tenth != self._last_tenth:
            self._last_tenth = tenth
            self.stream.write(self._line(note) + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the bar's line (terminals)."""
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------- execution backends
def dask_client(address: str, timeout: str = "10s"):
    """A ``dask.distributed.Client`` connected to the scheduler at ``address`` (waiting up to ``timeout``).

    Raises:
        InputError: dask.distributed is not installed (the ``dask`` extra), or the scheduler
            cannot be reached.
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError(
            "--scheduler needs dask.distributed, which is not installed; install it with: pip install 'qpik[dask]'"
        ) from None
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"cannot connect to the Dask scheduler at {address!r}: {err}") from None


def resolve_workers(workers: int | None) -> int:
    """Worker processes to use: ``workers``, or every CPU for 0 / None.

    Raises:
        InputError: a negative count.
    """
    if workers is None or workers == 0:
        return os.cpu_count() or 1
    if workers < 0:
        raise InputError(f"--workers must be ≥ 0 (0 = one per CPU), got {workers}")
    return int(workers)


def run_parallel(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int | None = 1,
    scheduler: Any = None,
    progress: Progress | None = None,
    note: Callable[[Any], str] | None = None,
) -> list[Any]:
    """``[fn(t) for t in tasks]``, in task order, computed in parallel.

    Args:
        fn: a module-level function (it is pickled to the workers).
        tasks: picklable arguments, one per call.
        workers: local worker processes (1: in this process; 0 or None: one per CPU).
        scheduler: a Dask scheduler address (or a ``dask.distributed.Client``); when given, the calls
            run on that cluster and ``workers`` is ignored.
        progress: advanced once per finished call.
        note: text shown beside the progress bar for a finished task.

    Returns:
        The results in the order of ``tasks``, whatever the order in which they finished.
    """
    results: list[Any] = [None] * len(tasks)

    def _done(i: int, value: Any) -> None:
        results[i] = value
        if progress is not None:
            progress.update(1, note(tasks[i]) if note else "")

    if not tasks:
        return results
    if scheduler is not None:
        from dask.distributed import as_completed as dask_completed

        client = scheduler if hasattr(scheduler, "map") and hasattr(scheduler, "gather") else dask_client(scheduler)
        own = client is not scheduler
        try:
            futures = client.map(fn, list(tasks), pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in dask_completed(futures):
                _done(index[fut.key], fut.result())
        finally:
            if own:
                client.close()
        return results
    n = resolve_workers(workers)
    if n == 1 or len(tasks) == 1:
        for i, task in enumerate(tasks):
            _done(i, fn(task))
        return results
    # spawn: workers start clean (no forked threads or locks from the parent, e.g. a Dask client)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(n, len(tasks)), mp_context=context) as pool:
        futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        for fut in as_completed(futures):
            _done(futures[fut], fut.result())
    return results


# --------------------------------------------------------------------------- the sweep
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
        from qpik.cli import prepare_run
        from qpik.exceptions import QpikError, UnknownNameError

        if self.steps is not None and self.steps < 1:
            raise InputError(f"--steps must be at least 1, got {self.steps}")
        refused: dict[tuple[int, ...], str] = {}
        tasks = self.tasks()
        for task in tasks:
            try:
                prepare_run(task.scenario, task.controller, task.solver, dict(task.settings))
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
    stream: TextIO | None = None,
    skip_invalid: bool = False,
) -> list[dict[str, Any]]:
    """Validate and run every grid point; returns the run objects in grid order.

    Args:
        sweep: what to run.
        skip_invalid: do not run the points whose values the controller refuses; their rows say
            ``skipped: true`` (and ``error``) and their heatmap cells stay empty.
        workers: local processes (1: in this process; 0 or None: one per CPU).
        scheduler: a Dask scheduler address or Client (overrides ``workers``).
        progress: draw a progress bar on ``stream`` (stderr by default).
        stream: where the progress bar goes.
    """
    refused = sweep.validate(skip_invalid)
    every = sweep.tasks()
    tasks = [t for t in every if t.index not in refused]
    label = f"sweep {sweep.controller or ''} {'x'.join(map(str, sweep.shape))}".replace("  ", " ")
    bar = Progress(len(tasks), label, stream=stream, enabled=progress)
    t0 = time.perf_counter()
    try:
        done = run_parallel(
            run_task,
            tasks,
            workers=workers,
            scheduler=scheduler,
            progress=bar,
            note=lambda t: " ".join(f"{k}={v}" for k, v in t.grid.items()),
        )
    finally:
        bar.close()
    log.info("sweep: %d runs in %.1f s", len(done), time.perf_counter() - t0)
    by_index = {t.index: row for t, row in zip(tasks, done, strict=True)}
    rows = []
    for task in every:
        if task.index in refused:
            row = failed_row(task, refused[task.index])
            row.update(skipped=True, grid=dict(task.grid), index=list(task.index), settings=dict(task.settings))
            rows.append(row)
        else:
            rows.append(by_index[task.index])
    return rows


# --------------------------------------------------------------------------- outputs
def comparable(row: Mapping[str, Any]) -> dict[str, Any]:
    """A run object without the keys that depend on the machine (timings), for comparing backends."""
    return {k: v for k, v in row.items() if k not in TIMING_KEYS}


def write_json(rows: Sequence[Mapping[str, Any]], target: str | Path) -> None:
    """The run objects as a JSON list (``-``: stdout)."""
    text = json.dumps(list(rows), indent=2)
    if str(target) == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(target).write_text(text + "\n")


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


def metric_array(rows: Sequence[Mapping[str, Any]], shape: Sequence[int], key: str) -> np.ndarray:
    """The metric ``key`` of every row as an array of the grid's shape (NaN where missing)."""
    out = np.full(tuple(shape), np.nan)
    for row in rows:
        v = row.get(key)
        if v is None or row.get("skipped"):
            continue
        out[tuple(row["index"])] = float(v)
    return out


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    shape = tuple(len(a) for a in axes)
    written: list[Path] = []
    if len(axes) == 1:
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
            ax.set_xticks(x, [_label(v) for v in axes[0].values], rotation=45)
            ax.set_xlabel(axes[0].name)
            ax.set_title(name, fontsize=9)
            ax.grid(alpha=0.3)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        path = out_dir / "sweep_curves.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return [path]
    y_axis, x_axis = axes[0], axes[1]
    for rest in itertools.product(*(range(n) for n in shape[2:])):
        suffix = "".join(f"_{a.name}={_label(a.values[i])}" for a, i in zip(axes[2:], rest, strict=True))
        sub_title = ", ".join(f"{a.name} = {_label(a.values[i])}" for a, i in zip(axes[2:], rest, strict=True))
        cut = (slice(None), slice(None), *rest)
        arc = metric_array(rows, shape, "arc_deg")[cut]
        for stem, key, name, cmap in HEATMAPS:
            data = metric_array(rows, shape, key)[cut]
            fig, ax = plt.subplots(figsize=(1.1 * shape[1] + 2.6, 0.75 * shape[0] + 1.8))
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
            ax.set_xticks(range(shape[1]), [_label(v) for v in x_axis.values], rotation=45)
            ax.set_yticks(range(shape[0]), [_label(v) for v in y_axis.values])
            ax.set_xlabel(x_axis.name)
            ax.set_ylabel(y_axis.name)
            ax.set_title("\n".join(t for t in (title, sub_title, name) if t), fontsize=9)
            fig.tight_layout()
            path = out_dir / f"heatmap_{stem}{suffix}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    return written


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
            [_label(grid.get(a.name)) for a in axes]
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
