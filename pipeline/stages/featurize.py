"""Stage ``features``: the window feature table of an ingested dataset.

Inputs: an ingested dataset (``--dataset DIR``, docs/contracts.md section 2),
``configs/features.yaml`` (:class:`pipeline.feature_config.FeaturizeConfig`),
the vehicle and sensor configs. Outputs: ``--out FILE`` (Parquet, one row per
run and window, docs/contracts.md section 3, with the features config in its
metadata) and ``--raw-out FILE`` (``.npz`` of the raw window channels beside the
aligned reference, for the CNN; no pickles).

Each run is compared with a dry reference run of the same section at the
nearest speed (:mod:`pipeline.references`); the features themselves are
:mod:`pipeline.feature_table`.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from pipeline.config import CONFIG_DIR, DEFAULT_VEHICLE, load_vehicle
from pipeline.dataset import write_feature_table
from pipeline.engines import make_engine
from pipeline.feature_config import DEFAULT_CONFIG, load_featurize_config, with_noise_densities
from pipeline.feature_table import featurize_dataset


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="ingested dataset folder")
    p.add_argument("--out", required=True, type=Path, help="feature table to write (.parquet)")
    p.add_argument("--raw-out", type=Path, default=None, help="raw windows for the CNN (.npz)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="features config (default: %(default)s)")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE, help="vehicle parameters YAML (default: %(default)s)")
    p.add_argument("--sensors", type=Path, default=CONFIG_DIR / "sensors.yaml",
                   help="sensor noise densities for the KBF's R when kbf_r_source is 'sensors' (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="processes (default: %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    cfg = with_noise_densities(load_featurize_config(args.config), args.sensors)
    vehicle = load_vehicle(args.vehicle)
    with make_engine("local", n_workers=args.workers) as engine:
        result = featurize_dataset(cfg, args.dataset, vehicle, engine=engine)
    write_feature_table(result.table, args.out, result.raw, args.raw_out, raw_channels=cfg.raw_channels,
                        metadata={"config": asdict(cfg)})
    t = result.table
    print(f"features: {len(t)} windows from {t['run_id'].nunique()} runs "
          f"({int((~t['has_reference']).sum())} windows without reference) -> {args.out}")
    return 0
