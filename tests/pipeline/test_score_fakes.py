"""Stand-ins for the dataset, featurizer and model, shared by the scoring tests (no tests here).

Run as a script (``python test_score_fakes.py OUT ENGINE DELAY_S``) it scores the fake
fleet into OUT: the SIGKILL resume test drives it in a subprocess.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

FS_HZ = 100.0
SPEED_M_S = 200 / 3.6  # 200 km/h


def _level_profile(distance_m: np.ndarray, section: str, pass_index: int) -> np.ndarray:
    """A known level along the track: dry, then a low-adhesion patch whose level depends on the pass."""
    level = np.zeros(len(distance_m), dtype=np.int8)
    patch = (distance_m > 800.0) & (distance_m < 1600.0)
    level[patch] = 1 + (pass_index + (section == "S02")) % 3
    return level


class FakeSource:
    """An in-memory fleet: ``n_runs`` runs over sections S01-S03; S03 has no dry reference."""

    def __init__(self, n_runs: int = 8, duration_s: float = 40.0, seed: int = 7):
        self.n_runs, self.duration_s, self.seed = n_runs, duration_s, seed

    def _meta(self, i: int) -> dict:
        section = ("S01", "S02", "S03")[i % 3]
        return {"run_id": f"r{i:03d}", "source": "vehicle", "vehicle": "mk3-fake", "section": section,
                "pass_index": i // 3, "speed_m_s": SPEED_M_S, "start_time_utc": f"2026-11-{1 + i % 28:02d}T06:00:00Z"}

    def catalogue(self) -> pd.DataFrame:
        return pd.DataFrame([self._meta(i) for i in range(self.n_runs)])

    def read_run(self, run_id: str):
        i = int(run_id[1:])
        meta = self._meta(i)
        rng = np.random.default_rng([self.seed, i])
        n = int(self.duration_s * FS_HZ)
        t = np.arange(n) / FS_HZ
        d = SPEED_M_S * t
        level = _level_profile(d, meta["section"], meta["pass_index"])
        acc = (1.0 + 0.5 * level) * rng.standard_normal(n)
        return pd.DataFrame({"time_s": t, "distance_m": d, "speed_m_s": SPEED_M_S, "acc_m_s2": acc,
                             "adhesion_level": level}), meta

    def reference_id(self, run_meta):
        return None if run_meta["section"] == "S03" else f"ref-{run_meta['section']}"

    def read_reference(self, ref_id: str):
        rng = np.random.default_rng([self.seed, 999])
        n = int(self.duration_s * FS_HZ)
        t = np.arange(n) / FS_HZ
        return pd.DataFrame({"time_s": t, "distance_m": SPEED_M_S * t, "acc_m_s2": rng.standard_normal(n)}), \
            {"run_id": ref_id}


def fake_featurize(run_df, run_meta, ref_df, ref_meta, window_s: float = 5.0, delay_s: float = 0.0):
    """5 s windows, stride 5 s: RMS of ``acc_m_s2``, its ratio to the reference's RMS, majority label."""
    if delay_s:
        time.sleep(delay_s)
    if "acc_m_s2" not in run_df:
        raise ValueError(f"run {run_meta['run_id']}: missing channel acc_m_s2")
    win = int(window_s * FS_HZ)
    nw = len(run_df) // win
    x = run_df["acc_m_s2"].to_numpy()[: nw * win].reshape(nw, win)
    rms = np.sqrt((x ** 2).mean(axis=1))
    if ref_df is not None:
        r = ref_df["acc_m_s2"].to_numpy()[: nw * win].reshape(nw, win)
        ratio = rms / np.sqrt((r ** 2).mean(axis=1))
    else:
        ratio = np.full(nw, np.nan)
    lv = run_df["adhesion_level"].to_numpy()[: nw * win].reshape(nw, win)
    label = np.array([np.bincount(row, minlength=4).argmax() for row in lv])
    t, d = run_df["time_s"].to_numpy(), run_df["distance_m"].to_numpy()
    starts = np.arange(nw) * win
    table = pd.DataFrame({
        "window_start_s": t[starts], "window_end_s": t[starts + win - 1] + 1 / FS_HZ,
        "window_start_m": d[starts], "window_end_m": d[starts + win - 1],
        "reference_run_id": (ref_meta or {}).get("run_id", "") if ref_df is not None else "",
        "has_reference": ref_df is not None, "rms__acc_m_s2": rms, "sg_ratio__acc": ratio, "label": label,
    })
    raw = x[:, None, :].astype(np.float32)
    return table, raw


class FakeModel:
    """Gaussian class likelihoods on the RMS (class k centred on 1 + 0.5 k): a deterministic classifier."""

    classes_ = np.array([0, 1, 2, 3])

    def __init__(self, feature_columns=("rms__acc_m_s2",), width: float = 0.15):
        from pipeline.model_io import ModelInput

        self.feature_columns_ = list(feature_columns)
        self.input = ModelInput(kind="features", feature_columns=tuple(feature_columns))  # the input contract
        self.width = width

    def predict_proba(self, X):
        x = np.asarray(X[self.feature_columns_[0]], dtype=float)[:, None]
        logit = -0.5 * ((x - (1.0 + 0.5 * self.classes_[None, :])) / self.width) ** 2
        p = np.exp(logit - logit.max(axis=1, keepdims=True))
        return p / p.sum(axis=1, keepdims=True)


def featurizer(delay_s: float = 0.0):
    return functools.partial(fake_featurize, delay_s=delay_s)


def score_fake(out, engine_name: str = "serial", delay_s: float = 0.0, n_runs: int = 8, runs_per_partition: int = 1,
               n_workers: int = 2, restart: bool = False, report: bool = True):
    """Score the fake fleet into ``out`` with the named engine (serial, local, dask)."""
    from pipeline.engines import SerialEngine, make_engine
    from pipeline.scoring import ScoreConfig
    from pipeline.stages.score import run

    cfg = ScoreConfig(bin_length_m=400.0, runs_per_partition=runs_per_partition, n_workers=n_workers)
    if engine_name == "serial":
        engine = SerialEngine()
    elif engine_name == "dask":
        engine = make_engine("dask", n_workers=n_workers, processes=False)
    else:
        engine = make_engine("local", n_workers=n_workers)
    with engine:
        return run(cfg, FakeSource(n_runs=n_runs), FakeModel(), out, featurizer(delay_s), engine=engine,
                   model_id="fake", restart=restart, report=report)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import test_score_fakes as fakes  # pickle by this module's name, not __main__

    out, engine_name, delay = sys.argv[1], sys.argv[2], float(sys.argv[3])
    fakes.score_fake(out, engine_name, delay_s=delay, n_runs=int(sys.argv[4]) if len(sys.argv) > 4 else 8)
    print("done")
