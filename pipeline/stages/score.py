"""Stage ``score``: batch scoring of track sections, partition by partition.

Inputs: an ingested dataset (``--dataset DIR``; or input files ingested on the
way with ``--ingest FILE...``), a model (``--model``: a local model folder or an
MLflow URI such as ``models:/adhesion-classifier@champion``), the reference
library (``--references DIR``: an ingested dataset holding the dry runs by
section; default: the scored dataset itself) and ``configs/score.yaml``. Of several
``--model`` values, the first of the richest sensor set (``configs/sensor_sets.yaml``) that
every run's channels cover scores the dataset (:mod:`pipeline.model_choice`); none: one line
naming the missing channels per set.

Outputs under ``--out DIR``:

- ``windows.parquet``: one row per run and window (run_id, section, window start
  and end in time and distance, predicted level, per-class probabilities,
  ``has_reference``, ``ood_score`` and ``ood``: out of distribution, :mod:`models.ood`);
- ``sections.parquet``: the current state at ``--as-of`` (default: the latest dated
  run) per section and distance bin (most likely and worst level, confidence, recent
  passes and vehicles, last pass and its level; definitions in :mod:`pipeline.sections`);
- ``timeline.parquet``: the same per bin and period (``timeline_period_h``, e.g. per day);
- ``report.html``: self-contained (PNG plots embedded), :mod:`pipeline.report.html`;
- ``summary.json`` and the same summary printed at the end;
- ``work/``: one Parquet file per finished partition, written atomically. A
  killed run restarted with the same arguments skips the finished partitions
  and ends identical to an uninterrupted one (:mod:`pipeline.partitions`).

A model trained on features other than ``configs/features.yaml`` builds (window,
stride, sample rate, raw channels, sensor set) is refused with one line. The
per-run work is :mod:`pipeline.scoring`, run on an engine (:mod:`pipeline.engines`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Callable

import pandas as pd
from threadpoolctl import threadpool_limits

# The featurizer's numerics, imported here so that forked workers inherit them.
import features.align  # noqa: F401
import features.kbf  # noqa: F401
import features.windows  # noqa: F401
from pipeline.config import repo_path
from pipeline.dataset import read_catalogue
from pipeline.engines import SerialEngine, make_engine
from pipeline.feature_config import DEFAULT_SENSOR_SETS, DEFAULT_SET, load_sensor_sets
from pipeline.model_choice import choose_model
from pipeline.partitions import (Merger, ScoreResult, file_digest, fingerprint, format_summary, model_identity,
                                 plan_partitions, prepare_work)
from pipeline.positions import load_section_table
from pipeline.progress import progress
from pipeline.report.html import write_report
from pipeline.score_checks import no_windows_message
from pipeline.scoring import (DEFAULT_CONFIG, DatasetSource, ScoreConfig, ScoreTask, default_featurize_fn,
                              featurizer_columns, load_featurizer_configs, load_model_cached, load_score_config, score_task,
                              warm_worker)
from pipeline.sections import latest_run_time, run_time_of
from pipeline.storage import write_json_atomic
from pipeline.tracking import resolve_model

log = logging.getLogger(__name__)


def run(cfg: ScoreConfig, source: Any, model: Any, out: str | Path, featurize_fn: Callable,
        engine: Any = None, model_id: str = "", restart: bool = False, report: bool = True,
        as_of: Any = None) -> ScoreResult:
    """Score every run of ``source`` into ``out`` (resumable; see the module docstring).

    ``engine`` is an :class:`pipeline.engines.Engine` (default: serial). ``as_of``: the
    time of the current state (default: the latest dated run of the catalogue).
    """
    t0 = time.perf_counter()
    out = Path(out)
    catalogue = source.catalogue()
    parts = plan_partitions(catalogue, cfg.runs_per_partition, cfg.samples_per_partition)
    if not parts:
        raise ValueError("nothing to score: the dataset's catalogue is empty")
    # a new version keeps its run_id: the content hashes tell a resumed run that the data changed
    data = {"content_sha256": sorted(map(str, catalogue["content_sha256"]))} if "content_sha256" in catalogue else None
    fp = fingerprint(parts, cfg, model_id or model_identity(model), extra=data)
    paths = prepare_work(out, parts, fp, restart=restart)
    todo = [ScoreTask(i, p, str(paths[i]), source, model, cfg, featurize_fn)
            for i, p in enumerate(parts) if not paths[i].exists()]
    skipped = len(parts) - len(todo)
    if skipped:
        log.info("resuming: %d of %d partitions already done", skipped, len(parts))
    engine = engine or SerialEngine()
    if as_of is None:
        as_of = latest_run_time(catalogue.to_dict("records"))
    # the final merge goes on while the workers score: each partition is merged as soon as it and every
    # partition before it are done (partitions.Merger), so the outputs do not depend on the finishing order
    with Merger(out, len(parts), cfg, as_of=as_of) as merger:
        queued = {t.index for t in todo}
        for i, p in enumerate(paths):
            if i not in queued:  # finished by an earlier, interrupted call
                merger.add(i, p)
        for k, _ in progress(engine.map_unordered(score_task, todo), "score", total=len(todo), unit="partition"):
            merger.add(todo[k].index, paths[todo[k].index])
        engine.release()  # a Dask cluster shuts down while the last partitions are merged
        result = merger.close()
    if report:
        write_report(result.sections, result.summary, result.report_path, timeline=result.timeline)
    s = result.summary
    s.update({"partitions": len(parts), "partitions_resumed": skipped, "engine": getattr(engine, "name", "?"),
              "elapsed_s": time.perf_counter() - t0})
    s["track_km_per_min"] = (s["track_km"] / (s["elapsed_s"] / 60.0)) if s["elapsed_s"] > 0 else float("nan")
    write_json_atomic(s, out / "summary.json")
    return result


def _as_of(text: str | None):
    """``--as-of`` as a UTC tz-naive Timestamp (None when not given); a bad time is a one-line error."""
    if text is None:
        return None
    ts = run_time_of({"start_time": text})
    if ts is pd.NaT:
        raise ValueError(f"--as-of {text!r}: not a time (expected ISO 8601, e.g. 2026-12-13T06:00Z)")
    return ts


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="ingested dataset folder (docs/contracts.md 2)")
    p.add_argument("--ingest", nargs="+", type=Path, default=None, metavar="FILE",
                   help="input files to ingest into --dataset before scoring")
    p.add_argument("--channel-map", type=Path, default=None, help="channel map for --ingest vehicle files")
    p.add_argument("--model", required=True, nargs="+", metavar="MODEL",
                   help="model folder(s) or MLflow URI(s) (e.g. models:/adhesion-classifier@champion); of several, "
                        "the first of the richest sensor set (configs/sensor_sets.yaml) that the runs' channels "
                        "cover scores the dataset")
    p.add_argument("--sensor-sets", type=Path, default=DEFAULT_SENSOR_SETS,
                   help="sensor sets config (default: %(default)s)")
    p.add_argument("--references", type=Path, default=None,
                   help="reference library: ingested dataset with the dry runs by section (default: --dataset)")
    p.add_argument("--out", required=True, type=Path, help="output folder (windows.parquet, sections.parquet, ...)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="score config (default: %(default)s)")
    p.add_argument("--engine", choices=("local", "dask"), default=None, help="override the config's engine")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (default with --engine dask: a LocalCluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, help="override the config's n_workers")
    p.add_argument("--restart", action="store_true", help="discard a work folder left by a different scoring run")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--as-of", default=None, metavar="TIME",
                   help="time of the current state, ISO 8601 (default: the latest dated run; later runs left out)")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_score_config(args.config)
    if args.engine:
        cfg = replace(cfg, engine=args.engine)
    if args.workers:
        cfg = replace(cfg, n_workers=args.workers)
    if args.scheduler and cfg.engine != "dask":
        raise ValueError("--scheduler needs --engine dask")
    if args.ingest:
        # the readers of every input format (scipy.io, h5py, ...: ~0.2 s) only when there is something to ingest
        from pipeline.adapters import load_channel_map  # noqa: PLC0415
        from pipeline.ingestion import load_ingest_config  # noqa: PLC0415
        from pipeline.ingestion import run as ingest_run  # noqa: PLC0415

        cmap = load_channel_map(args.channel_map) if args.channel_map else None
        summary = ingest_run(load_ingest_config(), list(args.ingest), args.dataset, channel_map=cmap)
        print(f"ingest: {len(summary.ingested)} ingested, {len(summary.duplicates)} already there, "
              f"{len(summary.rejected)} rejected (see {args.dataset / 'rejects.jsonl'})")
    if not (args.dataset / "catalogue.parquet").exists():
        raise FileNotFoundError(f"dataset {args.dataset}: no catalogue.parquet (run `adhesion ingest` first)")
    fcfg_path = repo_path(cfg.features_config)
    fcfg, _ = load_featurizer_configs(str(fcfg_path), str(repo_path(cfg.vehicle_config)),
                                      str(repo_path(cfg.sensors_config)))  # fail early on a bad config
    # Load the models here: a bad model folder fails before any worker starts, and forked local
    # workers inherit the loaded model (and its imports) instead of each paying for them.
    uris = list(args.model)
    dirs = [resolve_model(u, dst=(args.out / ("model" if len(uris) == 1 else f"model-{i}")) if ":/" in str(u) else None)
            for i, u in enumerate(uris)]
    candidates = [load_model_cached(str(d)) for d in dirs]
    loaded = choose_model(candidates, read_catalogue(args.dataset), asdict(fcfg), load_sensor_sets(args.sensor_sets))
    model_dir = dirs[candidates.index(loaded)]
    if len(candidates) > 1:
        print(f"model: {uris[candidates.index(loaded)]} (sensor set {loaded.input.sensor_set_name or DEFAULT_SET})")
    loaded.check_features(asdict(fcfg), source=str(fcfg_path))
    # The featurizer's numerics (features.align, .kbf, .windows) are module-level imports of this
    # stage, so forked local workers inherit them; scipy.signal, which only a tabular model's
    # featurizer uses, is imported by warm_worker for such a model (a CNN's call never imports it).
    positions = load_section_table(repo_path(cfg.sections_table)) if cfg.sections_table else None
    configs = (fcfg_path, repo_path(cfg.vehicle_config), repo_path(cfg.sensors_config))
    tabular = loaded.input.kind != "raw"
    channels = loaded.input.channels  # the chosen model's sensor set: only these are featurized and read
    # Workers read only the columns the featurizer reads, and keep the catalogues and a few
    # references across partitions while these files are the same (docs/scoring.md, throughput).
    data_id = ":".join(file_digest(Path(d) / "catalogue.parquet") for d in (args.dataset, args.references or args.dataset))
    source = DatasetSource(args.dataset, args.references, reference_policy=fcfg.reference, positions=positions,
                           columns=featurizer_columns(*configs, tabular=tabular, channels=channels),
                           cache_key=data_id + ":" + (file_digest(repo_path(cfg.sections_table)) if positions else "-"),
                           light=not tabular)  # a raw-window model's runs as numpy columns (pipeline.frames)
    featurize_fn = default_featurize_fn(*configs, tabular=tabular, channels=channels)
    # Warm here (forked workers inherit it) and in every worker that is not forked from this process.
    warm = (str(model_dir), *map(str, configs), tabular)
    warm_worker(*warm)
    # One worker is one core, as each of the local engine's workers is kept to one native thread: in this process
    # the BLAS pool would add a second, spinning thread for the CNN's small products (the same wall time at about
    # twice the CPU-s on the default grid, docs/scoring.md)
    serial = cfg.engine == "local" and cfg.n_workers <= 1
    with threadpool_limits(1) if serial else contextlib.nullcontext(), \
            make_engine(cfg.engine, n_workers=cfg.n_workers, scheduler=args.scheduler,
                     timeout_s=cfg.scheduler_timeout_s, setup=warm_worker, setup_args=warm) as engine:
        result = run(cfg, source, str(model_dir), args.out, featurize_fn, engine=engine,
                     model_id=":".join([model_identity(str(model_dir)), file_digest(fcfg_path),
                                        file_digest(repo_path(cfg.vehicle_config)),
                                        file_digest(repo_path(cfg.sensors_config)),
                                        file_digest(Path(args.references or args.dataset) / "catalogue.parquet"),
                                        file_digest(repo_path(cfg.sections_table)) if positions else "-"]),
                     restart=args.restart, report=not args.no_report, as_of=_as_of(args.as_of))
    problem = no_windows_message(result.summary, read_catalogue(args.dataset), fcfg.window_s)
    if problem:
        raise ValueError(problem)  # one line and exit 1 (pipeline.cli), never "0 windows" and exit 0
    print(format_summary(result.summary))
    print(f"-> {result.windows_path}, {result.sections_path}" + ("" if args.no_report else f", {result.report_path}"))
    return 0
