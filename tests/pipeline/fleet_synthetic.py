"""A synthetic fleet feature table with the issue-10 metadata contract (vehicle and model variation).

Columns as the simulator's variation branch will write them: ``vehicle_id`` (nominal ``mk3-000``),
``damper_model`` (friction | viscous | hydraulic), ``creep_model`` (polach | kalker_she),
``track_spectrum`` (b176_low | b176_high | fra4 | fra5 | fra6), drawn per vehicle, plus today's
section, pass, speed and scale. One feature, the paper's S&G magnitude, separates the levels and is
shifted by the damper family (what a model-structure artefact looks like to a classifier).
"""

import numpy as np
import pandas as pd

from pipeline.config import build_dataclass
from pipeline.splits import SplitConfig

DAMPERS = ("friction", "viscous", "hydraulic")
CREEPS = ("polach", "kalker_she")
SPECTRA = ("b176_low", "b176_high", "fra4", "fra5", "fra6")
FEATURE = "sg_magnitude__bogie1_lateral_acc_m_s2"
#: S&G magnitude per level (dry, wet, low, very low) and the shift of each damper family [-]
LEVEL_MEAN = (0.0, -0.25, -0.45, -0.6)
DAMPER_SHIFT = {"friction": 0.0, "viscous": 0.05, "hydraulic": -0.05}

SCENARIOS = {"constant_dry": 0, "constant_wet": 1, "constant_low": 2, "constant_very_low": 3}


def fleet_splits(**kw) -> SplitConfig:
    base = dict(train_sections=["S01", "S02"], unseen_sections=["S04"],
                validation={"by": "run", "fraction": 0.2, "seed": 0},
                unseen_vehicle={"vehicles": ["mk3-007"], "fraction": 0.0, "never": ["mk3-000"]},
                interpolated_conditions={"speed_bands_kmh": [[130, 180]], "scale_bands": [[0.6, 0.9]]},
                unseen_family={"axes": ["damper_model", "creep_model", "track_spectrum"]})
    base.update(kw)
    return build_dataclass(SplitConfig, base)


def fleet_table(rng: np.random.Generator, n_vehicles: int = 10, windows: int = 6) -> pd.DataFrame:
    """Windows of every vehicle x section x pass x speed x scale x constant scenario."""
    rows = []
    for v in range(n_vehicles):
        vid = f"mk3-{v:03d}"
        fam = dict(damper_model=DAMPERS[v % 3], creep_model=CREEPS[v % 2], track_spectrum=SPECTRA[v % 5])
        for section in ("S01", "S02", "S04"):
            for pass_index in (0, 1, 2):
                if section == "S04" and pass_index == 2:
                    continue
                for kmh in (100.0, 160.0, 200.0):
                    for scale in (0.5, 0.75, 1.0):
                        for scen, level in SCENARIOS.items():
                            if pass_index == 0 and scen != "constant_dry":
                                continue
                            run_id = f"{vid}_{section}_p{pass_index}_{scen}_{kmh:.0f}kmh_sc{scale:g}"
                            x = LEVEL_MEAN[level] + DAMPER_SHIFT[fam["damper_model"]] \
                                + rng.normal(0, 0.05, windows)
                            for w in range(windows):
                                rows.append(dict(
                                    run_id=run_id, section=section, pass_index=pass_index, scenario=scen,
                                    speed_m_s=kmh / 3.6 * (1.02 if pass_index == 2 else 1.0),
                                    irregularity_scale=scale, misalignment_s=0.0, vehicle_id=vid, **fam,
                                    window_start_s=5.0 * w, window_end_s=5.0 * w + 5.0,
                                    window_end_m=(5.0 * w + 5.0) * kmh / 3.6, level_change_s=np.nan,
                                    label=level, label_fraction=1.0, has_reference=True, **{FEATURE: x[w]}))
    return pd.DataFrame(rows)
