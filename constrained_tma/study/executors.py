"""Where a sweep's batches run: in-process, a local process pool, or Dask, behind one interface.

Every executor maps a function over items and yields the results as they finish, in any
order; the sweep engine writes each result as it arrives, so the order never reaches the
table. Workers are long-lived (the pool's processes, Dask's workers) and reused across
batches and across sweeps run through one executor, so each worker builds its solvers once
(the solver registry keeps one instance per process, e.g. one IPOPT build).

Every task runs its BLAS (OpenBLAS, through NumPy and SciPy) on one thread
(``threadpoolctl.threadpool_limits(1)``: in a pool process and a Dask worker process for good,
in this process while the serial executor or an in-process Dask cluster runs): the parallelism
is the processes', and every executor computes the same numbers (multi-threaded BLAS sums in
another order, and a borderline solve can then end otherwise). A BLAS call of any
size, even a 200 x 4 product, otherwise wakes the library's thread team, whose threads then spin
on the other cores: with 2 workers on 2 cores the small algebra of every row (a Result's
certificate and covariance) took CPU from the other worker's solves, and the ``crlb`` sweep of
ipopt, gauss-newton and sqp-soc took 29.6 s against 9.7 s with one BLAS thread per worker
(``ctma sweep crlb --solver ipopt,gauss-newton,sqp-soc``, issue 25, measured once each).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator

from threadpoolctl import threadpool_limits

__all__ = ["DaskExecutor", "Executor", "ExecutorError", "ProcessExecutor", "SerialExecutor", "drive", "make_executor"]

DEFAULT_DASK_TIMEOUT_S = 5.0
PARENT_POLL_S = 1.0  # how often a pool process checks that its parent is still alive


class ExecutorError(ValueError):
    """An executor that cannot be set up (bad worker count, unreachable Dask scheduler)."""


def cores() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _worker_count(workers: int | None) -> int:
    """``workers``, default the number of cores; refuses anything but a positive integer."""
    workers = cores() if workers is None else workers
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ExecutorError(f"workers must be a positive integer, got {workers!r}")
    return workers


class Executor:
    """Runs ``fn`` over items; subclasses set ``workers`` and implement :meth:`map_unordered`."""

    workers: int = 1

    def map_unordered(self, fn: Callable, items: Iterable) -> Iterator:
        """Yield ``fn(item)`` for every item, as each finishes."""
        raise NotImplementedError

    def describe(self) -> str:
        return type(self).__name__

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, in order."""

    def map_unordered(self, fn, items):
        with threadpool_limits(1):      # one BLAS thread, as in a pool process (module docstring)
            for item in items:
                yield fn(item)

    def describe(self) -> str:
        return "in-process"


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_worker(parent: int) -> None:
    """Set up a pool process: ignore Ctrl-C, and exit when the parent is gone.

    Ctrl-C goes to the whole process group; the parent handles it (ends the workers, keeps
    the saved parts), so the workers need not each print a traceback. A parent killed outright
    (SIGKILL) cannot end its workers, and they would wait on the task queue forever: each
    watches its parent and exits once it has been reparented.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threadpool_limits(1)        # one BLAS thread per process (module docstring)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()


def _compile_here_first() -> None:
    """The Gauss-Newton loop, compiled (or loaded from numba's cache) before workers are
    spawned, so that they load it instead of each compiling it on a machine's first run. A
    failure to compile is a fault of the package, and raises here (there is no other loop)."""
    from ..solvers.gauss_newton import solver as gauss_newton

    gauss_newton.warm_up()


class ProcessExecutor(Executor):
    """A local pool of ``workers`` processes (default: the number of cores).

    The pool starts on first use and lives until :meth:`close`: its processes serve every
    batch of every sweep run through it. Processes are spawned, not forked, so a parent
    holding threads (Dask, tqdm's monitor) or solver state cannot leave a worker inconsistent.
    """

    def __init__(self, workers: int | None = None):
        self.workers = _worker_count(workers)
        self._pool = None

    def _ensure_pool(self):
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            _compile_here_first()

            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                             initargs=(os.getpid(),), mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def map_unordered(self, fn, items):
        from concurrent.futures import as_completed

        pool = self._ensure_pool()
        futures = [pool.submit(fn, item) for item in items]
        finished = False
        try:
            for future in as_completed(futures):
                yield future.result()
            finished = True
        finally:
            if not finished:  # interrupted or failed: drop the queue, do not wait for the batches in flight
                self._terminate()

    def _terminate(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # Python 3.14 has terminate_workers(); before it, end the pool's own processes by id.
        if hasattr(pool, "terminate_workers"):
            pool.terminate_workers()
            return
        # Futures are left uncancelled: the pool marks them broken itself (Python 3.11 raises
        # InvalidStateError in its manager thread for a cancelled one).
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=False)

    def describe(self) -> str:
        return f"process pool ({self.workers} workers)"

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class _OneBlasThread:
    """``fn`` run with one BLAS thread in the process that runs it (a Dask worker), for good."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, item):
        threadpool_limits(1)
        return self.fn(item)


class DaskExecutor(Executor):
    """Dask distributed: ``address`` of a running scheduler, or ``"local"`` for a LocalCluster.

    A LocalCluster gets ``workers`` single-threaded workers (default: the number of cores);
    ``processes=False`` keeps them as threads of this process (handy in tests). Connecting
    to an address gives up after ``timeout`` seconds with :class:`ExecutorError`.
    """

    def __init__(self, address: str = "local", workers: int | None = None, processes: bool = True,
                 timeout: float = DEFAULT_DASK_TIMEOUT_S):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ImportError("the Dask executor requires that the optional package `distributed` is "
                              'installed: pip install "constrained-tma[dask]"') from None
        self.address = address
        self._cluster = None
        self._processes = processes
        if address == "local":
            self._cluster = LocalCluster(n_workers=_worker_count(workers), threads_per_worker=1, processes=processes,
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(address, timeout=f"{timeout}s")
            except (OSError, ValueError) as exc:  # timeout or refused (OSError), a malformed address
                detail = " ".join(str(exc).split()) or type(exc).__name__
                raise ExecutorError(f"cannot reach the Dask scheduler at {address!r} "
                                    f"within {timeout:g} s: {detail}") from None
        self.workers = max(1, sum(self._client.nthreads().values()))

    def map_unordered(self, fn, items):
        from distributed import as_completed

        # pure=False: every batch is a fresh task, never deduplicated by argument hashing. One BLAS
        # thread (module docstring): set in each worker process by the task, or here for the
        # duration when the workers are threads of this process.
        in_process = self._cluster is not None and not self._processes
        futures = self._client.map(fn if in_process else _OneBlasThread(fn), list(items), pure=False)
        limits = threadpool_limits(1) if in_process else None
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            self._client.cancel(futures)
            if limits is not None:
                limits.restore_original_limits()

    def describe(self) -> str:
        where = "LocalCluster" if self._cluster is not None else self.address
        return f"dask ({where}, {self.workers} threads)"

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(workers: int | None = None, dask: str | None = None,
                  timeout: float = DEFAULT_DASK_TIMEOUT_S) -> Executor:
    """The executor for the CLI's ``--workers N`` / ``--dask ADDRESS`` (``--dask local``).

    One worker runs in-process (a pool of one would only add overhead).
    """
    if dask is not None:
        return DaskExecutor(dask, workers=workers, timeout=timeout)
    workers = _worker_count(workers)
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)


def drive(executor: Executor, fn: Callable, batches, write: Callable, *, total: int, initial: int, desc: str,
          progress: bool | None = None, count: Callable = len, unit: str = "task") -> None:
    """Run ``fn`` over ``batches`` on ``executor``, handing each batch's rows to ``write`` as it
    finishes, with a tqdm bar (``total`` of ``count(rows)`` units, ``initial`` of them done before;
    shown on stderr when it is a terminal unless ``progress`` says otherwise)."""
    import sys

    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    with tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not show, dynamic_ncols=True,
              file=sys.stderr) as bar:
        for rows in executor.map_unordered(fn, batches):
            write(rows)
            bar.update(count(rows))
