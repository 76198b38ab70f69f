"""Adapter: the ETH-PBL / SADEL on-board IMU + RTK-GNSS logger (Modena, ETR103).

Format (``tests/data/eth-modena-imu-gnss/README.md``): header-less CSV
``TIMESTAMP,DATA_TYPE,DATA`` with ``TIMESTAMP`` = ``[h]:mm:ss.ffffff`` since
power-up, ``I`` rows = 24 hex chars = 6 x int16 **little-endian** (the vendor
README says big-endian; only little-endian gives +1 g on acc Z at rest) in the
order gyro X, Y, Z, acc X, Y, Z, ``U`` rows = u-blox UBX messages in hex (NAV-PVT
``01 07`` gives date, position, ground speed at about 1 Hz), ``N`` rows = NMEA
(ignored). Rows are not strictly time-ordered, so the whole file is sorted.

The decoded raw fields are the channel map's sources: ``acc_x``, ``acc_y``,
``acc_z`` [LSB], ``gyro_x``, ``gyro_y``, ``gyro_z`` [LSB], ``gnss_ground_speed``
[mm/s], ``timestamp`` [s]. The IMU stream (~1.8 kHz) is filtered and decimated;
GNSS speed and position (``gnss_lat_deg``, ``gnss_lon_deg``) are interpolated.
"""

from __future__ import annotations

import csv
import struct
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.adapters.base import (
    ChannelMap, CorruptFileError, EmptyFileError, IngestError, SourceRun, check_kind, register,
)
from pipeline.adapters.tabular import map_chunk, require_columns, vehicle_metadata
from pipeline.adapters.normalise import sort_dedupe

IMU_FIELDS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
NAV_PVT = "b5620107"


def parse_timestamps(ts: pd.Series, path: Path) -> np.ndarray:
    """``[h]:mm:ss.ffffff`` strings to seconds since power-up [s]."""
    parts = ts.str.split(":", expand=True)
    if parts.shape[1] != 3:
        raise CorruptFileError(path, "timestamps are not [h]:mm:ss.ffffff", column="TIMESTAMP")
    try:
        h, m, s = (parts[i].astype(float).to_numpy() for i in range(3))
    except ValueError as exc:
        raise CorruptFileError(path, f"bad timestamp: {exc}", column="TIMESTAMP") from None
    return h * 3600.0 + m * 60.0 + s


def decode_imu(hex_rows: pd.Series, path: Path) -> np.ndarray:
    """Hex IMU payloads to an (n, 6) int16 array, little-endian (see module docstring) [LSB]."""
    lengths = hex_rows.str.len().to_numpy()
    bad = np.flatnonzero(lengths != 24)
    if bad.size:
        raise CorruptFileError(path, f"IMU payload of {lengths[bad[0]]} hex chars (expected 24) in "
                               f"{bad.size} row(s), first {hex_rows.iloc[bad[0]]!r}", column="DATA")
    try:
        raw = bytes.fromhex("".join(hex_rows.tolist()))
    except ValueError as exc:
        raise CorruptFileError(path, f"IMU payload is not hex: {exc}", column="DATA") from None
    return np.frombuffer(raw, dtype="<i2").reshape(-1, 6)


def decode_nav_pvt(msg_hex: str) -> dict | None:
    """One UBX NAV-PVT message (hex) to a dict, or ``None`` if truncated or its checksum fails."""
    try:
        msg = bytes.fromhex(msg_hex)
    except ValueError:
        return None
    if len(msg) < 8:
        return None
    (length,) = struct.unpack_from("<H", msg, 4)
    if length < 84 or len(msg) < 8 + length:
        return None
    ck_a = ck_b = 0
    for byte in msg[2:6 + length]:  # UBX 8-bit Fletcher checksum over class, id, length, payload
        ck_a = (ck_a + byte) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    if (ck_a, ck_b) != (msg[6 + length], msg[7 + length]):
        return None
    p = msg[6:6 + length]
    year, month, day = struct.unpack_from("<HBB", p, 4)
    fix_type, _, _, num_sv = struct.unpack_from("<BBBB", p, 20)
    lon, lat = struct.unpack_from("<ii", p, 24)
    (g_speed,) = struct.unpack_from("<i", p, 60)
    return {"date": f"{year:04d}-{month:02d}-{day:02d}", "fix_type": fix_type, "num_sv": num_sv,
            "gnss_lon_deg": lon * 1e-7, "gnss_lat_deg": lat * 1e-7, "gnss_ground_speed": float(g_speed)}


@register("eth_imu_gnss", (".csv",))
def open_eth(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """An ETH IMU+GNSS log as one sorted IMU chunk plus a slow GNSS frame."""
    check_kind(path, ("text",), "ETH logger CSV")
    try:
        # whole lines with the fast C reader, then split on the first two commas (NMEA rows have more)
        lines = pd.read_csv(path, header=None, names=["line"], sep="\x1f", dtype=str, engine="c",
                            quoting=csv.QUOTE_NONE, skip_blank_lines=True)["line"]
    except pd.errors.EmptyDataError:
        raise EmptyFileError(path, "file has no rows") from None
    df = lines.str.split(",", n=2, expand=True)
    if df.shape[1] != 3:
        raise CorruptFileError(path, "expected rows TIMESTAMP,DATA_TYPE,DATA")
    df.columns = ["TIMESTAMP", "DATA_TYPE", "DATA"]
    df = df.dropna(subset=["TIMESTAMP", "DATA_TYPE"])
    t = parse_timestamps(df["TIMESTAMP"], path)
    kind = df["DATA_TYPE"].str.strip().to_numpy()
    imu = kind == "I"
    if not imu.any():
        raise EmptyFileError(path, "no IMU ('I') rows", column="DATA_TYPE")
    counts = decode_imu(df["DATA"][imu], path).astype(float)
    raw = pd.DataFrame(counts, columns=list(IMU_FIELDS))
    raw.insert(0, "timestamp", t[imu])
    pvt = (kind == "U") & df["DATA"].fillna("").str.lower().str.startswith(NAV_PVT).to_numpy()
    gnss_rows = [(ti, decode_nav_pvt(d)) for ti, d in zip(t[pvt], df["DATA"][pvt])]
    good = [(ti, g) for ti, g in gnss_rows if g is not None]
    if not good:
        raise IngestError(path, "no valid UBX NAV-PVT (01 07) message: no GNSS speed", column="DATA")
    gnss = pd.DataFrame([{"timestamp": ti, **g} for ti, g in good]).sort_values("timestamp", kind="stable")
    raw["gnss_ground_speed"] = np.nan  # present for require_columns; speed comes from the slow frame
    require_columns(path, raw.columns, cmap, what="decoded field")
    factors = cmap.factors()
    chunk = map_chunk(raw, cmap, factors, path, 0).drop(columns=["speed_m_s", "distance_m"], errors="ignore")
    chunk, n_dup = sort_dedupe(chunk, str(path))
    slow = pd.DataFrame({
        "time_s": gnss["timestamp"].to_numpy() * factors["time_s"],
        "speed_m_s": gnss["gnss_ground_speed"].to_numpy() * factors.get("speed_m_s", 1e-3),
        "gnss_lat_deg": gnss["gnss_lat_deg"].to_numpy(),
        "gnss_lon_deg": gnss["gnss_lon_deg"].to_numpy(),
    }).drop_duplicates("time_s")
    n_backward = int((np.diff(t) < 0).sum())
    meta = vehicle_metadata(path, cmap, date=cmap.date or gnss["date"].iloc[0])
    meta.update({"logger": "eth_imu_gnss", "n_backward_timestamps": n_backward,
                 "n_duplicate_rows_dropped": n_dup, "n_gnss_fixes": len(good),
                 "n_gnss_bad_messages": len(gnss_rows) - len(good)})
    return SourceRun(source="vehicle", metadata=meta, chunks=iter([chunk]), slow=slow, sorted_in_memory=True)
