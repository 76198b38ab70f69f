"""Run a list of RunSpecs on every core: batches of runs spread over a local engine's process pool.

Each worker process gets the :class:`railsim.simulator.Simulator` once (forked, or pickled
under other start methods), integrates whole batches and writes each finished run's Parquet
file itself (atomically, ``pipeline.storage.write_parquet_atomic``), so no run's columns cross
a process boundary. Runs are independent in the simulator, so the files do not depend on the
worker count or the batch size (a test compares them to 1e-9).

An unstable run stops the whole call by default; with ``set_aside`` the batch it was in is run again
run by run, its stable runs are written and the unstable ones are listed with the simulator's reason
(a 2,025-run fleet grid is not lost to one coach that leaves the model's range).
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.engines import LocalEngine
from pipeline.storage import write_parquet_atomic
from railsim import kernel, sensors
from railsim.simulator import SMALL_BATCH, SimulationError

_WORKER: dict = {}


def available_cores() -> int:
    """Cores this process may run on (the affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def plan_batches(n_runs: int, batch_size: int, workers: int) -> list[slice]:
    """Contiguous batches of at most ``batch_size`` runs, at least two per worker where runs allow.

    Smaller batches balance the load between workers; the compiled kernel runs at the same
    speed per run from about 32 runs per batch up.
    """
    if n_runs <= 0:
        return []
    if batch_size < 1 or workers < 1:
        raise ValueError(f"batch_size and workers must be >= 1, got {batch_size!r}, {workers!r}")
    per = n_runs if workers == 1 else -(-n_runs // (2 * workers))
    size = max(1, min(batch_size, per))
    return [slice(i, min(i + size, n_runs)) for i in range(0, n_runs, size)]


def _kernels(lone: bool) -> list:
    """The numba dispatchers a run needs (the one-run kernel where ``lone``)."""
    found = [kernel.rk4_chunk, kernel.track_inputs, kernel.fill_columns, sensors._decimate_rows,
             sensors._normal_noise_rows]
    return found + [kernel.rk4_chunk_one] if lone else found


def kernels_cached(lone: bool = False) -> bool:
    """Whether numba's cache holds an index for every kernel (False where it cannot tell)."""
    try:
        return all(os.path.exists(d._cache._cache_file._index_path) for d in _kernels(lone))
    except AttributeError:  # another numba's internals: treat as cached (compile in this process)
        return True


def _compile_part(simulator, warm, part: str) -> None:
    if part == "batch":
        simulator.simulate_batch([warm] * SMALL_BATCH, record=False)
    elif part == "lone":
        simulator.simulate_batch([warm], record=False)
    else:
        s = simulator.settings
        sensors.warm_kernels(1.0 / s.dt_s, s.output_rate_Hz, s.cutoff_Hz)


def compile_kernels_apart(simulator, warm, lone: bool = False) -> None:
    """Compile the kernels in forked children at once (the batch kernel in one, the sensors' loops in
    another, the one-run kernel in a third where ``lone``), each writing numba's cache; the caller then
    loads them from it.

    Two reasons (issue 11): the compiles run side by side (the batch kernel, ~5 CPU-s, is the longest), and
    the kernel runs 1.8x faster in a process that loaded it from the cache than in one that compiled it:
    compiling ``rk4_chunk`` first compiles ``_rhs`` on its own, and while that stand-alone ``_rhs`` is in
    the process, ``rk4_chunk``'s call binds to it instead of to the copy optimised inside ``rk4_chunk``'s
    module (loading ``_rhs`` before a cached ``rk4_chunk`` slows it the same way: 850 against 1,600
    sim-s per CPU-s, integration only, docs/simulator.md). A child that fails leaves the compile to the
    caller.
    """
    ctx = mp.get_context("fork")
    parts = ("batch", "sensors", "lone") if lone else ("batch", "sensors")
    procs = [ctx.Process(target=_compile_part, args=(simulator, warm, part), daemon=True) for part in parts]
    for p in procs:
        p.start()
    for p in procs:
        p.join()


def _init_worker(simulator, out_dir: str, code_version: str, set_aside: bool = False) -> None:
    _WORKER.update(simulator=simulator, out_dir=Path(out_dir), code_version=code_version, set_aside=set_aside)


def arrow_column(values) -> pa.Array:
    """One run column as an Arrow array, the array ``pa.array`` gives, without its pandas probe.

    ``pa.array`` of a numpy array imports pandas to ask whether it is a Series (~0.25 s of a lone
    run's ``adhesion simulate``); a 1-D numeric array in native byte order is wrapped as it is (the
    same values, NaN kept as a value as ``pa.array`` keeps it); anything else goes to ``pa.array``.
    """
    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "fiu" and a.dtype.isnative:
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])
    return pa.array(a)


def write_result(res, out_dir: Path, code_version: str) -> Path:
    """Write one :class:`railsim.simulator.RunResult` as ``<run_id>.parquet`` in ``out_dir``."""
    path = Path(out_dir) / f"{res.spec.run_id}.parquet"
    # straight from the column arrays (no DataFrame in between), floats byte-stream split (issue 11)
    table = pa.Table.from_arrays([arrow_column(v) for v in res.columns.values()], names=list(res.columns))
    write_parquet_atomic(table, path, dict(res.metadata, code_version=code_version), float_split=True)
    return path


def _run_batch(specs) -> tuple[list[str], list[tuple[str, str]]]:
    """Simulate and write one batch: (files written, [(run_id, reason) of the runs set aside])."""
    sim, out_dir, version = _WORKER["simulator"], _WORKER["out_dir"], _WORKER["code_version"]
    paths: list[str] = []

    def write(res) -> None:
        paths.append(str(write_result(res, out_dir, version)))

    try:
        sim.simulate_batch(specs, on_result=write)
        return paths, []
    except SimulationError as exc:
        if not _WORKER.get("set_aside"):
            raise
        if len(specs) == 1:
            return [], [(specs[0].run_id, str(exc))]
    paths.clear()
    rejected: list[tuple[str, str]] = []
    for spec in specs:  # which runs of the batch: each alone (the same files, runs are independent)
        try:
            sim.simulate_batch([spec], on_result=write)
        except SimulationError as exc:
            rejected.append((spec.run_id, str(exc)))
    return paths, rejected


def simulate_to_files(specs: list, simulator, out_dir: str | Path, code_version: str, workers: int,
                      on_batch=None, set_aside: list | None = None) -> list[Path]:
    """Simulate ``specs`` with ``workers`` processes and write one Parquet file per run.

    Parameters
    ----------
    specs : list of RunSpec
    simulator : railsim.simulator.Simulator
    out_dir : path
        Existing output folder.
    code_version : str
        Stored in every file's metadata.
    workers : int
        Worker processes; 1 runs in this process (no pool).
    on_batch : callable, optional
        Called with the number of runs of each finished batch (progress bars).
    set_aside : list, optional
        Given: an unstable run is appended to it as ``(run_id, reason)`` and the other runs are
        written; None: the first unstable run raises.

    Returns
    -------
    list of Path
        The files written, in the order of ``specs`` (without the runs set aside).

    Raises
    ------
    railsim.simulator.SimulationError
        Without ``set_aside``, from the first batch that goes unstable; batches still running are cancelled.
    """
    batches = [specs[b] for b in plan_batches(len(specs), simulator.settings.batch_size, workers)]
    by_id: dict[str, Path] = {}
    rejected: list[tuple[str, str]] = []
    keep = set_aside is not None
    fork = "fork" in mp.get_all_start_methods()
    lone = bool(batches) and min(len(b) for b in batches) < SMALL_BATCH
    warm = dataclasses.replace(specs[0], duration_s=10 * simulator.settings.dt_s) if specs else None
    if fork and any(len(b) >= SMALL_BATCH for b in batches) and not kernels_cached(lone):
        # an empty cache (a fresh clone) and batches for the batch kernel: compile in children, load here
        compile_kernels_apart(simulator, warm, lone)
    if workers == 1 or len(batches) <= 1:
        _init_worker(simulator, str(out_dir), code_version, keep)
        try:
            for batch in batches:
                paths, bad = _run_batch(batch)
                by_id.update((Path(p).stem, Path(p)) for p in paths)
                rejected += bad
                if on_batch is not None:
                    on_batch(len(batch))
        finally:
            _WORKER.clear()
    else:
        # Compile the kernels (or load them from numba's cache) here before forking, so that the
        # workers inherit them instead of each compiling its own copy (~15 CPU-s on a fresh clone):
        # the batch kernel, and the one-run kernel only where a batch is small enough to take it.
        # With an empty cache they were compiled in child processes above (compile_kernels_apart).
        ctx = "fork" if fork else None
        simulator.simulate_batch([warm] * SMALL_BATCH)
        if lone:
            simulator.simulate_batch([warm])
        with LocalEngine(min(workers, len(batches)), mp_context=ctx, setup=_init_worker,
                         setup_args=(simulator, str(out_dir), code_version, keep)) as engine:
            for i, (paths, bad) in engine.map_unordered(_run_batch, batches):
                by_id.update((Path(p).stem, Path(p)) for p in paths)
                rejected += bad
                if on_batch is not None:
                    on_batch(len(batches[i]))
    if keep:
        order = {s.run_id: i for i, s in enumerate(specs)}
        set_aside.extend(sorted(rejected, key=lambda r: order[r[0]]))
    return [by_id[s.run_id] for s in specs if s.run_id in by_id]
