"""Helpers for the ingest tests: small contract-conformant inputs written on the fly.

Not a test module (no tests); its name matches ``test_ingest*`` so it stays with the ingest tests.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from pipeline.ingestion import IngestConfig, load_ingest_config
from pipeline.storage import write_parquet_atomic

REPO = Path(__file__).resolve().parents[2]
ETH_DIR = REPO / "tests" / "data" / "eth-modena-imu-gnss"
ETH_MAP = REPO / "configs" / "channels" / "eth_modena.yaml"


def small_config(chunk_rows: int = 1000) -> IngestConfig:
    """The shipped ingest config with small chunks, so streaming is exercised."""
    return dataclasses.replace(load_ingest_config(), chunk_rows=chunk_rows)


def sim_frame(rng: np.random.Generator, duration_s: float = 3.0, speed_m_s: float = 44.4) -> pd.DataFrame:
    """A synthetic run in the contract's layout (a subset of the channels), 100 Hz."""
    n = int(round(duration_s * 100))
    t = np.arange(n) / 100.0
    df = pd.DataFrame({"time_s": t, "distance_m": speed_m_s * t, "speed_m_s": np.full(n, speed_m_s)})
    df["adhesion_level"] = np.where(t < duration_s / 2, 0, 3).astype(np.int8)
    df["mu"] = np.where(t < duration_s / 2, 0.55, 0.038)
    df["track_alignment_m"] = 1e-3 * np.sin(2 * np.pi * df["distance_m"] / 30.0)
    for k in (1, 2, 3, 4):
        df[f"ws{k}_lateral_creep_force_N"] = 1000.0 * rng.standard_normal(n)
        df[f"ws{k}_yaw_rate_rad_s"] = 1e-3 * rng.standard_normal(n)
        df[f"true_ws{k}_yaw_rate_rad_s"] = df[f"ws{k}_yaw_rate_rad_s"] * 0.9
    df["bogie1_lateral_acc_m_s2"] = 0.3 * rng.standard_normal(n)
    df["true_bogie1_lateral_acc_m_s2"] = df["bogie1_lateral_acc_m_s2"] * 0.95
    return df


def sim_metadata(run_id: str = "r001", **extra) -> dict:
    meta = {"run_id": run_id, "source": "sim", "vehicle": "mk3", "section": "S01", "track_seed": 1,
            "noise_seed": 2, "pass_index": 0, "speed_m_s": 44.4, "speed_kmh": 160.0,
            "irregularity_scale": 1.0, "scenario": "step_dry_to_very_low", "duration_s": 3.0,
            "sample_rate_Hz": 100, "code_version": "test"}
    meta.update(extra)
    return meta


def write_sim_run(path: Path, rng: np.random.Generator, run_id: str = "r001", **kw) -> pd.DataFrame:
    df = sim_frame(rng, **kw)
    write_parquet_atomic(df, path, sim_metadata(run_id, duration_s=float(len(df) / 100)))
    return df


CSV_MAP = {
    "format": "table", "vehicle": "mk3-42107", "section": "S01",
    "time": {"source": "t", "unit": "ms"}, "speed": {"source": "v_kmh", "unit": "km_h"},
    "label_column": "adhesion",
    "channels": [{"source": "acc_bogie1_y", "name": "bogie1_lateral_acc_m_s2", "unit": "g"},
                 {"source": "gyro_bogie1_z", "name": "bogie1_yaw_rate_rad_s", "unit": "deg_s"}],
}


def write_map(path: Path, **changes) -> Path:
    data = {**CSV_MAP, **changes}
    data = {k: v for k, v in data.items() if v is not None}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def logger_frame(rate_Hz: float = 500.0, duration_s: float = 4.0, speed_kmh: float = 72.0,
                 rng: np.random.Generator | None = None) -> pd.DataFrame:
    """A logger table in raw units: t [ms], v_kmh [km/h], acc [g], gyro [deg/s], adhesion label.

    acc = 0.1 g sin(2 pi 2 t) + 0.05 g sin(2 pi 120 t): the 120 Hz part must not survive (aliases to 20 Hz).
    """
    n = int(round(duration_s * rate_Hz))
    t = np.arange(n) / rate_Hz
    acc = 0.1 * np.sin(2 * np.pi * 2.0 * t) + 0.05 * np.sin(2 * np.pi * 120.0 * t)
    gyro = 0.5 * np.cos(2 * np.pi * 1.0 * t)
    if rng is not None:
        acc = acc + 1e-3 * rng.standard_normal(n)
    label = np.where(t < duration_s / 2, "dry", "wet")
    return pd.DataFrame({"t": t * 1000.0, "v_kmh": np.full(n, speed_kmh), "acc_bogie1_y": acc,
                         "gyro_bogie1_z": gyro, "adhesion": label})


def write_logger_csv(path: Path, df: pd.DataFrame | None = None, **kw) -> pd.DataFrame:
    df = logger_frame(**kw) if df is None else df
    df.to_csv(path, index=False)
    return df
