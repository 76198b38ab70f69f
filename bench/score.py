"""Benchmark of batch scoring (`adhesion score`), end to end, side by side in one run (issue 14).

    .venv/bin/python bench/score.py [--dataset data/dataset] [--model artifacts/models/cnn]
                                    [--long-runs 8] [--tile 10] [--work /tmp/bench_score]

Every measurement runs ``python -m pipeline score`` in a fresh subprocess, so imports, the
model load, the worker pool and the final merge are included, as an operator sees them:

- the default grid (``--dataset``, e.g. 233 runs of 60 s, 585 track-km): local engine on 2
  workers with and without the report, and ``--pairs`` back-to-back pairs of the local engine
  and a Dask LocalCluster of 2 workers (without the report): track-km/min end to end and the
  ratio Dask / local per pair and its median; windows.parquet and sections.parquet compared
  across the engines; the same pairs for the long runs and for ``--large DIR`` (e.g. the fleet
  grid, 2,020 runs, 4,061 track-km, with its own model ``--large-model``);
- long runs: ``--long-runs`` runs of ``--tile`` x 60 s (a dry run and a low-adhesion run of
  one section tiled end to end, time and distance continued), local and Dask: the same
  throughput for long runs as for short ones is the goal;
- one 60 s run against the grid as reference library (``--references``): its wall time, the
  scoring loop (``elapsed_s``) and the start-up (the rest; goal: under 2 s), ``--repeat`` times
  (median), with the import of the score stage alone timed in its own fresh interpreter;
  with ``--baseline DIR`` (another checkout, e.g. main) the same commands with that code,
  alternating with this one, and the ratio (and the default grid with that code too, its
  outputs compared). ``--one-run-only`` skips the fleets.

Wall times on a shared machine move with its load: each line prints the 1-minute load
average before it and the CPU seconds of the whole process tree (less load-sensitive).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

GOAL_KM_MIN = 10_000.0


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def score(dataset: Path, model: Path, out: Path, engine: str = "local", report: bool = False,
          references: Path | None = None, workers: int = 2, repo: Path = REPO) -> dict:
    """One `python -m pipeline score` (the code of ``repo``) in a subprocess: wall, CPU of the process tree, summary."""
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "pipeline", "score", "--dataset", str(dataset), "--model", str(model),
           "--out", str(out), "--engine", engine, "--workers", str(workers)]
    cmd += [] if report else ["--no-report"]
    cmd += ["--references", str(references)] if references else []
    load = os.getloadavg()[0]
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=repo, env={**os.environ, "PYTHONPATH": str(repo)})
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"wall_s": wall, "cpu_s": _children_cpu_s() - cpu0, "load": load, "track_km": s["track_km"],
            "runs": s["runs"], "windows": s["windows"], "elapsed_s": s["elapsed_s"], "out": out}


def stage_import(repo: Path = REPO) -> dict:
    """A fresh interpreter that imports the score stage (the code of ``repo``) and exits: wall and CPU seconds."""
    code = "import time; t = time.perf_counter(); import pipeline.stages.score; print(time.perf_counter() - t)"
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo, check=True,
                         env={**os.environ, "PYTHONPATH": str(repo)})
    return {"wall_s": time.perf_counter() - t0, "cpu_s": _children_cpu_s() - cpu0, "import_s": float(res.stdout)}


def one_run_startup(one_ds: Path, ds: Path, model: Path, work: Path, repeat: int, repo: Path = REPO) -> dict:
    """Median over ``repeat`` one-run calls (and stage imports) with the code of ``repo``."""
    calls = [score(one_ds, model, work / "one_run_out", references=ds, repo=repo) for _ in range(repeat)]
    imports = [stage_import(repo) for _ in range(repeat)]

    def med(rows, key):
        return statistics.median(r[key] for r in rows)
    return {"wall_s": med(calls, "wall_s"), "elapsed_s": med(calls, "elapsed_s"), "cpu_s": med(calls, "cpu_s"),
            "startup_s": statistics.median(r["wall_s"] - r["elapsed_s"] for r in calls),
            "import_s": med(imports, "import_s"), "import_proc_s": med(imports, "wall_s"),
            "import_cpu_s": med(imports, "cpu_s"), "load": calls[0]["load"]}


def startup_line(name: str, r: dict) -> str:
    return (f"{name}: start-up {r['startup_s']:.2f} s (goal < 2 s; call {r['wall_s']:.2f} s wall, {r['elapsed_s']:.2f} s "
            f"in the run, {r['cpu_s']:.2f} CPU-s); importing the stage {r['import_s']:.2f} s "
            f"({r['import_proc_s']:.2f} s wall and {r['import_cpu_s']:.2f} CPU-s for the interpreter with it); "
            f"medians; load {r['load']:.1f}")


def rate(r: dict) -> float:
    return r["track_km"] / (r["wall_s"] / 60.0)


def line(name: str, r: dict) -> str:
    return (f"{name}: {rate(r):,.0f} track-km/min end to end ({r['runs']} runs, {r['track_km']:.0f} km, "
            f"{r['wall_s']:.1f} s wall, {r['elapsed_s']:.1f} s in the run, {r['cpu_s']:.1f} CPU-s; load {r['load']:.1f})")


def same_outputs(a: Path, b: Path) -> bool:
    import pandas as pd

    return all(pd.read_parquet(a / f).equals(pd.read_parquet(b / f)) for f in ("windows.parquet", "sections.parquet"))


def make_long_fleet(dataset: Path, n_runs: int, tile: int, work: Path) -> Path:
    """An ingested dataset of ``n_runs`` runs of ``tile`` x 60 s: a dry reference and low-adhesion runs."""
    import pandas as pd

    from pipeline import ingestion
    from pipeline.dataset import latest_runs, read_catalogue, read_run
    from pipeline.references import select_reference
    from pipeline.storage import write_parquet_atomic

    ds = work / f"long_{n_runs}x{tile}"
    if (ds / "catalogue.parquet").exists():
        return ds
    cat = latest_runs(read_catalogue(dataset))
    low = cat[cat["scenario"] == "constant_low"].sort_values("run_id").iloc[-1]  # a 200 km/h run
    dry = select_reference(cat, low.to_dict())  # and its dry reference
    raw = work / f"raw_{n_runs}x{tile}"
    raw.mkdir(parents=True, exist_ok=True)
    for k in range(n_runs):
        df, meta = read_run(dataset, dry if k == 0 else str(low["run_id"]))
        df = df.drop(columns=[c for c in ("run_id",) if c in df])
        dt = float(df["time_s"].iloc[1] - df["time_s"].iloc[0])
        span_t = dt * len(df)
        span_d = float(df["distance_m"].iloc[-1] - df["distance_m"].iloc[0]) + float(df["speed_m_s"].iloc[0]) * dt
        run = pd.concat([df.assign(time_s=df["time_s"] + j * span_t, distance_m=df["distance_m"] + j * span_d)
                         for j in range(tile)], ignore_index=True)
        run_id = f"long{k:03d}_{meta['scenario']}"
        keep = ("source", "vehicle", "section", "scenario", "speed_m_s", "irregularity_scale", "sample_rate_Hz",
                "track_seed", "noise_seed", "speed_kmh")
        m = {**{key: meta[key] for key in keep if key in meta}, "run_id": run_id, "pass_index": k,
             "duration_s": span_t * tile}
        write_parquet_atomic(run, raw / f"{run_id}.parquet", metadata=m)
    summary = ingestion.run(ingestion.load_ingest_config(), [raw], ds)
    if summary.rejected:
        raise SystemExit(f"ingest rejected {summary.rejected[:1]}")
    shutil.rmtree(raw)
    return ds


def make_one_run(dataset: Path, work: Path) -> Path:
    """An ingested dataset holding one 60 s low-adhesion run of the grid (scored against the grid's references)."""
    import pandas as pd

    from pipeline import ingestion
    from pipeline.dataset import latest_runs, read_catalogue, read_run
    from pipeline.storage import write_parquet_atomic

    ds = work / "one_run"
    if (ds / "catalogue.parquet").exists():
        return ds
    cat = latest_runs(read_catalogue(dataset))
    rid = cat[cat["scenario"] == "constant_low"]["run_id"].sort_values().iloc[0]
    df, meta = read_run(dataset, rid)
    raw = work / "raw_one"
    raw.mkdir(parents=True, exist_ok=True)
    keep = ("source", "vehicle", "section", "scenario", "speed_m_s", "irregularity_scale", "sample_rate_Hz",
            "track_seed", "noise_seed", "speed_kmh", "pass_index", "duration_s")
    write_parquet_atomic(df.drop(columns=[c for c in ("run_id",) if c in df]), raw / f"new_{rid}.parquet",
                         metadata={**{k: meta[k] for k in keep if k in meta}, "run_id": f"new_{rid}"})
    ingestion.run(ingestion.load_ingest_config(), [raw], ds)
    shutil.rmtree(raw)
    assert not pd.read_parquet(ds / "catalogue.parquet").empty
    return ds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, default=REPO / "data" / "dataset", help="the default grid, ingested")
    p.add_argument("--model", type=Path, default=REPO / "artifacts" / "models" / "cnn")
    p.add_argument("--long-runs", type=int, default=8, help="runs of the long-run fleet")
    p.add_argument("--tile", type=int, default=10, help="60 s seed runs end to end per long run")
    p.add_argument("--work", type=Path, default=Path("/tmp/bench_score"))
    p.add_argument("--skip-dask", action="store_true")
    p.add_argument("--repeat", type=int, default=3, help="one-run calls (medians)")
    p.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                   help="another checkout (e.g. main) whose code scores the one run too, alternating with this one")
    p.add_argument("--one-run-only", action="store_true", help="only the one-run start-up")
    p.add_argument("--pairs", type=int, default=3, help="back-to-back local / Dask pairs per dataset (median ratio)")
    p.add_argument("--large", type=Path, default=None, metavar="DIR",
                   help="a larger ingested dataset for the Dask / local pairs too (e.g. fleet/data/dataset)")
    p.add_argument("--large-model", type=Path, default=REPO / "fleet" / "artifacts" / "models" / "cnn")
    args = p.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    ds, model, w = args.dataset.resolve(), args.model.resolve(), args.work
    long_ds = None if args.one_run_only else make_long_fleet(ds, args.long_runs, args.tile, w)
    one_ds = make_one_run(ds, w)
    npz = "weights.npz" in json.loads((model / "manifest.json").read_text())["files"]
    print(f"model {model} ({'weights.npz: predicts in numpy, no torch' if npz else 'no weights.npz: loads torch'}); "
          f"{os.cpu_count()} CPUs; load before {os.getloadavg()}", flush=True)

    if args.baseline is not None:
        base_dir = args.baseline.resolve()
        mine, base = [], []
        for _ in range(2):  # alternating, so both see the same load drift
            base.append(one_run_startup(one_ds, ds, model, w, args.repeat, repo=base_dir))
            mine.append(one_run_startup(one_ds, ds, model, w, args.repeat))
        for k in range(2):
            print(startup_line(f"one 60 s run, baseline {base_dir} (pass {k + 1})", base[k]), flush=True)
            print(startup_line(f"one 60 s run, this code (pass {k + 1})", mine[k]), flush=True)
        print("start-up this code / baseline: " + ", ".join(f"{m['startup_s'] / b['startup_s']:.2f}x"
                                                           for m, b in zip(mine, base)))
    else:
        print(startup_line("one 60 s run against the grid's references", one_run_startup(one_ds, ds, model, w,
                                                                                          args.repeat)), flush=True)
    if args.one_run_only:
        print(f"load after {os.getloadavg()}")
        return
    grid = score(ds, model, w / "grid_local")
    print(line("default grid, local engine, 2 workers, no report", grid), flush=True)
    if args.baseline is not None:
        grid_b = score(ds, model, w / "grid_local_baseline", repo=args.baseline.resolve())
        print(line(f"default grid, local engine, 2 workers, no report, baseline {args.baseline}", grid_b), flush=True)
        print(f"grid end to end, this code / baseline: {rate(grid) / rate(grid_b):.2f}x track-km/min, CPU-s "
              f"{grid['cpu_s'] / grid_b['cpu_s']:.2f}x; identical windows.parquet and sections.parquet: "
              f"{same_outputs(grid['out'], grid_b['out'])}", flush=True)
    grid_r = score(ds, model, w / "grid_local_report", report=True)
    print(line("default grid, local engine, 2 workers, with the report", grid_r), flush=True)
    long_l = score(long_ds, model, w / "long_local")
    print(line(f"long runs ({args.tile} x 60 s), local engine, 2 workers, no report", long_l), flush=True)
    print(f"short vs long runs (local): {rate(grid):,.0f} vs {rate(long_l):,.0f} track-km/min "
          f"(goal >= {GOAL_KM_MIN:,.0f} for both)")
    if not args.skip_dask:
        fleets = [("default grid", ds, grid), ("long runs", long_ds, long_l)]
        if args.large is not None:
            fleets.append((f"large dataset {args.large}", args.large.resolve(), None))
        for name, data, first_local in fleets:
            dask_vs_local(name, data, args.large_model.resolve() if name.startswith("large") else model, w,
                          args.pairs, first_local)
    print(f"load after {os.getloadavg()}")


def dask_vs_local(name: str, data: Path, model: Path, w: Path, pairs: int, first_local: dict | None) -> None:
    """``pairs`` back-to-back pairs (local, then Dask; the first local run may be one already taken): each
    pair's ratio of track-km/min, their median, CPU seconds, and whether the outputs are identical."""
    ratios, cpu = [], []
    tag = name.split()[0]
    for k in range(pairs):
        loc = first_local if (k == 0 and first_local is not None) else score(data, model, w / f"{tag}_local")
        dsk = score(data, model, w / f"{tag}_dask", engine="dask")
        print(line(f"{name}, pair {k + 1}: local engine", loc), flush=True)
        print(line(f"{name}, pair {k + 1}: Dask LocalCluster, 2 workers, no report", dsk), flush=True)
        ratios.append(rate(dsk) / rate(loc))
        cpu.append(dsk["cpu_s"] / loc["cpu_s"])
        same = same_outputs(loc["out"], dsk["out"])
    print(f"Dask / local, {name}: {', '.join(f'{r:.2f}x' for r in ratios)} (median {statistics.median(ratios):.2f}x; "
          f"goal >= 0.9x); CPU-s {statistics.median(cpu):.2f}x; identical windows.parquet and sections.parquet "
          f"(last pair): {same}", flush=True)


if __name__ == "__main__":
    main()
