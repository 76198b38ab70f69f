"""Which dry run is the reference of a run: the policy and its selection.

A run is compared with a dry reference run over the same track section
(Sprague & Geers, paper sec. III): :func:`select_reference` picks it from a
catalogue by section, irregularity scale and nearest speed, never the run
itself. Used by the features stage, scoring (against a reference library) and
retraining alike, so all three pair runs the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pandas as pd

REFERENCE_SCENARIO = "constant_dry"


@dataclass(frozen=True)
class ReferencePolicy:
    """How a dry reference run is chosen for a run (same section always)."""

    max_speed_difference: float = 0.10
    same_irregularity_scale: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_speed_difference < 1.0:
            raise ValueError(f"max_speed_difference must be in [0, 1), got {self.max_speed_difference!r}")


def reference_mask(catalogue: pd.DataFrame) -> np.ndarray:
    """Runs that may serve as a dry reference: constant-dry simulated runs, or runs flagged ``dry_reference``."""
    mask = np.zeros(len(catalogue), dtype=bool)
    if "scenario" in catalogue:
        scen = catalogue["scenario"].astype(object)
        has = scen.notna().to_numpy() & (scen.astype(str) != "").to_numpy()
        mask |= has & (scen.astype(str) == REFERENCE_SCENARIO).to_numpy()
    else:
        has = np.zeros(len(catalogue), dtype=bool)
    if "dry_reference" in catalogue:
        flag = catalogue["dry_reference"].astype("boolean").fillna(False).to_numpy(dtype=bool)
        mask |= ~has & flag
    return mask


def select_reference(catalogue: pd.DataFrame, run_row: Mapping[str, Any],
                     exclude_run_id: str | None = None, policy: ReferencePolicy = ReferencePolicy()) -> str | None:
    """The run_id of the dry reference for ``run_row``, or None.

    Candidates: reference-eligible runs (:func:`reference_mask`) of the same
    section, optionally the same irregularity scale, never the run itself, with a
    speed within ``policy.max_speed_difference`` (relative). Among them the nearest
    speed wins, then the lowest ``pass_index`` (the dedicated reference pass), then
    the run_id. For many runs against one catalogue: :class:`ReferenceCandidates`.
    """
    return ReferenceCandidates(catalogue).select(run_row, exclude_run_id=exclude_run_id, policy=policy)


class ReferenceCandidates:
    """:func:`select_reference` against one catalogue, for many runs: the catalogue's eligibility mask and
    columns are taken out once (per run they cost ~10 ms of pandas, a scoring call chooses one per run)."""

    def __init__(self, catalogue: pd.DataFrame):
        self.catalogue = catalogue
        self._columns: dict[str, Any] | None = None

    def _arrays(self) -> dict[str, Any]:
        if self._columns is None:
            cat = self.catalogue
            self._columns = {
                "mask": reference_mask(cat), "ids": cat["run_id"].to_numpy(dtype=object),
                "section": cat["section"].to_numpy(dtype=object),
                "scale": (cat["irregularity_scale"].to_numpy(dtype=float) if "irregularity_scale" in cat else None),
                "speed": cat["speed_m_s"].to_numpy(dtype=float),
                "passes": (cat["pass_index"].fillna(0).to_numpy(dtype=float) if "pass_index" in cat
                           else np.zeros(len(cat)))}
        return self._columns

    def select(self, run_row: Mapping[str, Any], exclude_run_id: str | None = None,
               policy: ReferencePolicy = ReferencePolicy()) -> str | None:
        """:func:`select_reference` of ``run_row`` against this catalogue."""
        run_id = run_row.get("run_id")
        exclude = {run_id, exclude_run_id} - {None}
        section = run_row.get("section")
        speed = float(run_row.get("speed_m_s", np.nan))
        if section is None or (isinstance(section, float) and np.isnan(section)) or self.catalogue.empty \
                or not np.isfinite(speed):
            return None
        a = self._arrays()
        ids = a["ids"]
        mask = a["mask"] & (a["section"] == section) & ~np.isin(ids, list(exclude))
        scale = run_row.get("irregularity_scale")
        if policy.same_irregularity_scale and a["scale"] is not None and scale is not None \
                and not pd.isna(scale):
            mask &= np.isclose(a["scale"], float(scale))
        rel = np.abs(a["speed"] - speed) / speed
        mask &= rel <= policy.max_speed_difference + 1e-12
        if not mask.any():
            return None
        passes = a["passes"]
        idx = np.flatnonzero(mask)
        best = min(idx, key=lambda i: (rel[i], passes[i], str(ids[i])))
        return str(ids[best])


def plan_references(catalogue: pd.DataFrame, policy: ReferencePolicy) -> list[tuple[str, str | None]]:
    """(run_id, reference run_id or None) for every run of the catalogue, in a stable order."""
    rows = catalogue.sort_values("run_id").to_dict("records")
    references = ReferenceCandidates(catalogue[reference_mask(catalogue)])  # once, not per run
    return [(str(r["run_id"]), references.select(r, policy=policy)) for r in rows]
