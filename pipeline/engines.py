"""Execution engines: map a pure task function over partitions, locally or on Dask.

Both engines offer one interface, :meth:`Engine.map_unordered`, which yields
``(index, result)`` pairs as tasks finish. Scoring writes each partition's
output itself (atomically), so the order in which results arrive never changes
what ends up on disk; the caller re-orders by ``index`` where it matters.

- :class:`SerialEngine`: in this process (``n_workers=1``; tests, debugging).
- :class:`LocalEngine`: a process pool on this machine (the default).
- :class:`DaskEngine`: ``dask.distributed``; a running scheduler at ``ADDRESS``
  or a ``LocalCluster`` bound to 127.0.0.1 when none is given.

Every engine runs ``setup(*setup_args)`` once per worker before its first task (a
Dask worker plugin; a pool initializer), so workers keep what it loads (a model, a
featurizer's filters) between tasks. Local workers, and on Linux the workers of a
LocalCluster, are forked from this process: they inherit its imports and what it has
loaded, so one machine pays the start-up once, not once per worker.

The task function and its arguments must be picklable: module-level functions,
``functools.partial`` of them, and plain dataclasses. Scripts that start a
``LocalEngine`` or a ``DaskEngine`` with processes need an
``if __name__ == "__main__":`` guard (the workers re-import the main module).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import multiprocessing
import os
import signal
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterator, Sequence

from threadpoolctl import threadpool_limits

from pipeline.dask_probe import ProbeError, probe_scheduler

log = logging.getLogger(__name__)

ENGINES = ("local", "dask")


class EngineError(OSError):
    """An engine could not start or lost contact (e.g. unreachable scheduler)."""


class Engine:
    """Common interface: a context manager with :meth:`map_unordered`."""

    name = "engine"
    n_workers = 1

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Release workers (no-op by default)."""

    def release(self) -> None:
        """No more tasks will come: the engine may start giving its workers back (``close`` waits for that)."""

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Apply ``fn`` to every task; yield ``(index into tasks, result)`` as each finishes.

        An exception raised by ``fn`` is re-raised here (remaining tasks are
        cancelled where the engine allows).
        """
        raise NotImplementedError


class SerialEngine(Engine):
    """Run tasks one after the other in this process."""

    name = "serial"

    def map_unordered(self, fn, tasks):
        for i, task in enumerate(tasks):
            yield i, fn(task)


#: one thread per worker for the native thread pools (as dask's nanny does for its workers):
#: n_workers processes x n_cores BLAS/OpenMP threads each oversubscribes the machine.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel SIGKILL this process when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``).

    A pool worker whose parent was SIGKILLed otherwise blocks on its task pipe
    forever. If the parent died before the call, exit now. Elsewhere a no-op.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no usable libc
            log.debug("prctl(PR_SET_PDEATHSIG) unavailable; workers may outlive a killed parent")
    if os.getppid() != parent_pid:
        os._exit(1)


def _init_worker(parent_pid: int, setup: Callable | None = None, setup_args: tuple = ()) -> None:
    """Pool initializer: die with the parent, one native thread per worker process, then ``setup``."""
    die_with_parent(parent_pid)
    _limit_worker_threads()
    if setup is not None:
        setup(*setup_args)


def _limit_worker_threads() -> None:
    """One native thread per worker process (BLAS, OpenMP, torch)."""
    os.environ.update(THREAD_ENV)
    threadpool_limits(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


class LocalEngine(Engine):
    """A :class:`concurrent.futures.ProcessPoolExecutor` on this machine.

    At most ``2 * n_workers`` tasks are in flight, so a long task list never
    piles up pickled tasks (or results) in memory. Each worker runs native code
    (BLAS, OpenMP, torch) on one thread, dies with its parent, and runs
    ``setup(*setup_args)`` once when it starts (per-worker state, e.g. the simulator).
    """

    name = "local"

    def __init__(self, n_workers: int | None = None, mp_context: str | None = None,
                 setup: Callable | None = None, setup_args: tuple = ()):
        self.n_workers = max(1, int(n_workers or os.cpu_count() or 1))
        ctx = multiprocessing.get_context(mp_context) if mp_context else None
        # the death signal fires when the forking *thread* ends: map_unordered submits from the caller's
        # thread, which outlives the pool in every caller (score, featurize, simulate)
        self._pool = ProcessPoolExecutor(max_workers=self.n_workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(os.getpid(), setup, tuple(setup_args)))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def map_unordered(self, fn, tasks):
        pending: dict = {}
        todo = iter(enumerate(tasks))
        max_in_flight = 2 * self.n_workers

        def submit_more() -> None:
            while len(pending) < max_in_flight:
                try:
                    i, task = next(todo)
                except StopIteration:
                    return
                pending[self._pool.submit(fn, task)] = i

        submit_more()
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    yield i, fut.result()
                submit_more()
        finally:
            for fut in pending:
                fut.cancel()


#: settings of the LocalCluster this engine starts: the worker's statistical profiler samples every task
#: thread's stack each 10 ms for the dashboard (which is off), at a cost measured in CPU seconds per task;
#: no HTTP routes (prometheus, health, the dashboard's statics: nobody can see a private cluster's pages)
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                        "distributed.admin.system-monitor.interval": "2s",
                        "distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}

#: the HTTP server a scheduler starts even without a dashboard: on a free loopback port, not 8787 (a second
#: LocalCluster on the machine, e.g. two scoring calls at once, otherwise warns "Port 8787 is already in use")
LOCAL_HTTP_ADDRESS = "127.0.0.1:0"
#: how often a LocalCluster's nanny looks whether its forked worker has started [s] (distributed's 0.05 is
#: up to 50 ms of every call's start-up; the worker is up about 40 ms after the fork)
NANNY_POLL_S = 0.005


class DaskEngine(Engine):
    """``dask.distributed``: a scheduler at ``scheduler`` or a new ``LocalCluster``.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (``tcp://host:8786``). None starts a
        ``LocalCluster`` on 127.0.0.1 without a dashboard.
    n_workers : int or None
        Workers of the LocalCluster (ignored with ``scheduler``) [-].
    processes : bool
        LocalCluster workers as processes (True) or threads in this process.
    timeout_s : float
        How long to wait for the scheduler's handshake before giving up [s].
    worker_timeout_s : float or None
        How long to wait for at least one worker to join the scheduler [s]
        (default: ``timeout_s``).
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, n_workers: int | None = None,
                 processes: bool = True, timeout_s: float = 10.0, worker_timeout_s: float | None = None,
                 setup: Callable | None = None, setup_args: tuple = ()):
        try:
            import dask  # noqa: PLC0415 (lazy: dask only for --engine dask)
            from distributed import Client, LocalCluster  # noqa: PLC0415 (lazy: dask only for --engine dask)
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise EngineError(f"--engine dask needs dask.distributed: {exc}") from None
        self._cluster = None
        self._closer: threading.Thread | None = None
        self._close_error: BaseException | None = None
        if scheduler:
            try:  # distributed itself waits for ever on a silent peer and dies of MemoryError on junk
                probe_scheduler(scheduler, timeout_s)
            except ProbeError as exc:
                raise EngineError(str(exc)) from None
            try:
                self._client = Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise EngineError(
                    f"Dask scheduler {scheduler!r} unreachable within {timeout_s:g} s: {exc}") from None
            wait_s = timeout_s if worker_timeout_s is None else worker_timeout_s
            try:
                self._client.wait_for_workers(1, timeout=wait_s)
            except (TimeoutError, OSError):
                self._client.close()
                raise EngineError(f"Dask scheduler {scheduler!r}: no worker joined within {wait_s:g} s "
                                  f"(start workers with: dask worker {scheduler})") from None
            workers = self._client.scheduler_info().get("workers", {})
            self.n_workers = max(1, len(workers))
            self.n_slots = max(self.n_workers, sum(int(w.get("nthreads", 1)) for w in workers.values()))
        else:
            self.n_workers = self.n_slots = max(1, int(n_workers or os.cpu_count() or 1))
            # distributed logs at INFO (~80 lines a call) through the root logger's handler when there is one
            # (pipeline.cli's): LocalCluster's silence_logs only quiets distributed's own handlers
            dlog = logging.getLogger("distributed")
            self._log_level = dlog.level
            if logging.getLogger().getEffectiveLevel() >= logging.WARNING:
                dlog.setLevel(max(logging.WARNING, dlog.level))
            # Forked, not spawned (distributed's default): a spawned worker imports pandas, scipy, torch
            # and the pipeline again (~4 s each, the two at once on two cores) before its first task.
            method = "fork" if processes and sys.platform.startswith("linux") else None
            # the setup plugin goes with each worker's arguments: it runs as the worker starts, before it
            # registers, instead of in a round trip (register_plugin) after every worker has joined
            plugins = (_setup_plugin(setup, tuple(setup_args), processes),) if setup is not None else ()
            with dask.config.set({**LOCAL_CLUSTER_CONFIG,
                                  **({"distributed.worker.multiprocessing-method": method} if method else {})}):
                self._cluster = LocalCluster(
                    n_workers=self.n_workers, threads_per_worker=1, processes=processes,
                    host="127.0.0.1", protocol="tcp", dashboard_address=None,
                    scheduler_kwargs={"dashboard_address": LOCAL_HTTP_ADDRESS},
                    worker_class=_nanny_class() if processes else None, plugins=plugins,
                    silence_logs=logging.WARNING,
                )
            self._client = Client(self._cluster, set_as_default=False)
        if setup is not None and scheduler:  # once per worker, now and on every worker that joins later
            self._client.register_plugin(_setup_plugin(setup, tuple(setup_args), True))
        _OPEN_DASK.add(id(self))

    def release(self) -> None:
        # close client and cluster in the background (0.04-0.08 s) while the caller merges its outputs
        if self._closer is None:
            self._closer = threading.Thread(target=self._shut_down, name="dask-engine-close", daemon=True)
            self._closer.start()

    def _shut_down(self) -> None:
        try:
            self._client.close()
            if self._cluster is not None:
                self._cluster.close()
        except BaseException as exc:  # noqa: BLE001 (re-raised by close, in the caller's thread)
            self._close_error = exc

    def close(self) -> None:
        self.release()
        self._closer.join()
        if self._cluster is not None:
            logging.getLogger("distributed").setLevel(self._log_level)
        if self._close_error is not None:
            raise self._close_error
        if id(self) in _OPEN_DASK:
            _OPEN_DASK.discard(id(self))
            _CLOSED_DASK[0] += 1

    def map_unordered(self, fn, tasks):
        from distributed import as_completed  # noqa: PLC0415 (lazy: dask only for --engine dask)

        tasks = list(tasks)
        # A few Dask tasks of several of ours each, long first and single ones at the end: every Dask task
        # costs round trips (client -> scheduler -> worker, the result gathered back through the scheduler),
        # ~8 ms each on a LocalCluster; the short ones at the end keep the workers finishing together.
        chunks = guided_chunks(len(tasks), self.n_slots)
        # pure=False: a task is cheap to describe but its side effect (the
        # partition file) must happen even for identical arguments.
        futures = self._client.map(functools.partial(_run_chunk, fn), [[tasks[i] for i in c] for c in chunks],
                                   pure=False)
        index = {f.key: c for f, c in zip(futures, chunks)}
        try:
            for fut in as_completed(futures, loop=self._client.loop):
                yield from zip(index[fut.key], fut.result())
        finally:
            for fut in futures:
                if not fut.done():
                    fut.cancel()


#: partitions per Dask task at most: a lost worker redoes at most this many, the progress bar moves at least this
#: often, and the ~8 ms of round trips a Dask task costs are spread over as many (guided_chunks)
MAX_CHUNK = 16

#: ids of the DaskEngines of this process not yet closed, and how many were closed (:func:`dask_engines_closed`)
_OPEN_DASK: set[int] = set()
_CLOSED_DASK = [0]


def dask_engines_closed() -> bool:
    """Whether this process started a DaskEngine and closed every one it started: then distributed has nothing
    left to do at exit (clients closed, a LocalCluster's workers stopped and joined), so ``pipeline.cli`` may end
    the process at once. False when distributed was used some other way (its atexit hooks must run)."""
    return _CLOSED_DASK[0] > 0 and not _OPEN_DASK


def guided_chunks(n: int, n_slots: int, max_size: int = MAX_CHUNK) -> list[range]:
    """``range(n)`` cut into consecutive chunks for ``n_slots`` workers: the first ``1 / (2 n_slots)`` of what is
    left (at most ``max_size``), and so on, down to single items (guided scheduling: few chunks, the last short).

    >>> [len(c) for c in guided_chunks(53, 2)]
    [13, 10, 7, 5, 4, 3, 2, 2, 1, 1, 1, 1, 1, 1, 1]
    """
    out, start = [], 0
    while start < n:
        size = max(1, min(max_size, (n - start) // (2 * max(1, n_slots))))
        out.append(range(start, start + size))
        start += size
    return out


def _run_chunk(fn: Callable, tasks: list) -> list:
    """One Dask task: ``fn`` over several of ours, in order (the first error stops the chunk)."""
    return [fn(task) for task in tasks]


def _nanny_class():
    """distributed's Nanny, looking every :data:`NANNY_POLL_S` for its worker's start (a private attribute:
    if distributed renames it, the nanny polls at its own pace again, nothing else changes)."""
    from distributed import Nanny  # noqa: PLC0415 (lazy: dask only for --engine dask)

    return type("PipelineNanny", (Nanny,), {"_init_msg_interval": NANNY_POLL_S})


def _setup_plugin(fn: Callable, args: tuple, limit_threads: bool):
    """A Dask worker plugin that runs ``fn(*args)`` once per worker (pickled by value by distributed)."""
    from distributed import WorkerPlugin  # noqa: PLC0415 (lazy: dask only for --engine dask)

    class SetupPlugin(WorkerPlugin):
        name = "pipeline-engine-setup"

        def setup(self, worker) -> None:
            if limit_threads:  # a worker process: one native thread, as the local engine's workers
                _limit_worker_threads()
            fn(*args)

    return SetupPlugin()


def make_engine(name: str, n_workers: int | None = None, scheduler: str | None = None,
                timeout_s: float = 10.0, processes: bool = True,
                setup: Callable | None = None, setup_args: tuple = ()) -> Engine:
    """Engine by name (``local`` or ``dask``); ``local`` with one worker runs serially.

    ``setup(*setup_args)`` runs once in each worker before its first task (in this process for serial).
    """
    if name == "local":
        if scheduler:
            raise ValueError("--scheduler only applies to --engine dask")
        if n_workers is not None and n_workers <= 1:
            if setup is not None:
                setup(*setup_args)
            return SerialEngine()
        return LocalEngine(n_workers, setup=setup, setup_args=setup_args)
    if name == "dask":
        return DaskEngine(scheduler=scheduler, n_workers=n_workers, processes=processes, timeout_s=timeout_s,
                          setup=setup, setup_args=setup_args)
    raise ValueError(f"unknown engine {name!r}: expected one of {', '.join(ENGINES)}")


__all__ = ["Engine", "SerialEngine", "LocalEngine", "DaskEngine", "EngineError", "make_engine", "ENGINES",
           "guided_chunks", "dask_engines_closed"]
