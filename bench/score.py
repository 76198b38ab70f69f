"""Benchmark of batch scoring (`adhesion score`): throughput, peak memory, engines.

    .venv/bin/python bench/score.py --seed-runs DIR [--runs 8] [--tile 10] [--work /tmp/bench_score]

``--seed-runs`` holds simulated run files (``adhesion simulate``, 200 km/h): at
least one constant-dry run (the reference) and one other. The fleet is built by
tiling each seed run ``--tile`` times end to end (time and distance continued)
under new run ids, so featurisation sees real simulator signals at a length
that matters; the 4x fleet has four times as many runs.

Prints, all measured in this run (numbers are noisy on a shared 2-core machine):

- track-km per minute with the local engine on 2 processes, against a serial
  loop (the obvious alternative): ratio and absolute;
- peak RSS of the scoring process and of its largest worker at 1x and 4x
  dataset size (the goal: flat);
- the Dask engine on a 2-worker LocalCluster against the local engine.

Each measurement runs ``adhesion score`` in a fresh subprocess (``--child``),
so imports and pool start-up are included, as an operator would see them.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path


REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def build_fleet(seed_files: list[Path], n_runs: int, tile: int, raw_dir: Path) -> None:
    """Write ``n_runs`` tiled copies of the seed runs as simulator run files into ``raw_dir``."""
    import pandas as pd

    from pipeline.storage import read_parquet_metadata, write_parquet_atomic

    raw_dir.mkdir(parents=True, exist_ok=True)
    seeds = [(pd.read_parquet(f), read_parquet_metadata(f)) for f in seed_files]
    dry = [i for i, (_, m) in enumerate(seeds) if m.get("scenario") == "constant_dry"]
    if not dry:
        raise SystemExit("--seed-runs needs a constant_dry run (the reference)")
    order = dry[:1] + [i for i in range(len(seeds)) if i != dry[0]]
    for k in range(n_runs):
        df, meta = seeds[order[k % len(order)]]
        dt = float(df["time_s"].iloc[1] - df["time_s"].iloc[0])
        span_t = dt * len(df)
        span_d = float(df["distance_m"].iloc[-1] - df["distance_m"].iloc[0]) + float(df["speed_m_s"].iloc[0]) * dt
        parts = []
        for j in range(tile):
            part = df.copy()
            part["time_s"] = df["time_s"].to_numpy() + j * span_t
            part["distance_m"] = df["distance_m"].to_numpy() + j * span_d
            parts.append(part)
        run = pd.concat(parts, ignore_index=True)
        run_id = f"b{k:04d}_{meta.get('scenario', 'run')}"
        m = {**meta, "run_id": run_id, "pass_index": k, "duration_s": span_t * tile}
        write_parquet_atomic(run, raw_dir / f"{run_id}.parquet", metadata=m)


def make_dataset(seed_files, n_runs, tile, work: Path) -> Path:
    from pipeline import ingestion as ingest

    ds = work / f"dataset_{n_runs}"
    if (ds / "catalogue.parquet").exists():
        return ds
    raw = work / f"raw_{n_runs}"
    build_fleet(seed_files, n_runs, tile, raw)
    summary = ingest.run(ingest.load_ingest_config(), [raw], ds)
    if summary.rejected:
        raise SystemExit(f"ingest rejected {summary.rejected[:1]}")
    shutil.rmtree(raw)
    return ds


def make_model(dataset: Path, features_config: Path, work: Path) -> Path:
    """A gradient-boosting model fitted on the fleet's own features (speed matters, accuracy does not)."""
    from models.factory import make_model as factory
    from pipeline import feature_config, feature_table, training
    from pipeline.config import load_vehicle
    from pipeline.model_io import save_model

    out = work / "model"
    if (out / "manifest.json").exists():
        return out
    fcfg = feature_config.with_noise_densities(feature_config.load_featurize_config(features_config),
                                          REPO / "configs" / "sensors.yaml")
    table = feature_table.featurize_dataset(fcfg, dataset, load_vehicle()).table
    cols = training.feature_columns(table, training.TrainConfig())
    model = factory("gradient_boosting", random_state=0, max_iter=50)
    model.fit(table[cols], table["label"].astype(int))
    save_model(model, out)
    return out


def child(args) -> None:
    from pipeline.cli import main

    t0 = time.perf_counter()
    argv = ["score", "--dataset", str(args.dataset), "--model", str(args.model), "--out", str(args.out),
            "--config", str(args.config), "--engine", args.engine, "--workers", str(args.workers), "--no-report"]
    rc = main(argv)
    if rc != 0:
        raise SystemExit(rc)
    elapsed = time.perf_counter() - t0
    summary = json.loads((Path(args.out) / "summary.json").read_text())
    print(json.dumps({
        "rc": rc, "elapsed_s": elapsed, "track_km": summary["track_km"], "windows": summary["windows"],
        "maxrss_main_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "maxrss_worker_MB": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    }))


def measure(dataset, model, config, engine, workers, out: Path) -> dict:
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, __file__, "--child", "--dataset", str(dataset), "--model", str(model), "--config",
           str(config), "--engine", engine, "--workers", str(workers), "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if res.returncode != 0:
        raise SystemExit(f"child failed: {res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed-runs", type=Path)
    p.add_argument("--runs", type=int, default=8, help="runs in the 1x fleet")
    p.add_argument("--tile", type=int, default=10, help="copies of a seed run end to end per fleet run")
    p.add_argument("--work", type=Path, default=Path("/tmp/bench_score"))
    p.add_argument("--features-config", type=Path, default=REPO / "configs" / "features.yaml")
    p.add_argument("--skip-dask", action="store_true")
    p.add_argument("--model-dir", type=Path, default=None,
                   help="score with this trained model folder (e.g. artifacts/models/cnn) instead of a quick "
                        "gradient-boosting fit on the fleet")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    for name in ("--dataset", "--model", "--out", "--config", "--engine"):
        p.add_argument(name, help=argparse.SUPPRESS)
    p.add_argument("--workers", type=int, default=2, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        return child(args)
    if args.seed_runs is None:
        p.error("--seed-runs DIR is required")
    seed_files = sorted(args.seed_runs.glob("*.parquet"))
    args.work.mkdir(parents=True, exist_ok=True)
    config = args.work / "score.yaml"
    config.write_text(f"runs_per_partition: 2\nn_workers: 2\nfeatures_config: {args.features_config.resolve()}\n")

    ds1 = make_dataset(seed_files, args.runs, args.tile, args.work)
    ds4 = make_dataset(seed_files, 4 * args.runs, args.tile, args.work)
    model = args.model_dir.resolve() if args.model_dir else make_model(ds1, args.features_config, args.work)

    serial = measure(ds1, model, config, "local", 1, args.work / "out_serial")
    local1 = measure(ds1, model, config, "local", 2, args.work / "out_local1")
    local4 = measure(ds4, model, config, "local", 2, args.work / "out_local4")
    rate = lambda r: r["track_km"] / (r["elapsed_s"] / 60.0)  # noqa: E731
    print(f"fleet 1x: {args.runs} runs, {local1['track_km']:.0f} track-km, {local1['windows']} windows "
          f"(200 km/h, {args.tile} x tiled seed runs)")
    print(f"local engine, 2 processes: {rate(local1):,.0f} track-km/min ({local1['elapsed_s']:.1f} s) | "
          f"serial loop: {rate(serial):,.0f} track-km/min ({serial['elapsed_s']:.1f} s) | "
          f"ratio local/serial = {rate(local1) / rate(serial):.2f}x | goal >= 10,000 track-km/min")
    marginal = (local4["track_km"] - local1["track_km"]) / ((local4["elapsed_s"] - local1["elapsed_s"]) / 60.0)
    print(f"local engine at 4x ({4 * args.runs} runs, {local4['track_km']:.0f} km): {rate(local4):,.0f} track-km/min; "
          f"steady state (4x minus 1x, start-up excluded): {marginal:,.0f} track-km/min; "
          f"fixed start-up ~{local1['elapsed_s'] - local1['track_km'] / marginal * 60:.0f} s per call")
    print(f"peak RSS main/worker: 1x {local1['maxrss_main_MB']:.0f}/{local1['maxrss_worker_MB']:.0f} MB, "
          f"4x {local4['maxrss_main_MB']:.0f}/{local4['maxrss_worker_MB']:.0f} MB "
          f"(ratio 4x/1x worker {local4['maxrss_worker_MB'] / local1['maxrss_worker_MB']:.2f}, "
          f"main {local4['maxrss_main_MB'] / local1['maxrss_main_MB']:.2f}; flat = 1.0)")
    if not args.skip_dask:
        dask1 = measure(ds1, model, config, "dask", 2, args.work / "out_dask1")
        print(f"dask LocalCluster, 2 workers: {rate(dask1):,.0f} track-km/min ({dask1['elapsed_s']:.1f} s) | "
              f"ratio dask/local = {rate(dask1) / rate(local1):.2f}x")
        import pandas as pd

        same = pd.read_parquet(args.work / "out_dask1" / "windows.parquet").equals(
            pd.read_parquet(args.work / "out_local1" / "windows.parquet"))
        print(f"dask windows.parquet identical to local: {same}")


if __name__ == "__main__":
    main()
