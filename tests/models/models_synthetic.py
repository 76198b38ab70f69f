"""Synthetic window feature tables shaped like docs/contracts.md section 3 (no real features yet).

Levels are constant per run. The S&G magnitude of bogie 1 falls with the level
(means below) plus Gaussian noise; the KBF creep-moment RMS falls with the level
(log-normal noise); rows without a reference run have NaN in the reference-
dependent ``sg_*`` columns.
"""

import numpy as np
import pandas as pd

SG = "sg_magnitude__bogie1_lateral_acc_m_s2"
#: S&G magnitude mean per level (dry, wet, low, very low) [-]; made up, monotone
SG_MEANS = (0.0, -0.3, -0.5, -0.65)
SG_NOISE = 0.05
#: KBF creep-moment RMS per level [N m]; the paper's dry/very-low 2900/310 N m with interpolated middles
M_RMS = (2900.0, 1500.0, 700.0, 310.0)


def make_feature_table(rng: np.random.Generator, n_runs: int = 24, windows_per_run: int = 40,
                       no_reference_fraction: float = 0.1) -> pd.DataFrame:
    """Feature table with ``n_runs`` constant-level runs, levels cycling 0..3."""
    rows = []
    for r in range(n_runs):
        level = r % 4
        speed = 27.78 if (r // 4) % 2 == 0 else 55.56
        n = windows_per_run
        start = np.arange(n) * 1.0
        has_ref = rng.random(n) >= no_reference_fraction
        sg = SG_MEANS[level] + SG_NOISE * rng.standard_normal(n)
        phase = 0.02 * rng.standard_normal(n)
        sg[~has_ref] = np.nan
        phase[~has_ref] = np.nan
        rows.append(pd.DataFrame({
            "run_id": f"r{r:03d}", "section": f"S{r // 8:02d}", "source": "sim", "speed_m_s": speed,
            "irregularity_scale": 1.0, "scenario": f"constant_{level}", "pass_index": 0,
            "window_start_s": start, "window_end_s": start + 5.0,
            "window_start_m": start * speed, "window_end_m": (start + 5.0) * speed,
            "reference_run_id": np.where(has_ref, "ref", ""), "has_reference": has_ref,
            SG: sg, "sg_phase__bogie1_lateral_acc_m_s2": phase,
            "kbf_M_rms__ws1_Nm": M_RMS[level] * np.exp(0.15 * rng.standard_normal(n)),
            "rms__bogie1_lateral_acc_m_s2": 0.05 * np.exp(0.2 * rng.standard_normal(n)),
            "label": np.full(n, level, dtype=np.int64), "label_fraction": np.ones(n),
        }))
    return pd.concat(rows, ignore_index=True)


FEATURES = [SG, "sg_phase__bogie1_lateral_acc_m_s2", "kbf_M_rms__ws1_Nm", "rms__bogie1_lateral_acc_m_s2"]
