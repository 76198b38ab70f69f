"""Benchmark of the simulator: compiled kernel against the numpy path, both against solve_ivp (RK45).

Prints simulated seconds per CPU second (= per core: one process, one thread) and per wall
second, for the default grid (configs/simulate.yaml) as one batch (integration only, then with
recording, sensors and 100 Hz output) and for a lone run, on both engines in the same run with
the ratio numba / numpy, and the ratio against solve_ivp at matched accuracy. Also, with --rms-table, the RMS table of docs/simulator.md (paper sec. II-C).

Issue 11 goals, each against today's numpy path (or the old write route) in the same run, and absolute:
start-up (``adhesion simulate --help``), a lone 60 s and 600 s run through the command line (wall,
start-up included), the run-file write (DataFrame + dictionary encoding against the arrays +
byte-stream split), and with --stage the ``simulate`` stage on the default grid (every core), first with
an empty numba cache (a fresh clone's first call), then with the checkout's cache.

    .venv/bin/python bench/simulate.py [--duration-s 5] [--rms-table] [--no-cli] [--stage]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pipeline.config import load_config  # noqa: E402
from pipeline.stages.simulate import DEFAULT_GRID, GridConfig, build_simulator, grid_specs  # noqa: E402
from railsim.dynamics import N_STATES, CreepInputs  # noqa: E402
from railsim.scenarios import AdhesionProfile  # noqa: E402
from pipeline.sim_pool import write_result  # noqa: E402
from pipeline.storage import write_parquet_atomic  # noqa: E402
from railsim.simulator import RunSpec, Simulator  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def engine(sim, name):
    """``sim`` with ``settings.engine = name`` (numpy: the reference path; numba: the compiled kernel)."""
    return Simulator(sim.vehicle, sim.levels, dataclasses.replace(sim.settings, engine=name), sim.suite,
                     sim.track_spec)


def with_duration(specs, duration_s):
    return [dataclasses.replace(s, duration_s=duration_s) for s in specs]


def single_run_ode(sim, spec):
    """``f(t, x)`` for solve_ivp: the model's RHS with the run's track and adhesion inputs."""
    track = sim.alignment(spec)
    lev = sim.levels[int(spec.profile.level)]
    inp = CreepInputs(np.array([spec.speed_m_s]),
                      *(np.full((4, 1), getattr(lev, k)) for k in ("mu0", "kA", "kS", "A", "B_s_m")))
    offsets = sim.offsets_m
    x0 = sim.settings.start_distance_m

    def y_track(t):
        return track.at(x0 + spec.speed_m_s * t - offsets)

    return lambda t, x: sim.model.rhs(t, x, y_track, lambda t: inp)


def accuracy_match(sim, spec, t_end_s):
    """RK4 at the simulator's step against a tight DOP853 reference; RK45 rtol giving the same error."""
    from scipy.integrate import solve_ivp

    f = single_run_ode(sim, spec)
    x0 = np.zeros(N_STATES)
    ref = solve_ivp(f, (0, t_end_s), x0, method="DOP853", rtol=1e-11, atol=1e-14).y[:, -1]
    s0 = dataclasses.replace(spec, duration_s=t_end_s)
    sim0 = Simulator(sim.vehicle, sim.levels, dataclasses.replace(sim.settings, settle_s=0.0), sim.suite,
                     sim.track_spec)
    (x_rk4, w_rk4, c_rk4) = timed(lambda: sim0.simulate_batch([s0], record=False)[:, 0])
    scale = np.abs(ref[6:10]).max()
    err_rk4 = np.abs(x_rk4[6:10] - ref[6:10]).max() / scale
    rows = []
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
        sol, w, c = timed(lambda: solve_ivp(f, (0, t_end_s), x0, method="RK45", rtol=rtol, atol=rtol * 1e-3))
        err = np.abs(sol.y[6:10, -1] - ref[6:10]).max() / scale
        rows.append((rtol, err, w, c, sol.nfev))
        if err <= err_rk4:
            break
    return err_rk4, w_rk4, c_rk4, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=5.0, help="simulated time per run [s]")
    ap.add_argument("--ivp-s", type=float, default=1.0, help="simulated time for the solve_ivp comparison [s]")
    ap.add_argument("--rms-table", action="store_true", help="also print the RMS table of docs/simulator.md (paper sec. II-C) (slow)")
    ap.add_argument("--lone-s", type=float, default=60.0, help="recorded time of the lone run [s]")
    ap.add_argument("--no-cli", action="store_true", help="skip the command-line timings (start-up, lone runs)")
    ap.add_argument("--stage", action="store_true", help="also time the simulate stage on the default grid (~1 min)")
    args = ap.parse_args(argv)
    sim = build_simulator()
    sims = {eng: engine(sim, eng) for eng in ("numpy", "numba")}
    settle = sim.settings.settle_s
    grid = grid_specs(load_config(GridConfig, DEFAULT_GRID))
    print(f"simulator: RK4 h = {sim.settings.dt_s * 1e3:g} ms, settle {settle} s; "
          f"{os.cpu_count()} CPUs on the machine (shared: numbers are noisy under contention); "
          f"load average {os.getloadavg()[0]:.2f} at the start")
    sims["numba"].simulate_batch(with_duration(grid[:2], 0.1))  # compile (or load the cache) outside the timings

    sim_s1 = args.duration_s + settle
    batch = with_duration(grid, args.duration_s)
    rate = {}
    for eng, s in sims.items():
        _, wb, cb = timed(lambda: s.simulate_batch(batch, record=False))
        rate[eng, "int"] = len(batch) * sim_s1 / cb
        print(f"[{eng:5s}] default grid ({len(batch)} runs) as one batch, integrate only: "
              f"{rate[eng, 'int']:8.1f} sim-s per CPU-s ({len(batch) * sim_s1 / wb:8.1f} per wall-s)")
    print(f"  ratio numba / numpy, integrate only: {rate['numba', 'int'] / rate['numpy', 'int']:6.1f}x")
    rec = batch[:128]
    for eng, s in sims.items():
        _, wr, cr = timed(lambda: s.simulate_batch(rec, record=True))
        rate[eng, "rec"] = len(rec) * sim_s1 / cr
        print(f"[{eng:5s}] {len(rec)} runs with recording, sensors and 100 Hz output: {rate[eng, 'rec']:8.1f} "
              f"sim-s per CPU-s ({len(rec) * sim_s1 / wr:8.1f} per wall-s)")
    print(f"  ratio numba / numpy, with recording: {rate['numba', 'rec'] / rate['numpy', 'rec']:6.1f}x")
    full_grid_s = len(grid) * (grid[0].duration_s + settle) / rate["numba", "rec"]
    print(f"  -> the default grid ({len(grid)} runs x {grid[0].duration_s:g} s) would take about "
          f"{full_grid_s:.0f} CPU-s in the simulator (without writing files)")

    for eng, dur in (("numpy", min(args.lone_s, 10.0)), ("numba", args.lone_s)):
        lone = with_duration(grid[:1], dur)
        _, wl, cl = timed(lambda: sims[eng].simulate(lone))
        rate[eng, "lone"] = (dur + settle) / cl
        print(f"[{eng:5s}] lone run of {dur:g} s, recorded and measured: {rate[eng, 'lone']:8.1f} sim-s per CPU-s "
              f"({wl:.2f} s wall)")
    print(f"  ratio numba / numpy, lone run: {rate['numba', 'lone'] / rate['numpy', 'lone']:6.1f}x")

    spec = RunSpec("ivp", 200 / 3.6, args.ivp_s, AdhesionProfile.constant("dry"), track_seed=1001)
    err_rk4, w_rk4, c_rk4, rows = accuracy_match(sims["numpy"], spec, args.ivp_s)
    print(f"accuracy match over {args.ivp_s:g} s (error of wheelset lateral displacement vs DOP853 rtol 1e-11):")
    print(f"  RK4 h = 1 ms (simulator, 1 run): rel. error {err_rk4:.2e}, {c_rk4:.3f} CPU-s")
    for rtol, err, w, c, nfev in rows:
        print(f"  solve_ivp RK45 rtol {rtol:.0e}: rel. error {err:.2e}, {c:.3f} CPU-s, {nfev} RHS evaluations")
    c_ivp = rows[-1][3]
    print(f"ratio solve_ivp (matched) / simulator, one run : {c_ivp / c_rk4:8.1f}x")
    for eng in ("numpy", "numba"):
        per_run_batch = args.ivp_s / rate[eng, "int"]
        print(f"ratio solve_ivp (matched) / simulator [{eng}], per run in the batch: {c_ivp / per_run_batch:8.1f}x")
    write_bench(sims["numba"], grid[0])
    if not args.no_cli:
        cli_bench(rate["numpy", "lone"], settle)
    if args.stage:
        stage_bench(grid, settle, rate["numpy", "rec"])
    if args.rms_table:
        rms_table(sim)
    return 0


def cli(*argv: str, env_extra: dict | None = None) -> float:
    """Wall seconds of ``python -m pipeline ARGV`` from this checkout (start-up included)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), **(env_extra or {}))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", *argv], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def write_bench(sim, spec, repeats=5):
    """One run file: the old route (DataFrame, dictionary on every column) against write_result."""
    res = sim.simulate(with_duration([spec], 60.0))[0]
    with tempfile.TemporaryDirectory() as tmp:
        _, _, c_old = timed(lambda: [write_parquet_atomic(res.to_frame(), Path(tmp) / "old.parquet", res.metadata)
                                     for _ in range(repeats)])
        _, _, c_new = timed(lambda: [write_result(res, Path(tmp), "bench") for _ in range(repeats)])
        size_old = (Path(tmp) / "old.parquet").stat().st_size
        size_new = (Path(tmp) / f"{spec.run_id}.parquet").stat().st_size
    print(f"run-file write (60 s run, {len(res.columns)} columns): old route {c_old / repeats * 1e3:.1f} ms "
          f"{size_old / 1e6:.2f} MB, write_result {c_new / repeats * 1e3:.1f} ms {size_new / 1e6:.2f} MB: "
          f"ratio {c_old / c_new:.1f}x")


def cli_bench(numpy_lone_rate, settle):
    """Start-up and lone runs through the command line (wall, start-up included) against the numpy path."""
    w_help = min(cli("simulate", "--help") for _ in range(2))
    print(f"start-up: `adhesion simulate --help` {w_help:.2f} s wall (best of 2)")
    with tempfile.TemporaryDirectory() as tmp:
        for dur, goal in ((60.0, 1.0), (600.0, 3.0)):
            w = cli("simulate", "--speed-kmh", "200", "--level", "wet", "--duration-s", f"{dur:g}", "--seed", "77",
                    "--out", tmp, "--workers", "1")
            w_numpy = (dur + settle) / numpy_lone_rate
            print(f"lone {dur:g} s run via the command line: {w:.2f} s wall incl. start-up "
                  f"({(dur + settle) / max(w - w_help, 1e-9):.0f}x real time after start-up; goal < {goal:g} s "
                  f"+ start-up); numpy path (estimated from its lone rate) {w_numpy:.0f} s: ratio {w_numpy / w:.0f}x")


def stage_bench(grid, settle, numpy_rec_rate):
    """The simulate stage on the default grid with every core, against the numpy path's CPU time for it."""
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryDirectory() as cache:
        # a fresh clone's first call: numba's cache empty (NUMBA_CACHE_DIR: the checkout's own cache untouched)
        w_fresh = cli("simulate", "--config", "configs/simulate.yaml", "--out", tmp, env_extra={"NUMBA_CACHE_DIR": cache})
    with tempfile.TemporaryDirectory() as tmp:
        w = cli("simulate", "--config", "configs/simulate.yaml", "--out", tmp)
    print(f"simulate stage, default grid, empty numba cache (a fresh clone's first call): {w_fresh:.1f} s wall "
          f"(goal <= 20 s on 2 cores); warm cache {w:.1f} s: compile and cache {w_fresh - w:.1f} s")
    numpy_cpu = len(grid) * (grid[0].duration_s + settle) / numpy_rec_rate
    print(f"simulate stage, default grid ({len(grid)} runs, every core = {os.cpu_count()}): {w:.1f} s wall "
          f"(goal <= 20 s on 2 cores); numpy path (estimated, one core, no writes) {numpy_cpu:.0f} s: "
          f"ratio {numpy_cpu / w:.1f}x; a 2,000-run grid would take about {w * 2000 / len(grid):.0f} s (goal <= 180 s)")


def rms_table(sim, sections=(1001, 1002, 1003, 1004), duration_s=60.0):
    """RMS of wheelset 1 forces at 100/200 km/h, full-scale irregularity, dry/very low (paper sec. II-C; docs/simulator.md)."""
    specs = [RunSpec(f"t{sec}_{kmh}_{lev}", kmh / 3.6, duration_s, AdhesionProfile.constant(lev), track_seed=sec)
             for sec in sections for kmh in (200, 100) for lev in ("dry", "very_low")]
    res = sim.simulate(specs)
    cols = ["ws1_lateral_creep_force_N", "ws1_creep_moment_Nm", "ws1_gravitational_force_N",
            "true_bogie1_lateral_acc_m_s2"]
    print("RMS, wheelset 1, full-scale low-interference irregularity, mean over sections "
          f"{sections} ({duration_s:g} s each):")
    for kmh in (200, 100):
        for lev in ("dry", "very_low"):
            vals = np.array([[np.sqrt(np.mean(r.columns[c] ** 2)) for c in cols] for r in res
                             if r.spec.run_id.endswith(f"_{kmh}_{lev}")])
            m = vals.mean(axis=0)
            print(f"  {kmh} km/h {lev:8s}: Fc {m[0]:7.0f} N  Mc {m[1]:7.0f} N m  Fg {m[2]:7.0f} N  "
                  f"bogie acc {m[3]:.3f} m/s^2  (section spread {vals.std(axis=0)[0]:.0f} N)")


if __name__ == "__main__":
    raise SystemExit(main())
