"""Usable bandwidth per channel, and which configured features a run can support.

Ingest records, per run, the input rate (catalogue ``input_rate_Hz``) and the
usable bandwidth of every channel (catalogue ``bandwidth_Hz``: a JSON object
``{channel: Hz}``). A feature that looks at content up to some frequency is
refused for a run whose channel (or whose reference's channel) has less:
:func:`unsupported_features` says which and why, :func:`refuse_unsupported`
blanks those feature columns (NaN) in a feature table and logs the reasons.

What each feature needs [Hz] (docs/ingest.md, "Low sample rates"):

- S&G and RMS of a channel, unfiltered, and the KBF estimates: ``BROADBAND_NEED_Hz``;
- S&G of a channel low-passed at ``f``: ``f``;
- band power around the kinematic frequency ``f_k = V / L_k``: ``f_k + band_halfwidth_Hz``.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

from features import kbf_model

log = logging.getLogger(__name__)

#: the bogie and wheelset modes the features look at lie below 10 Hz (configs/features.yaml,
#: the comment on raw_decimate); an unfiltered feature needs the channel up to there
BROADBAND_NEED_Hz = 10.0
#: columns of a run file that are not sensor channels (no bandwidth recorded)
NOT_CHANNELS = ("time_s", "flag_interpolated", "flag_gap", "adhesion_level", "run_id")


def channel_bandwidths(channels: Iterable[str], fast_Hz: float, slow: Mapping[str, float] | None = None
                       ) -> dict[str, float]:
    """Bandwidth of each channel of a run: ``slow`` overrides per channel, the rest get ``fast_Hz`` [Hz].

    Distance and speed derived from one another share the bandwidth of the one that was measured.
    """
    slow = dict(slow or {})
    if "speed_m_s" in slow and "distance_m" not in slow:
        slow["distance_m"] = slow["speed_m_s"]
    out = {}
    for c in channels:
        if c in NOT_CHANNELS:
            continue
        out[c] = float(slow.get(c, fast_Hz))
    return out


def encode(bw: Mapping[str, float]) -> str:
    """The catalogue's ``bandwidth_Hz`` text (sorted JSON, 3 decimals)."""
    return json.dumps({k: round(float(v), 3) for k, v in bw.items()}, sort_keys=True)


def decode(value: Any) -> dict[str, float] | None:
    """``bandwidth_Hz`` of a catalogue row as a dict, ``None`` when not recorded (full band assumed)."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value == "":
        return None
    return {k: float(v) for k, v in json.loads(value).items()}


@dataclass(frozen=True)
class FeatureNeed:
    """One configured feature: the table columns it fills, the channels it reads, the bandwidth it needs."""

    feature: str
    columns: tuple[str, ...]
    channels: tuple[str, ...]
    needed_Hz: float
    uses_reference: bool = False


@dataclass(frozen=True)
class Unsupported:
    """A feature a run cannot support, and why."""

    feature: str
    channel: str
    needed_Hz: float
    available_Hz: float | None
    reason: str


def feature_needs(cfg, kinematic_wavelength_m: float, speed_m_s: float, wheelsets: Iterable[int] | None = None
                  ) -> list[FeatureNeed]:
    """Every configured feature with its columns, channels and needed bandwidth.

    Parameters
    ----------
    cfg : the features stage config (``sg_channels``, ``lowpass_Hz``, ``stat_channels``,
        ``band_halfwidth_Hz``, ``kbf_sensor_set``, ``kbf_wheelsets``)
    kinematic_wavelength_m : the vehicle's Klingel wavelength ``L_k`` [m]
    speed_m_s : the run's speed, for the kinematic frequency ``V / L_k`` [m/s]
    """
    needs: list[FeatureNeed] = []
    for ch in cfg.sg_channels:
        variants = [("", BROADBAND_NEED_Hz)] + [(f"__lp{f:g}Hz", float(f)) for f in cfg.lowpass_Hz]
        for suffix, need in variants:
            cols = tuple(f"sg_{m}__{ch}{suffix}" for m in ("magnitude", "phase", "combined"))
            needs.append(FeatureNeed(f"sg__{ch}{suffix}", cols, (ch,), need, uses_reference=True))
    f_k = abs(speed_m_s) / kinematic_wavelength_m
    for ch in cfg.stat_channels:
        needs.append(FeatureNeed(f"rms__{ch}", (f"rms__{ch}",), (ch,), BROADBAND_NEED_Hz))
        needs.append(FeatureNeed(f"band_power__{ch}", (f"band_power__{ch}",), (ch,),
                                 f_k + cfg.band_halfwidth_Hz))
    names = kbf_model.FULL_MEASUREMENTS if cfg.kbf_sensor_set == "full" else kbf_model.REDUCED_MEASUREMENTS
    ws = list(wheelsets or cfg.kbf_wheelsets)
    # the columns of pipeline.feature_config.kbf_columns (not imported: the ingest stage would depend on it)
    kbf_cols = tuple(c for k in ws for c in (f"kbf_F_rms__ws{k}_N", f"kbf_M_rms__ws{k}_Nm", f"creep_coeff_eff__ws{k}_N",
                                             f"kbf_yaw_creep_coeff__ws{k}_N", f"creep_ml_log_kappa__ws{k}",
                                             f"creep_ml_log_kappa_run__ws{k}"))
    needs.append(FeatureNeed("kbf", kbf_cols, tuple(names), BROADBAND_NEED_Hz))
    return needs


def _check(need: FeatureNeed, bw: dict[str, float] | None, who: str) -> Unsupported | None:
    if bw is None:
        return None
    for ch in need.channels:
        have = bw.get(ch)
        if have is None:
            continue  # absent channels are the features stage's own concern (its error names them)
        if have + 1e-9 < need.needed_Hz:
            return Unsupported(need.feature, ch, need.needed_Hz, have,
                               f"{who} channel {ch} has {have:g} Hz of usable bandwidth, "
                               f"{need.feature} needs {need.needed_Hz:g} Hz")
    return None


def unsupported_features(cfg, kinematic_wavelength_m: float, run_row: Mapping[str, Any],
                         reference_row: Mapping[str, Any] | None = None) -> list[Unsupported]:
    """The configured features that the run (with its reference, for S&G) cannot support.

    Parameters
    ----------
    cfg : the features stage config
    kinematic_wavelength_m : the vehicle's Klingel wavelength [m]
    run_row, reference_row : catalogue rows (``bandwidth_Hz``, ``speed_m_s``); a row without
        ``bandwidth_Hz`` (simulated runs, datasets ingested before it existed) is full band
    """
    speed = float(run_row.get("speed_m_s") or 0.0)
    bw = decode(run_row.get("bandwidth_Hz"))
    ref_bw = decode(reference_row.get("bandwidth_Hz")) if reference_row is not None else None
    out = []
    for need in feature_needs(cfg, kinematic_wavelength_m, speed):
        bad = _check(need, bw, "the run's")
        if bad is None and need.uses_reference:
            bad = _check(need, ref_bw, f"the reference {reference_row.get('run_id')}'s" if reference_row is not None
                         else "the reference's")
        if bad is not None:
            out.append(bad)
    return out


def refuse_unsupported(table: pd.DataFrame, catalogue: pd.DataFrame, cfg, kinematic_wavelength_m: float
                       ) -> pd.DataFrame:
    """Blank (NaN) the feature columns a run cannot support; log one line per refused feature.

    ``table`` is the feature table (``run_id``, ``reference_run_id`` per window), ``catalogue``
    the dataset catalogue. Returns the table (a copy when anything was blanked).
    """
    if "bandwidth_Hz" not in catalogue or table.empty:
        return table
    rows = {str(r["run_id"]): r for r in catalogue.to_dict("records")}
    out = table
    for (run_id, ref_id), idx in table.groupby(["run_id", "reference_run_id"], sort=True).groups.items():
        row = rows.get(str(run_id))
        if row is None:
            continue
        refused = unsupported_features(cfg, kinematic_wavelength_m, row, rows.get(str(ref_id)) if ref_id else None)
        for u in refused:
            cols = [c for need in feature_needs(cfg, kinematic_wavelength_m, float(row.get("speed_m_s") or 0.0))
                    if need.feature == u.feature for c in need.columns if c in out.columns]
            if out is table:
                out = table.copy()
            out.loc[idx, cols] = np.nan
            log.warning("run %s: feature %s refused: %s", run_id, u.feature, u.reason)
    return out
