"""Adapter: a recording folder, one CSV per sensor (phone sensor-logger exports and the like).

A map with ``format: recording`` lists the sensor files of one recording
(``recording.files``: a file-name glob, its time column and channels, ``slow: true`` for
GNSS-rate streams) and the side files to skip (``recording.ignore``). Each folder that
holds the map's sensor files is one input and one run, named after the folder (three
``Accelerometer.csv`` in three folders are three runs). The files are joined on their
clocks: the first fast file is the run's clock, the other fast files are linearly
interpolated onto its times (list the fastest sensor first), slow files become the
run's slow frame (interpolated onto the output grid). A slow file's negative speed is
"invalid" (the Sensor Logger convention) and is dropped. Files are read whole.
"""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.adapters.base import (
    ChannelMap, ChannelSpec, ColumnSpec, EmptyFileError, IngestError, MissingColumnError, SensorFile, SourceRun,
    check_kind, register,
)
from pipeline.adapters.csvcheck import check_rows, read_head
from pipeline.adapters.kinematics import speed_from_positions
from pipeline.adapters.orientation import apply_orientation
from pipeline.adapters.tabular import map_chunk, metadata_fields, require_columns, vehicle_metadata
from pipeline.adapters.textfields import EpochAxis
from pipeline.adapters.normalise import sort_dedupe
from pipeline.storage import file_sha256


@dataclass(frozen=True)
class PartMap:
    """The table-map view of one sensor file (what the CSV helpers read from a map)."""

    time: ColumnSpec
    channels: list[ChannelSpec]
    speed: ColumnSpec | None
    csv_delimiter: str
    value_strip: str
    max_line_bytes: int
    source_path: str
    distance: None = None
    distance_step_m: None = None
    sample_rate_Hz: None = None
    label_column: None = None
    skip_rows: int = 0
    header_regex: None = None
    preamble: dict = field(default_factory=dict)
    path_fields: dict = field(default_factory=dict)
    distance_referenced: bool = False

    source_columns = ChannelMap.source_columns
    factors = ChannelMap.factors


def _part(cmap: ChannelMap, sensor: SensorFile) -> PartMap:
    return PartMap(time=sensor.time, channels=list(sensor.channels), speed=sensor.speed,
                   csv_delimiter=cmap.csv_delimiter, value_strip=cmap.value_strip,
                   max_line_bytes=cmap.max_line_bytes, source_path=cmap.source_path)


def is_side_file(path: Path, cmap: ChannelMap) -> bool:
    """True for a file the recording map ignores (``recording.ignore`` globs on the file name)."""
    return any(fnmatch.fnmatch(path.name, pat) for pat in cmap.recording.ignore)


def _is_sensor_file(path: Path, cmap: ChannelMap) -> bool:
    return any(fnmatch.fnmatch(path.name, f.file) for f in cmap.recording.files)


def group_recordings(files: list[Path], cmap: ChannelMap) -> tuple[list[Path], list[Path]]:
    """Inputs of a recording map: (recording folders and stray files, side files skipped).

    A folder holding a sensor file is one input; side files are skipped (never rejected);
    any other file stays an input, which the adapter rejects naming why.
    """
    inputs: dict[Path, None] = {}
    side = []
    for f in files:
        if f.is_dir():
            inputs[f] = None
        elif is_side_file(f, cmap):
            side.append(f)
        elif _is_sensor_file(f, cmap):
            inputs[f.parent] = None
        else:
            inputs[f] = None
    return list(inputs), side


def _sensor_path(folder: Path, sensor: SensorFile) -> Path | None:
    hits = sorted(p for p in folder.iterdir() if p.is_file() and fnmatch.fnmatch(p.name, sensor.file))
    if len(hits) > 1:
        raise IngestError(folder, f"{len(hits)} files match recording file {sensor.file!r}: "
                          f"{', '.join(p.name for p in hits)}")
    return hits[0] if hits else None


def recording_sha256(folder: Path, cmap: ChannelMap) -> str:
    """Content hash of a recording: SHA-256 over the names and hashes of its sensor files."""
    h = hashlib.sha256()
    for sensor in cmap.recording.files:
        p = _sensor_path(folder, sensor)
        if p is not None:
            h.update(f"{p.name}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


def _read_sensor(path: Path, part: PartMap, axis: EpochAxis | None) -> pd.DataFrame:
    check_kind(path, ("text",), "CSV")
    head = read_head(path, part)
    require_columns(path, head.header, part)
    if check_rows(path, part, head) == 0:
        raise EmptyFileError(path, "CSV has a header but no data rows")
    raw = pd.read_csv(path, sep=part.csv_delimiter, usecols=part.source_columns(), engine="c",
                      skiprows=head.header_index, encoding="utf-8-sig")
    frame = map_chunk(raw, part, part.factors(), path, 0, axis)
    frame, _ = sort_dedupe(frame, str(path))
    return frame


@register("recording", (".csv",))
def open_recording(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """One recording folder as one fast chunk (the sensors joined on the first fast file's clock)
    plus a slow frame (GNSS)."""
    if not path.is_dir():
        raise IngestError(path, f"not a sensor file of the recording map {cmap.source_path} (recording.files: "
                          f"{', '.join(f.file for f in cmap.recording.files)}) and not a side file "
                          f"(recording.ignore: {', '.join(cmap.recording.ignore)})")
    absolute = any(f.time.absolute for f in cmap.recording.files)
    axis = EpochAxis(1.0) if absolute else None
    fast, slow, read = None, [], []
    for sensor in cmap.recording.files:
        p = _sensor_path(path, sensor)
        if p is None:
            if sensor.optional:
                continue
            raise MissingColumnError(path, f"recording has no file matching {sensor.file!r} (named by "
                                     f"{cmap.source_path})", column=sensor.file)
        part = _part(cmap, sensor)
        if axis is not None:
            axis.factor_s = part.factors()["time_s"]
        frame = _read_sensor(p, part, axis if sensor.time.absolute else None)
        read.append(p.name)
        if sensor.slow:
            slow.append(frame)
        elif fast is None:
            fast = frame
        else:
            t = fast["time_s"].to_numpy()
            for col in frame.columns.drop("time_s"):
                fast[col] = np.interp(t, frame["time_s"].to_numpy(), frame[col].to_numpy(), left=np.nan, right=np.nan)
    slow_frame = _join_slow(slow, cmap, path)
    if "speed_m_s" not in fast and slow_frame is None:
        raise IngestError(path, "no speed: no sensor file gives one and there are no GNSS positions", column="speed_m_s")
    rotation = None
    if cmap.orientation is not None:
        fast, rotation = _orient(fast, slow_frame, cmap, path)
    fields = metadata_fields(path, cmap, "", axis.date if axis is not None else None)
    meta = vehicle_metadata(path, cmap, fields=fields)
    meta.update({"logger": "recording", "recording_files": read})
    if rotation is not None:
        meta["orientation_matrix"] = np.round(rotation, 6).tolist()  # rows: vehicle x, y, z in sensor axes
    if axis is not None:
        meta["time_origin_utc"] = axis.origin_utc
    return SourceRun(source="vehicle", metadata=meta, chunks=iter([fast]), slow=slow_frame, sorted_in_memory=True)


def _orient(fast: pd.DataFrame, slow: pd.DataFrame | None, cmap: ChannelMap, path: Path
            ) -> tuple[pd.DataFrame, np.ndarray]:
    """Sensor axes -> vehicle axes (auto: with the speed from the fast or the slow stream)."""
    t = fast["time_s"].to_numpy()
    with_speed = fast
    if "speed_m_s" not in fast and slow is not None:
        with_speed = fast.assign(speed_m_s=np.interp(t, slow["time_s"].to_numpy(), slow["speed_m_s"].to_numpy()))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    try:
        out, R = apply_orientation(with_speed, cmap.orientation, dt)
    except ValueError as exc:
        raise IngestError(path, str(exc)) from None
    return (out if "speed_m_s" in fast else out.drop(columns="speed_m_s")), R


def _join_slow(frames: list[pd.DataFrame], cmap: ChannelMap, path: Path) -> pd.DataFrame | None:
    """The slow streams on the first one's clock; speed from positions when asked; invalid speeds dropped."""
    if not frames:
        return None
    slow = frames[0]
    for frame in frames[1:]:
        t = slow["time_s"].to_numpy()
        for col in frame.columns.drop("time_s"):
            slow[col] = np.interp(t, frame["time_s"].to_numpy(), frame[col].to_numpy())
    if "speed_m_s" in slow:
        slow = slow[~(slow["speed_m_s"] < 0)]  # negative = invalid (Sensor Logger Location.csv)
    if cmap.speed_from_positions and "speed_m_s" not in slow:
        slow = slow.assign(speed_m_s=speed_from_positions(slow["time_s"].to_numpy(), slow["gnss_lat_deg"].to_numpy(),
                                                          slow["gnss_lon_deg"].to_numpy()))
    slow = slow.dropna()
    if len(slow) < 2:
        raise IngestError(path, "fewer than two valid GNSS / slow samples", column="speed_m_s")
    return slow.reset_index(drop=True)
