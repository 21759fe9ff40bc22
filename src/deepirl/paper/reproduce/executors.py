"""Running a sweep's pending cells: on this machine, or as Ray tasks.

An executor maps :func:`~deepirl.paper.reproduce.cells.run_cell_safely` over cells and hands each result
to a callback the moment it arrives; :func:`run_sweep` stores it there, so whatever finished is on
disk even if the sweep is stopped. Results are computed by the same function either way, so the
executor changes where a cell runs, never what it computes.

The local executor runs cells one after another, in this process or in ``workers`` processes pinned
to a core each. DeepIRL could batch the runs of one setting
under ``vmap`` (same-size worlds share every shape), but :func:`deepirl.fit` builds its jitted step
around one problem; docs/reproduce.md says what batching would need.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol, TextIO

from ... import runtime
from ...progress import StatusLine, duration, gauge, is_terminal
from .cells import run_cell_safely
from .presets import Cell
from .store import ResultStore
from ...errors import InputError

__all__ = ["Executor", "LocalExecutor", "RayExecutor", "Progress", "run_sweep", "SweepOutcome", "SweepInterrupted", "EXECUTORS"]

OnResult = Callable[[Cell, dict[str, Any]], None]


class Executor(Protocol):
    def run(self, cells: list[Cell], on_result: OnResult) -> None: ...


class Progress:
    """The sweep's progress on ``stream`` (stderr by default), after every finished cell.

    On a terminal: one line — done / total, failed, elapsed, estimated remaining — redrawn in place.
    Elsewhere (a log file, ``nohup``, CI): a line per finished cell, each flushed at once, with the
    same counts and the cell's id; at most one per ``interval`` seconds, except that a failed cell
    and the last cell always get theirs, so a log says what failed and that the sweep ended.
    ``bar`` forces either form (default: the bar exactly when ``stream`` is a terminal);
    ``enabled=False`` silences both. The estimate extrapolates from the cells of this session.
    """

    def __init__(
        self,
        total: int,
        *,
        already_done: int = 0,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        interval: float = 10.0,
        bar: bool | None = None,
    ):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = True if enabled is None else enabled
        self.bar = is_terminal(self.stream) if bar is None else bar
        self._out = StatusLine(self.stream)
        self.interval = interval
        self.total, self.done, self.failed = total, already_done, 0
        self._first = already_done  # the ETA extrapolates from the cells computed in this session
        self.start = time.perf_counter()
        self._last_line = -math.inf  # when the last log line was written (perf_counter)

    def _counts(self) -> tuple[str, str, str]:
        """``"12/66 cells, 1 failed"``, the elapsed time and the estimated remaining time."""
        elapsed = time.perf_counter() - self.start
        computed = self.done - self._first
        remaining = self.total - self.done
        eta = duration(elapsed / computed * remaining) if computed else "?"
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.done}/{self.total} cells{failed}", duration(elapsed), eta

    def line(self) -> str:
        """The terminal's bar line."""
        counts, elapsed, eta = self._counts()
        return f"{gauge(self.done, self.total)} {counts}  elapsed {elapsed}  remaining ~{eta}"

    def log_line(self, cell: Cell | None = None, error: str | None = None) -> str:
        """The line written off a terminal after ``cell`` finished (failed with ``error`` if given)."""
        counts, elapsed, eta = self._counts()
        if self.done >= self.total:
            status = f"{counts}, elapsed {elapsed}: all {self.total} cells run, the sweep is done"
        else:
            status = f"{counts}, elapsed {elapsed}, remaining ~{eta}"
        if cell is None:
            return f"deepirl reproduce: {status}"
        if error is None:
            return f"deepirl reproduce: {status}; finished {cell.id}"
        first_line = error.strip().splitlines()[0] if error.strip() else "(no message)"
        return f"deepirl reproduce: {status}; FAILED {cell.id}: {first_line}"

    def advance(self, failed: bool, cell: Cell | None = None, error: str | None = None) -> None:
        """Count one finished cell (``failed``: with ``error``) and show it."""
        self.done += 1
        self.failed += failed
        if not self.enabled:
            return
        if self.bar:
            self._draw()
            return
        now = time.perf_counter()
        # A line per cell would flood a log of many short cells; a failure and the end always show.
        if failed or self.done >= self.total or now - self._last_line >= self.interval:
            self._write(self.log_line(cell, (error or "") if failed else None))
            self._last_line = now

    def _write(self, text: str) -> None:
        self._out.print(text)  # flushed: a log read while the sweep runs (tail -f, CI) shows each line

    def _draw(self) -> None:
        self._out.redraw(self.line())

    def __enter__(self) -> Progress:
        if not self.enabled:
            return self
        if self.bar:
            self._draw()
        elif self.done >= self.total:
            self._write(f"deepirl reproduce: all {self.total} cells already done, none to compute")
        else:
            self._write(f"deepirl reproduce: {self.done}/{self.total} cells already done, "
                        f"{self.total - self.done} to compute")
        self._last_line = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.enabled and self.bar:
            self._out.end()


class LocalExecutor:
    """Cells on this machine: one after another in this process, or in ``workers`` processes at once.

    Each worker is a fresh (spawned) process computing one cell at a time, handed the next pending
    cell when it finishes one; results come back to this process, which stores them as they arrive.
    When the machine has a core per worker, each worker is pinned to its own core: a process on one
    core runs JAX's CPU pool with one thread beside its Python thread, the fastest arrangement for
    every method here (docs/performance.md), and two workers on two cores do not compete.
    """

    def __init__(self, workers: int = 1):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InputError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers

    def run(self, cells: list[Cell], on_result: OnResult) -> None:
        if self.workers == 1 or len(cells) <= 1:
            for cell in cells:
                on_result(cell, run_cell_safely(cell))
            return
        context = multiprocessing.get_context("spawn")  # fork would copy this process's JAX threads
        workers = min(self.workers, len(cells))
        cores = _cores_for(workers)
        free_cores = None
        if cores is not None:
            free_cores = context.Queue()
            for core in cores:
                free_cores.put(core)
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=context, initializer=_start_worker, initargs=(free_cores,)
        )
        futures: dict[Any, Cell] = {}
        handed: set[Any] = set()
        try:
            futures = {pool.submit(run_cell_safely, cell): cell for cell in cells}
            for future in as_completed(futures):
                handed.add(future)
                cell = futures[future]
                try:
                    result = future.result()
                except Exception as error:  # noqa: BLE001 - a lost worker fails its cell, not the sweep
                    result = _lost_worker_result(cell, error)
                on_result(cell, result)
        except KeyboardInterrupt:
            _store_running(futures, handed, on_result)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _store_running(futures: dict[Any, Cell], handed: set[Any], on_result: OnResult) -> None:
    """After an interrupt: cancel the cells not started and store those still running as they end.

    Shutting the pool down waits for the running cells in any case; storing what they return keeps
    that work. A cell that ends in an exception here (its worker was interrupted too, as Ctrl-C
    interrupts every process of the terminal) is not recorded: it stays pending, not failed. A
    second interrupt stops the storing; the pool's shutdown still waits for its running cells.
    """
    running = [future for future in futures if future not in handed and not future.cancel()]
    for future in as_completed(running):
        try:
            result = future.result()
        except BaseException:  # noqa: BLE001 - interrupted or lost: the cell stays pending
            continue
        on_result(futures[future], result)


def _cores_for(workers: int) -> list[int] | None:
    """One core per worker, or None where the machine has fewer cores or cannot pin processes."""
    if not runtime.can_set_threads() or workers > runtime.available_cores():
        return None
    return sorted(os.sched_getaffinity(0))[:workers]


def _start_worker(free_cores: Any) -> None:
    """A local worker's first step, before JAX starts: take a core of its own (if there are enough)."""
    if free_cores is not None:
        os.sched_setaffinity(0, {free_cores.get()})


def _lost_worker_result(cell: Cell, error: BaseException) -> dict[str, Any]:
    """The failed record of a cell whose worker died (killed, out of memory) before returning."""
    record = {"id": cell.id, "status": "failed", "cell": cell.as_dict(),
              "error": f"{type(error).__name__}: {error}", "traceback": "", "seconds": 0.0}
    return {"record": record, "arrays": {}}


class RayExecutor:
    """Each cell a Ray task; results are stored by this process as they arrive.

    ``address``: a running cluster (``"auto"``, ``"ray://host:10001"`` …), or None for a local
    Ray instance started here and shut down afterwards. ``workers``: at most this many tasks at
    once (a local instance gets that many CPUs); None lets Ray schedule one per CPU. Each task asks
    for ``cpus_per_task`` CPUs: XLA parallelises one fit over several cores itself.
    """

    def __init__(self, address: str | None = None, workers: int | None = None, cpus_per_task: float = 1.0):
        self.address, self.workers, self.cpus_per_task = address, workers, cpus_per_task

    def _init(self, ray: Any) -> bool:
        """Connect or start; True if this call started the instance (and so must stop it)."""
        if ray.is_initialized():
            return False
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address is None and self.workers is not None:
            options["num_cpus"] = self.workers * self.cpus_per_task
        with warnings.catch_warnings():
            # Ray starts its processes with fork + exec, which JAX's fork warning does not tell apart.
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            ray.init(address=self.address, **options)
        return True

    def run(self, cells: list[Cell], on_result: OnResult) -> None:
        try:
            import ray
        except ImportError:
            raise InputError("--executor ray needs Ray: pip install 'deepirl[ray]'") from None
        started = self._init(ray)
        try:
            task = ray.remote(num_cpus=self.cpus_per_task)(run_cell_safely)
            limit = self.workers or len(cells)
            queue = list(cells)
            in_flight: dict[Any, Cell] = {}
            while queue or in_flight:
                while queue and len(in_flight) < limit:
                    cell = queue.pop(0)
                    in_flight[task.remote(cell)] = cell
                ready, _ = ray.wait(list(in_flight), num_returns=1)
                cell = in_flight.pop(ready[0])
                on_result(cell, _fetch(ray, ready[0], cell))
        finally:
            if started:
                ray.shutdown()


def _fetch(ray: Any, ref: Any, cell: Cell) -> dict[str, Any]:
    """A task's result; a worker that died (killed, out of memory) is recorded as the cell's failure."""
    try:
        return ray.get(ref)
    except Exception as error:  # noqa: BLE001 - a lost worker fails its cell, not the sweep
        return _lost_worker_result(cell, error)


EXECUTORS = ("local", "ray")


class SweepOutcome:
    """What :func:`run_sweep` did: the cells it skipped (already done), computed and saw fail."""

    def __init__(self, skipped: list[Cell]):
        self.skipped = skipped
        self.computed: list[Cell] = []
        self.failed: list[tuple[Cell, str]] = []


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by an interrupt (Ctrl-C); :attr:`outcome` holds what it had stored by then.

    A ``KeyboardInterrupt``, so code that catches that keeps working. Every cell counted in the
    outcome is on disk: results are stored one at a time, each before the next is taken.
    """

    def __init__(self, outcome: SweepOutcome):
        super().__init__()
        self.outcome = outcome


def run_sweep(
    cells: Iterable[Cell],
    store: ResultStore,
    executor: Executor | None = None,
    *,
    progress: bool | None = None,
    stream: TextIO | None = None,
    interval: float = 10.0,
) -> SweepOutcome:
    """Compute every cell of ``cells`` that ``store`` has no finished result for, storing each on arrival.

    ``progress=False`` silences the progress output; otherwise it goes to ``stream`` (stderr): the
    bar on a terminal, else a line per finished cell, at most one per ``interval`` seconds
    (:class:`Progress`). An interrupt raises :class:`SweepInterrupted` with what was stored.
    """
    cells = list(dict.fromkeys(cells))
    pending = store.pending(cells)  # raises first if a stored result belongs to other settings
    pending_ids = {cell.id for cell in pending}
    outcome = SweepOutcome([cell for cell in cells if cell.id not in pending_ids])
    executor = LocalExecutor() if executor is None else executor
    with Progress(len(cells), already_done=len(outcome.skipped), enabled=progress, stream=stream, interval=interval) as bar:

        def on_result(cell: Cell, result: dict[str, Any]) -> None:
            store.write(cell, result)  # on disk before it is counted: a stop after this loses nothing
            record = result["record"]
            failed = record["status"] != "done"
            if failed:
                outcome.failed.append((cell, record.get("error", "")))
            else:
                outcome.computed.append(cell)
            bar.advance(failed, cell, record.get("error") if failed else None)

        try:
            executor.run(pending, on_result)
        except KeyboardInterrupt as interrupt:
            if isinstance(interrupt, SweepInterrupted):
                raise
            raise SweepInterrupted(outcome) from interrupt
    return outcome
