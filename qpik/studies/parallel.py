"""One parallel executor for the studies: tasks in, results out, in task order.

:func:`run_tasks` computes ``fn(task)`` for every task, in this process, on local worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`, spawned clean) or on a Dask distributed cluster. It
knows tasks and results only, not what a task does:

- a task whose call raises (or whose worker process dies) gets the result ``failure(task, message)``,
  so one bad task never loses the others;
- Ctrl-C (SIGINT, to the process or to its process group) stops the batch within a moment: the queued
  tasks are cancelled, the running ones stopped (local workers are terminated; Dask futures
  cancelled), and the results that finished are returned with ``partial`` set;
- a tqdm bar advances once per finished task (on a terminal only).

The workers ignore SIGINT: only the caller decides what an interrupt stops.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from qpik.exceptions import InputError
from qpik.progress import progress_bar

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Batch(Generic[R]):
    """The results of :func:`run_tasks`.

    Attributes:
        results: one per task, in task order; None for the tasks that did not finish.
        finished: which tasks finished (with a result or a failure).
        partial: the batch was interrupted before every task finished.
    """

    results: tuple[R | None, ...]
    finished: tuple[bool, ...]
    partial: bool = False

    @property
    def done(self) -> int:
        """Number of tasks that finished."""
        return sum(self.finished)


def dask_client(address: str, timeout: str = "10s") -> Any:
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


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C and a hang-up (sent to the whole process group) are the caller's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while worker processes are started (they inherit it), when on the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _message(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


class _Collector(Generic[T, R]):
    """Results in task order, the failures turned into results, the progress bar advanced."""

    def __init__(
        self,
        tasks: Sequence[T],
        failure: Callable[[T, str], R],
        bar: Any,
        describe: Callable[[T], str] | None,
    ):
        self.tasks, self.failure, self.bar, self.describe = tasks, failure, bar, describe
        self.results: list[R | None] = [None] * len(tasks)
        self.finished = [False] * len(tasks)

    def done(self, i: int, value: R) -> None:
        """Task ``i`` finished with ``value``."""
        self.results[i] = value
        self.finished[i] = True
        if self.describe is not None:
            self.bar.set_postfix_str(self.describe(self.tasks[i]), refresh=False)
        self.bar.update(1)

    def failed(self, i: int, message: str) -> None:
        """Task ``i`` raised: its result is the failure result of its message."""
        log.warning("task %d failed: %s", i, message)
        self.done(i, self.failure(self.tasks[i], message))

    def batch(self, partial: bool) -> Batch[R]:
        """The results so far (``partial``: the batch was interrupted)."""
        return Batch(tuple(self.results), tuple(self.finished), partial)


def run_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    failure: Callable[[T, str], R],
    workers: int | None = 1,
    scheduler: Any = None,
    progress: bool = False,
    label: str = "",
    describe: Callable[[T], str] | None = None,
) -> Batch[R]:
    """``[fn(t) for t in tasks]``, in task order, computed in parallel and interruptible.

    Args:
        fn: a module-level function (it is pickled to the workers).
        tasks: picklable arguments, one per call.
        failure: the result of a task whose call raised, from the task and the error's message.
        workers: local worker processes (1: in this process; 0 or None: one per CPU).
        scheduler: a Dask scheduler address (or a ``dask.distributed.Client``); when given, the calls
            run on that cluster and ``workers`` is ignored.
        progress: show a progress bar on stderr (on a terminal only).
        label: the bar's text.
        describe: text shown beside the bar for a finished task.

    Returns:
        The batch; ``partial`` when Ctrl-C stopped it.
    """
    n = resolve_workers(workers)
    bar = progress_bar(len(tasks), label, enabled=progress)
    collect: _Collector[T, R] = _Collector(tasks, failure, bar, describe)
    try:
        if not tasks:
            return collect.batch(False)
        if scheduler is not None:
            return _run_dask(fn, tasks, scheduler, collect)
        if n == 1 or len(tasks) == 1:
            return _run_here(fn, tasks, collect)
        return _run_processes(fn, tasks, min(n, len(tasks)), collect)
    finally:
        bar.close()


def _run_here(fn: Callable[[T], R], tasks: Sequence[T], collect: _Collector[T, R]) -> Batch[R]:
    for i, task in enumerate(tasks):
        try:
            value = fn(task)
        except KeyboardInterrupt:
            log.warning("interrupted: %d of %d tasks finished", sum(collect.finished), len(tasks))
            return collect.batch(True)
        except Exception as err:  # one task must not lose the others
            collect.failed(i, _message(err))
        else:
            collect.done(i, value)
    return collect.batch(False)


def _run_processes(fn: Callable[[T], R], tasks: Sequence[T], n: int, collect: _Collector[T, R]) -> Batch[R]:
    # spawn: workers start clean (no forked threads or locks from the parent, e.g. a Dask client)
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=n, mp_context=context, initializer=_ignore_sigint)
    pending: dict[Future[R], int] = {}
    try:
        with _sigint_ignored():
            pending = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        while pending:
            finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in finished:
                i = pending.pop(fut)
                err = fut.exception()
                if err is None:
                    collect.done(i, fut.result())
                else:
                    collect.failed(i, _message(err))
    except KeyboardInterrupt:
        log.warning("interrupted: %d of %d tasks finished, the rest cancelled", sum(collect.finished), len(tasks))
        _stop_pool(pool)
        return collect.batch(True)
    pool.shutdown(wait=True)
    return collect.batch(False)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued calls and terminate the workers (the running calls are lost), then wait for the
    executor's own thread, which releases its queues (no semaphore left for the resource tracker)."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(timeout=2)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=1)
    with contextlib.suppress(Exception):
        pool.shutdown(wait=True)


def _run_dask(fn: Callable[[T], R], tasks: Sequence[T], scheduler: Any, collect: _Collector[T, R]) -> Batch[R]:
    client = scheduler if hasattr(scheduler, "map") and hasattr(scheduler, "gather") else dask_client(scheduler)
    from dask.distributed import as_completed as dask_completed  # installed: dask_client said so

    own = client is not scheduler
    futures = []
    try:
        futures = client.map(fn, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in dask_completed(futures):
            i = index[fut.key]
            if fut.status == "error":
                collect.failed(i, _message(fut.exception()))
            else:
                collect.done(i, fut.result())
    except KeyboardInterrupt:
        log.warning("interrupted: %d of %d tasks finished, the rest cancelled", sum(collect.finished), len(tasks))
        with contextlib.suppress(Exception):
            client.cancel(futures)
        return collect.batch(True)
    finally:
        if own:
            client.close()
    return collect.batch(False)
