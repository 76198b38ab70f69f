"""Model code: labels, the paper's threshold baseline, calibrated gradient boosting, a 1-D CNN.

Pure: arrays/DataFrames in, arrays out; no file I/O (persistence is
``pipeline.model_io``). Heavy imports (sklearn ensembles, torch) happen only
when a family is built, so ``import models`` is light.
"""

from models.factory import FAMILIES, make_model, model_class
from models.labels import ALL_LEVELS, LEVEL_NAMES, LOW_ADHESION_LEVELS, is_low_adhesion, low_adhesion_score

__all__ = ["FAMILIES", "make_model", "model_class", "ALL_LEVELS", "LEVEL_NAMES", "LOW_ADHESION_LEVELS",
           "is_low_adhesion", "low_adhesion_score"]
