"""The pure core of scoring: featurized runs in, their window scores out (no I/O).

:func:`score_partition` scores one run: featurize against its reference (the featurizer the
model was trained on), build the model's input from its contract (:mod:`pipeline.model_io`),
tabulate the class probabilities. :func:`score_runs` does the same for several runs with one
model call for all their windows (what a partition of :mod:`pipeline.scoring` does).
Columns: :data:`WINDOW_COLUMNS` (docs/scoring.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES
from pipeline.model_io import model_input
from pipeline.sections import PROBA_COLUMNS, run_time_of
from railsim.params import AdhesionLevel

#: columns of windows.parquet, in order (docs/scoring.md)
WINDOW_COLUMNS = [
    "run_id", "source", "vehicle", "section", "pass_index", "run_time",
    "window_start_s", "window_end_s", "window_start_m", "window_end_m",
    "has_reference", "reference_run_id", "predicted_level", "predicted_label", "confidence",
    *PROBA_COLUMNS, "ood_score", "ood", "label",
]


def _split_features(result: Any) -> tuple[pd.DataFrame, np.ndarray | None]:
    if hasattr(result, "table"):
        return result.table, getattr(result, "raw", None)
    table, raw = result
    return table, raw


def score_partition(run_df: pd.DataFrame, run_meta: Mapping[str, Any],
                    ref: tuple[pd.DataFrame, Mapping[str, Any]] | None, model: Any, cfg: Any,
                    featurize_fn: Callable, report: dict | None = None) -> pd.DataFrame:
    """Window scores of one run: featurize against its reference, predict, tabulate.

    Parameters
    ----------
    run_df : DataFrame
        The run in the docs/contracts.md run-file format (100 Hz).
    run_meta : mapping
        Its metadata (run_id, source, vehicle, section, pass_index, ...).
    ref : (DataFrame, mapping) or None
        The section's dry reference run and its metadata; None scores with the
        reference-free features only (rows get ``has_reference`` False).
    model : LoadedModel
        ``predict_proba``, ``classes_`` (adhesion levels 0-3) and ``input``, the model's
        input contract (:class:`pipeline.model_io.ModelInput`).
    cfg : pipeline.scoring.ScoreConfig
        (unused by the per-run core; kept so that every scorer has one signature)
    featurize_fn : callable
        ``featurize_fn(run_df, run_meta, ref_df, ref_meta)`` returning the
        feature table and raw windows (``pipeline.feature_table.featurize_run`` with
        its config and vehicle bound).
    report : dict, optional
        Filled with ``missing_inputs``: the model's input columns that are NaN in every window
        of the run for a reason other than a missing reference (e.g. the KBF columns of a run
        whose logger lacks the wheelset sensors), so the summary can flag them.

    Returns
    -------
    DataFrame
        One row per window with the columns :data:`WINDOW_COLUMNS`.
    """
    return score_runs([featurize_one(run_df, run_meta, ref, featurize_fn)], model,
                      reports=None if report is None else [report])[0]


@dataclass
class RunWindows:
    """One run featurized and not yet predicted: what :func:`score_runs` needs of it (not the run itself)."""

    meta: Mapping[str, Any]
    has_ref: bool
    ref_meta: Mapping[str, Any] | None
    features: pd.DataFrame
    raw: np.ndarray | None
    window_section: np.ndarray | None  #: a map-matched run's section per window, else None


def featurize_one(run_df: pd.DataFrame, run_meta: Mapping[str, Any],
                  ref: tuple[pd.DataFrame, Mapping[str, Any]] | None, featurize_fn: Callable) -> RunWindows:
    """A run's features against its reference (``featurize_fn``, see :func:`score_partition`)."""
    ref_df, ref_meta = ref if ref is not None else (None, None)
    try:
        features, raw = _split_features(featurize_fn(run_df, run_meta, ref_df, ref_meta))
    except KeyError as exc:
        raise ValueError(f"run {run_meta.get('run_id')}: missing channel {exc}") from None
    section = None
    if "matched_section" in run_df and len(features):  # a map-matched run (pipeline.positions): section per window
        centre_s = 0.5 * (features["window_start_s"].to_numpy(float) + features["window_end_s"].to_numpy(float))
        t = run_df["time_s"].to_numpy(float)
        section = run_df["matched_section"].to_numpy(object)[np.clip(np.searchsorted(t, centre_s), 0, len(t) - 1)]
    return RunWindows(run_meta, ref is not None, ref_meta, features, raw, section)


def score_runs(runs: Sequence[RunWindows], model: Any, reports: Sequence[dict] | None = None) -> list[pd.DataFrame]:
    """Window scores of several featurized runs, with one ``predict_proba`` call for all their windows.

    The same rows as :func:`score_partition` run by run (one model call per run costs ~25 ms of
    fixed overhead in the CNN, more than its 100 windows); ``reports[i]`` as its ``report``.
    """
    proba, ood_score, ood = _predict(runs, model, reports)
    bounds = np.cumsum([0] + [len(r.features) for r in runs])
    return [_window_table(r, proba[bounds[i]:bounds[i + 1]], ood_score[bounds[i]:bounds[i + 1]],
                          ood[bounds[i]:bounds[i + 1]]) for i, r in enumerate(runs)]


def score_table(runs: Sequence[RunWindows], model: Any, reports: Sequence[dict] | None = None) -> pd.DataFrame:
    """``pd.concat(score_runs(runs, model, reports), ignore_index=True)`` built as one table.

    One DataFrame constructor for all the runs: a table per run cost ~24 ms of pandas overhead a run
    (its string columns converted one run at a time), more than its features. The same rows, values
    and dtypes (tested against :func:`score_runs`); a partition with a run without windows takes
    :func:`score_runs`' route (the dtypes pandas gives an empty run's columns are its own).
    """
    proba, ood_score, ood = _predict(runs, model, reports)
    if not runs:
        return pd.DataFrame(columns=WINDOW_COLUMNS)
    counts = [len(r.features) for r in runs]
    bounds = np.cumsum([0] + counts)
    if min(counts) == 0:
        return pd.concat([_window_table(r, proba[bounds[i]:bounds[i + 1]], ood_score[bounds[i]:bounds[i + 1]],
                                        ood[bounds[i]:bounds[i + 1]]) for i, r in enumerate(runs)], ignore_index=True)
    parts = [_window_columns(r) for r in runs]
    cols: dict[str, Any] = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    cols["run_time"] = _run_time_column([run_time_of(r.meta) for r in runs], counts)
    cols.update(_prediction_columns(proba, ood_score, ood))
    return pd.DataFrame(cols)[WINDOW_COLUMNS]


def _predict(runs: Sequence[RunWindows], model: Any, reports: Sequence[dict] | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(probabilities (n, 4), ood_score, ood) of all the runs' windows, in run order: one model call."""
    inputs = [model_input(model.input, r.features, r.raw) if len(r.features) else None for r in runs]
    for i, (r, X) in enumerate(zip(runs, inputs)):
        if reports is not None and X is not None:
            has_ref = r.features["has_reference"].to_numpy(bool) if "has_reference" in r.features else [r.has_ref]
            reports[i]["missing_inputs"] = missing_inputs(X, has_reference=bool(np.any(has_ref)))
    todo = [X for X in inputs if X is not None]
    proba = np.zeros((0, len(LEVEL_NAMES)))
    ood_score, ood = np.zeros(0), np.zeros(0, dtype=bool)
    if todo:
        X = pd.concat(todo, ignore_index=True) if isinstance(todo[0], pd.DataFrame) else np.concatenate(todo)
        proba = _class_probabilities(model, X)
        detector = getattr(model, "ood", None)
        run_of = np.repeat(np.arange(len(runs)), [len(r.features) if Xi is not None else 0 for r, Xi in zip(runs, inputs)])
        flags = None if detector is None else detector.flag(  # models/ood.py; runs: a run-aggregated part
            X, extra=_ood_extra(detector, [r.features for r, Xi in zip(runs, inputs) if Xi is not None]), runs=run_of)
        # NaN / False: the model has no detector
        ood_score, ood = flags if flags is not None else (np.full(len(proba), np.nan), np.zeros(len(proba), bool))
    return proba, ood_score, ood


def _ood_extra(detector: Any, tables: Sequence[pd.DataFrame]) -> pd.DataFrame | None:
    """The feature tables, rows aligned with the model input, for the detector's consistency part; None where
    no table holds any of its columns (a raw-window model's featurizer: the detector then ignores the table,
    and concatenating the tables cost ~1 CPU-s on the default grid)."""
    columns = tuple(getattr(detector, "extra_columns", ()) or ())
    if getattr(detector, "extra", None) is None or not any(c in t for t in tables for c in columns):
        return None
    return pd.concat(tables, ignore_index=True)


def _class_probabilities(model: Any, X: Any) -> np.ndarray:
    """(n, 4) probabilities of the adhesion levels from the model's ``classes_`` order."""
    p = np.asarray(model.predict_proba(X), dtype=float)
    proba = np.zeros((p.shape[0], len(LEVEL_NAMES)))
    classes = [int(c) for c in getattr(model, "classes_", range(p.shape[1]))]
    for j, c in enumerate(classes):
        if not 0 <= c < len(LEVEL_NAMES):
            raise ValueError(f"model class {c} is not an adhesion level 0-3")
        proba[:, c] = p[:, j]
    return proba


_LABELS = np.array([AdhesionLevel(i).label for i in range(len(LEVEL_NAMES))], dtype=object)


def _window_table(r: RunWindows, proba: np.ndarray, ood_score: np.ndarray, ood: np.ndarray) -> pd.DataFrame:
    """The :data:`WINDOW_COLUMNS` rows of one run (one DataFrame constructor: column assignment cost ~15 ms a run)."""
    return pd.DataFrame({**_window_columns(r), "run_time": run_time_of(r.meta),
                         **_prediction_columns(proba, ood_score, ood)})[WINDOW_COLUMNS]


def _prediction_columns(proba: np.ndarray, ood_score: np.ndarray, ood: np.ndarray) -> dict[str, np.ndarray]:
    """predicted_level/_label, confidence, the probabilities and the OOD columns of windows."""
    level = proba.argmax(axis=1).astype("int8")
    cols: dict[str, Any] = {"predicted_level": level, "predicted_label": _LABELS[level],
                            "confidence": proba.max(axis=1) if len(proba) else np.zeros(0)}
    cols.update({col: proba[:, j] for j, col in enumerate(PROBA_COLUMNS)})
    cols.update(ood_score=np.asarray(ood_score, float), ood=np.asarray(ood, bool))
    return cols


def _window_columns(r: RunWindows) -> dict[str, np.ndarray]:
    """A run's :data:`WINDOW_COLUMNS` that do not come from the model, as numpy arrays (its scalars
    repeated; ``run_time`` aside: a scalar in :func:`_window_table`, :func:`_run_time_column` in
    :func:`score_table`)."""
    features, meta, n = r.features, r.meta, len(r.features)
    section = np.full(n, str(meta.get("section", "") or ""), dtype=object)
    if r.window_section is not None:
        section = np.where(r.window_section != "", r.window_section, section)
    label = features["label"].to_numpy(float) if "label" in features else np.full(n, np.nan)
    return {
        "run_id": np.full(n, str(meta.get("run_id")), dtype=object),
        "source": np.full(n, str(meta.get("source", "")), dtype=object),
        # the individual vehicle (a simulated fleet's vehicle_id; a real run's vehicle), not its class
        "vehicle": np.full(n, str(meta.get("vehicle_id") or meta.get("vehicle", "")), dtype=object),
        "section": section.astype(object),
        "pass_index": np.full(n, _int_or(meta.get("pass_index"), -1), dtype=np.int64),
        **{c: features[c].to_numpy(float) if n else np.zeros(0)
           for c in ("window_start_s", "window_end_s", "window_start_m", "window_end_m")},
        "has_reference": (features["has_reference"].to_numpy(bool) if "has_reference" in features
                          else np.full(n, r.has_ref)),
        "reference_run_id": (features["reference_run_id"].astype(str).to_numpy().astype(object)
                             if "reference_run_id" in features
                             else np.full(n, str((r.ref_meta or {}).get("run_id", "")), dtype=object)),
        "label": np.where(np.isfinite(label), label, -1).astype("int8"),  # -1: unlabelled
    }


_UNITS = ("s", "ms", "us", "ns")


def _run_time_column(times: Sequence[pd.Timestamp], counts: Sequence[int]) -> np.ndarray:
    """Each run's start time repeated over its windows, in the unit ``pd.concat`` of one table per run gives:
    the finest of the runs' (a run without a time is NaT, which pandas stores in ns)."""
    units = ["ns" if t is pd.NaT else t.unit for t in times]
    unit = max(units, key=_UNITS.index)
    values = np.array([np.datetime64("NaT", unit) if t is pd.NaT else t.as_unit(unit).to_datetime64() for t in times],
                      dtype=f"M8[{unit}]")
    return np.repeat(values, counts)


#: feature columns that are NaN by design when a run has no dry reference (flagged as reference-free instead)
_REFERENCE_COLUMNS = ("sg_", "speed_ratio_to_reference")


def missing_inputs(X: Any, has_reference: bool) -> list[str]:
    """Columns of a feature-table input that hold no finite value at all (reference columns aside when
    the run has no reference); raw-window inputs have none."""
    if not isinstance(X, pd.DataFrame):
        return []
    empty = [str(c) for c in X.columns if not np.isfinite(pd.to_numeric(X[c], errors="coerce")).any()]
    return empty if has_reference else [c for c in empty if not c.startswith(_REFERENCE_COLUMNS)]


def _int_or(value: Any, default: int) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return default
    return int(f) if np.isfinite(f) else default


