"""Where a sweep's cells run (``docs/design.md`` §6.4): a local pool of processes, or a Dask
distributed cluster. Both hand each finished cell's row to the sweep as it comes, re-run the
cell of a worker that died, and stop at once on Ctrl-C (KeyboardInterrupt goes through, the
cells still running abandoned: their rows were never written).

An engine is anything with ``run(cells, on_row)`` and ``describe()``; it raises EngineError when
it cannot run cells at all.
"""

from __future__ import annotations

import multiprocessing
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from radio_emulator.sweep.cell import failed_row, run_cell
from radio_emulator.sweep.study import Cell


class EngineError(RuntimeError):
    """An engine that cannot run cells at all (a scheduler out of reach)."""


WORKER_DEATHS = 3
"""A cell whose worker died this many times is recorded as failed (it may be what kills them);
Dask's own limit (``distributed.scheduler.allowed-failures``) plays this part on a cluster."""


class LocalPool:
    """``jobs`` worker processes on this machine (started fresh: ``spawn``), each running one
    cell at a time.

    A worker that dies (killed, out of memory) breaks the pool: the pool is started again and
    the cells that were running are run again, each at most :data:`WORKER_DEATHS` times.
    """

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.jobs = jobs
        self.restarts = 0
        """How many times a dead worker broke the pool."""

    def describe(self) -> str:
        return f"a local pool of {self.jobs} process{'es' if self.jobs > 1 else ''}"

    def run(self, cells: Sequence[Cell], on_row: Callable[[dict], None]) -> None:
        pending: deque[Cell] = deque(cells)
        deaths: Counter[str] = Counter()
        context = multiprocessing.get_context("spawn")
        while pending:
            pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=context)
            running: dict = {}
            finished = False
            try:
                while pending or running:
                    while pending and len(running) < self.jobs:
                        cell = pending.popleft()
                        running[pool.submit(run_cell, cell)] = cell
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    broken = False
                    for future in done:
                        cell = running.pop(future)
                        try:
                            row = future.result()
                        except BrokenProcessPool:
                            running[future] = cell  # it runs again
                            broken = True
                            continue
                        on_row(row)
                    if broken:
                        raise BrokenProcessPool("a worker process died")
                finished = True
            except BrokenProcessPool:
                self.restarts += 1
                for cell in sorted(running.values(), key=lambda c: c.index, reverse=True):
                    deaths[cell.key] += 1
                    if deaths[cell.key] >= WORKER_DEATHS:
                        on_row(failed_row(cell, f"its worker process died {WORKER_DEATHS} times"))
                    else:
                        pending.appendleft(cell)
            finally:
                if finished:
                    pool.shutdown(wait=True)
                else:
                    _abandon(pool)


def _abandon(pool: ProcessPoolExecutor) -> None:
    """Shut ``pool`` down without waiting for the cells still running: its workers are
    terminated (Python 3.14 has ``terminate_workers``; before it, the executor's own table of
    its processes)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


class DaskCluster:
    """The workers of a Dask distributed scheduler at ``address`` (``tcp://HOST:8786``).

    Each cell is one task (its key ``rfloc-cell-<cell key>``); the scheduler re-runs the task
    of a worker that died, and gives up on it (``KilledWorker``, the cell recorded as failed)
    after ``distributed.scheduler.allowed-failures`` deaths. The workers need rfloc installed
    (the same version, as each row records) and any study file's data at the same path.
    """

    def __init__(self, address: str, timeout_s: float = 30.0) -> None:
        try:
            import distributed  # noqa: F401
        except ImportError as exc:
            raise RuntimeError(
                "a Dask scheduler needs Dask distributed: pip install 'rfloc[sweep]'"
            ) from exc
        self.address = address
        self.timeout_s = timeout_s

    def describe(self) -> str:
        return f"the Dask scheduler at {self.address}"

    def run(self, cells: Sequence[Cell], on_row: Callable[[dict], None]) -> None:
        from distributed import Client, as_completed

        try:
            client = Client(self.address, timeout=self.timeout_s)
        except (OSError, TimeoutError) as exc:
            raise EngineError(f"cannot reach the Dask scheduler at {self.address}: {exc}") from exc
        with client:
            futures = {
                client.submit(run_cell, cell, key=f"rfloc-cell-{cell.key}", pure=False): cell
                for cell in cells
            }
            try:
                for future in as_completed(futures):
                    cell = futures.pop(future)
                    if future.status == "finished":
                        on_row(future.result())
                    else:
                        exc = future.exception()
                        on_row(failed_row(cell, f"{type(exc).__name__}: {exc}"))
                    future.release()
            finally:
                client.cancel(list(futures), force=True)
