"""Shared pieces of the input adapters: errors (defined in :mod:`pipeline.adapters.errors`), units, the channel map, the registry.

An adapter turns one raw input file into a :class:`SourceRun`: run metadata and
an iterator of chunks (DataFrames with ``time_s`` and canonical SI channels).
:mod:`pipeline.adapters.normalise` then sorts, resamples, flags and range-checks them.
A new logger format is one module that calls :func:`register`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import pandas as pd

from pipeline.adapters.errors import (  # noqa: F401  (re-exported: adapters import them from here)
    AllNaNChannelError, ChangedWhileReadingError, CorruptFileError, EmptyFileError, FormatMismatchError, IngestError,
    InternalError, InvalidValueError, MissingColumnError, MissingVariableError, NonNumericError, RangeError,
    ResourceLimitError, SampleRateError, SpeedDistanceError, TimeOrderError, UnreadableFileError, as_ingest_error,
)
from pipeline.adapters.orientation import OrientationSpec
from pipeline.adapters.textfields import META_FIELDS, VALUE_FORMATS, FieldPattern
from pipeline.config import ConfigError, build_dataclass, read_yaml


class ChannelMapError(ConfigError):
    """A channel map is invalid (unknown key, unknown unit, unit that does not fit the name)."""


# --------------------------------------------------------------------------- units
#: unit -> (quantity kind, factor to SI). Canonical names end in the SI suffix of their kind.
UNITS: dict[str, tuple[str, float]] = {
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "ns": ("time", 1e-9),
    "m": ("length", 1.0), "mm": ("length", 1e-3), "km": ("length", 1e3),
    "m_s": ("velocity", 1.0), "mm_s": ("velocity", 1e-3), "km_h": ("velocity", 1.0 / 3.6),
    "m_s2": ("acceleration", 1.0), "g": ("acceleration", 9.80665), "mg": ("acceleration", 9.80665e-3),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0), "mrad": ("angle", 1e-3),
    "rad_s": ("angular_rate", 1.0), "deg_s": ("angular_rate", math.pi / 180.0),
    "mdps": ("angular_rate", math.pi / 180.0e3), "mrad_s": ("angular_rate", 1e-3),
    "N": ("force", 1.0), "kN": ("force", 1e3),
    "Nm": ("moment", 1.0), "kNm": ("moment", 1e3),
    "1": ("dimensionless", 1.0),
}

#: SI name suffix -> quantity kind (longest suffix first when matching).
SUFFIX_KIND: dict[str, str] = {
    "_m_s2": "acceleration", "_rad_s": "angular_rate", "_m_s": "velocity", "_rad": "angle",
    "_Nm": "moment", "_N": "force", "_m": "length", "_s": "time", "_deg": "angle_deg",
}


def kind_of_name(name: str) -> str | None:
    """Quantity kind from a canonical column name's unit suffix (``None`` if it has none)."""
    for suffix in sorted(SUFFIX_KIND, key=len, reverse=True):
        if name.endswith(suffix):
            return SUFFIX_KIND[suffix]
    return None


def si_factor(unit: str, name: str, where: str) -> float:
    """Factor that converts ``unit`` to the SI unit of canonical column ``name``.

    Raises :class:`ChannelMapError` for an unknown unit or one of the wrong kind.
    """
    if unit not in UNITS:
        raise ChannelMapError(f"{where}: unknown unit {unit!r} for {name}; known units: {', '.join(sorted(UNITS))}")
    kind, factor = UNITS[unit]
    want = kind_of_name(name)
    if want == "angle_deg":  # geographic coordinates are kept in degrees
        want = "angle"
        factor = factor * 180.0 / math.pi
    if want is not None and kind != want:
        raise ChannelMapError(f"{where}: unit {unit!r} is a {kind}, but {name} needs a {want}")
    return factor


_SAFE = re.compile(r"[^A-Za-z0-9_-]+")


def safe_id(text: str) -> str:
    """A filesystem- and Hive-safe id (letters, digits, ``-``, ``_``)."""
    out = _SAFE.sub("-", str(text)).strip("-")
    if not out:
        raise ValueError(f"cannot make a safe id from {text!r}")
    return out


# --------------------------------------------------------------------------- channel map
def _check_format(fmt: str, allowed: tuple[str, ...], what: str) -> None:
    if fmt not in VALUE_FORMATS:
        raise ValueError(f"format {fmt!r} unknown; known: {', '.join(VALUE_FORMATS)}")
    if fmt not in allowed:
        raise ValueError(f"format {fmt!r} does not fit {what} (allowed: {', '.join(allowed)})")


@dataclass(frozen=True)
class ChannelSpec:
    """One source column mapped to a canonical channel: ``value_SI = raw * scale * unit factor``.

    ``format``: ``number`` (default), ``chainage`` (``km+m`` text, a ``_m`` channel) or
    ``coordinate`` (``60.97612362° N`` text, a ``_deg`` channel).
    """

    source: str
    name: str
    unit: str
    scale: float = 1.0
    format: str = "number"

    def __post_init__(self):
        allowed = {"_m": ("number", "chainage"), "_deg": ("number", "coordinate")}
        _check_format(self.format, next((v for k, v in allowed.items() if self.name.endswith(k)), ("number",)),
                      self.name)


@dataclass(frozen=True)
class ColumnSpec:
    """A time, speed or distance source column and its unit.

    ``format``: ``number``; ``iso`` (ISO 8601 text, time only; naive times are in
    ``timezone``); ``chainage`` (distance only). ``epoch: true`` marks numeric times
    as Unix epoch in ``unit`` (``ns`` for phone exports). Epoch and ISO times are
    counted from midnight UTC of the first sample, which also gives the run date.
    """

    source: str
    unit: str
    scale: float = 1.0
    format: str = "number"
    epoch: bool = False
    timezone: str = "UTC"

    def __post_init__(self):
        _check_format(self.format, ("number", "iso", "chainage"), "this column")

    @property
    def absolute(self) -> bool:
        """True for epoch or ISO times (counted from midnight UTC of the first sample)."""
        return self.epoch or self.format == "iso"


@dataclass(frozen=True)
class SensorFile:
    """One per-sensor file of a recording folder (``recording.files`` in a channel map).

    ``file`` is a glob matched against the file names in the folder; ``slow`` marks a
    low-rate stream (GNSS, ~1 Hz) that is interpolated onto the output grid instead of
    being filtered with the fast sensors.
    """

    file: str
    time: ColumnSpec
    channels: list[ChannelSpec] = field(default_factory=list)
    speed: ColumnSpec | None = None
    slow: bool = False
    optional: bool = False

    def __post_init__(self):
        if not self.channels and self.speed is None:
            raise ValueError(f"{self.file}: map a channel or a speed column")


@dataclass(frozen=True)
class RecordingSpec:
    """A recording folder: per-sensor files joined on their clocks; side files skipped by glob."""

    files: list[SensorFile]
    ignore: list[str] = field(default_factory=lambda: ["Metadata.csv", "Annotation.csv"])

    def __post_init__(self):
        if not self.files:
            raise ValueError("recording.files: name at least one sensor file")
        if not any(not f.slow for f in self.files):
            raise ValueError("recording.files: at least one fast (not slow) sensor file")


@dataclass(frozen=True)
class ChannelMap:
    """How one logger's files map onto the run contract (``configs/channels/*.yaml``).

    At most one of ``time`` and ``sample_rate_Hz`` (neither: distance-referenced rows, time
    from distance and speed); a speed, a distance or ``speed_from_positions``. Date: ``date``,
    else ``preamble`` / ``path_fields`` / the first epoch sample, else ``date_regex`` (year,
    month, day) on the file name. A ``recording`` map gives time and channels per sensor file.
    Every key is described in docs/ingest.md, "Channel maps".
    """

    format: str
    vehicle: str
    channels: list[ChannelSpec] = field(default_factory=list)
    section: str = ""
    time: ColumnSpec | None = None
    sample_rate_Hz: float | None = None
    speed: ColumnSpec | None = None
    distance: ColumnSpec | None = None
    label_column: str | None = None
    date: str | None = None
    date_regex: str = r"(\d{4})-?(\d{2})-?(\d{2})"
    csv_delimiter: str = ","
    skip_rows: int = 0
    header_regex: str | None = None
    preamble: dict[str, FieldPattern] = field(default_factory=dict)
    path_fields: dict[str, FieldPattern] = field(default_factory=dict)
    value_strip: str = ""
    max_line_bytes: int = 65536
    distance_step_m: float | None = None
    speed_from_positions: bool = False
    speed_distance_tolerance: float = 0.10
    run_id_from: str = "file"
    orientation: OrientationSpec | None = None
    recording: RecordingSpec | None = None
    description: str = ""
    source_path: str = field(default="", compare=False)

    @property
    def distance_referenced(self) -> bool:
        """True when rows are at fixed or given distances with no time column (time from speed)."""
        return self.time is None and self.sample_rate_Hz is None

    def _check_axes(self) -> None:
        if self.time is not None and self.sample_rate_Hz is not None:
            raise ValueError("give at most one of time (a column) and sample_rate_Hz")
        if self.sample_rate_Hz is not None and not self.sample_rate_Hz > 0:
            raise ValueError(f"sample_rate_Hz must be positive, got {self.sample_rate_Hz}")
        if self.distance is not None and self.distance_step_m is not None:
            raise ValueError("give at most one of distance (a column) and distance_step_m")
        if self.distance_step_m is not None and not self.distance_step_m > 0:
            raise ValueError(f"distance_step_m must be positive, got {self.distance_step_m}")
        has_distance = self.distance is not None or self.distance_step_m is not None
        if self.distance_referenced and not (has_distance and self.speed is not None):
            raise ValueError("give a time column or sample_rate_Hz; or, for distance-referenced rows, a "
                             "distance column (or distance_step_m) and a speed column")
        if self.speed is None and not has_distance and not self.speed_from_positions:
            raise ValueError("give a speed or a distance column (or speed_from_positions: true)")
        if not self.channels:
            raise ValueError("channels: map at least one channel")
        if self.speed_from_positions and not {"gnss_lat_deg", "gnss_lon_deg"} <= {c.name for c in self.channels}:
            raise ValueError("speed_from_positions needs channels gnss_lat_deg and gnss_lon_deg")
        if self.run_id_from not in ("file", "folder"):
            raise ValueError(f"run_id_from must be 'file' or 'folder', got {self.run_id_from!r}")
        if self.orientation is not None and self.orientation.auto:
            raise ValueError("orientation: auto needs the whole record: use it in a recording map")
        if not 0 < self.speed_distance_tolerance < 1:
            raise ValueError("speed_distance_tolerance must lie in (0, 1)")

    def _check_recording(self) -> None:
        if self.format != "recording" or self.channels or self.time or self.sample_rate_Hz or self.distance:
            raise ValueError("a recording map gives its time and channels per file under recording.files "
                             "(format: recording, no top-level channels/time/sample_rate_Hz/distance)")
        has_speed = self.speed_from_positions or any(f.speed is not None for f in self.recording.files)
        if not has_speed:
            raise ValueError("recording: no speed: give one file a speed column or set speed_from_positions")
        names = [c.name for f in self.recording.files for c in f.channels]
        if self.speed_from_positions and not {"gnss_lat_deg", "gnss_lon_deg"} <= set(names):
            raise ValueError("speed_from_positions needs channels gnss_lat_deg and gnss_lon_deg")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"recording: canonical name(s) mapped twice: {', '.join(dup)}")

    def __post_init__(self):
        if self.recording is not None:
            self._check_recording()
        else:
            self._check_axes()
        names = [c.name for c in self.channels]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"channels: canonical name(s) mapped twice: {', '.join(dup)}")
        reserved = {"time_s", "speed_m_s", "distance_m", "run_id", "adhesion_level"} & set(names)
        if reserved:
            raise ValueError(f"channels: {', '.join(sorted(reserved))} come from time/speed/distance/label_column")
        safe_id(self.vehicle)
        for key in ("preamble", "path_fields"):
            bad = sorted(set(getattr(self, key)) - set(META_FIELDS))
            if bad:
                raise ValueError(f"{key}: unknown field(s) {', '.join(bad)}; known: {', '.join(META_FIELDS)}")
        if self.skip_rows < 0 or self.max_line_bytes < 256:
            raise ValueError("skip_rows must be >= 0 and max_line_bytes >= 256")
        if self.time is not None and self.time.format == "chainage":
            raise ValueError("time: format 'chainage' is for a distance column")
        for spec, what in ((self.speed, "speed"), (self.distance, "distance")):
            if spec is not None and (spec.format == "iso" or spec.epoch):
                raise ValueError(f"{what}: format 'iso' and epoch are for the time column")
        if self.speed is not None and self.speed.format == "chainage":
            raise ValueError("speed: format 'chainage' is for a distance column")

    def source_columns(self) -> list[str]:
        """Every source column this map reads, in a stable order."""
        cols = [c.source for c in (self.time, self.speed, self.distance) if c is not None]
        cols += [c.source for c in self.channels]
        if self.label_column:
            cols.append(self.label_column)
        return list(dict.fromkeys(cols))

    def factors(self) -> dict[str, float]:
        """Canonical name -> factor from raw values to SI (checks every unit)."""
        where = self.source_path or "<channel map>"
        out = {}
        if self.time is not None:
            out["time_s"] = self.time.scale * si_factor(self.time.unit, "time_s", f"{where}: time")
        if self.speed is not None:
            out["speed_m_s"] = self.speed.scale * si_factor(self.speed.unit, "speed_m_s", f"{where}: speed")
        if self.distance is not None:
            out["distance_m"] = self.distance.scale * si_factor(self.distance.unit, "distance_m", f"{where}: distance")
        for i, c in enumerate(self.channels):
            out[c.name] = c.scale * si_factor(c.unit, c.name, f"{where}: channels[{i}] ({c.source})")
        return out


def load_channel_map(path: str | Path) -> ChannelMap:
    """Load and check a channel map; every error names the file and the key."""
    path = Path(path)
    data = read_yaml(path)
    try:
        cmap = build_dataclass(ChannelMap, data, source=str(path))
    except ConfigError as exc:
        raise ChannelMapError(str(exc)) from None
    cmap = ChannelMap(**{**cmap.__dict__, "source_path": str(path)})
    if cmap.format not in ADAPTERS and cmap.format != "table":
        raise ChannelMapError(f"{path}: format: unknown format {cmap.format!r}; known: {', '.join(sorted(ADAPTERS))}")
    cmap.factors()  # unknown / mismatched units fail here, naming the channel
    for f in (cmap.recording.files if cmap.recording is not None else []):
        specs = [(f.time, "time_s"), (f.speed, "speed_m_s")] + [(c, c.name) for c in f.channels]
        for spec, name in specs:
            if spec is not None:
                si_factor(spec.unit, name, f"{path}: recording.files {f.file} ({spec.source})")
    return cmap


# --------------------------------------------------------------------------- adapter registry
@dataclass
class SourceRun:
    """What an adapter hands to the normaliser for one input file.

    ``chunks`` yields DataFrames (the simulator adapter: Arrow record batches) with
    ``time_s`` [s] and canonical SI columns in time order chunk to chunk; ``slow`` holds channels sampled far below the
    target rate (GNSS speed, position), interpolated rather than filtered.
    ``resample`` is False for simulator runs, which are already on the 100 Hz grid.
    """

    source: str
    metadata: dict[str, Any]
    chunks: Iterator[pd.DataFrame]
    resample: bool = True
    sample_rate_Hz: float | None = None
    slow: pd.DataFrame | None = None
    sorted_in_memory: bool = False


Adapter = Callable[[Path, "ChannelMap | None", int], SourceRun]

#: format name -> (open function, file suffixes it reads)
ADAPTERS: dict[str, tuple[Adapter, tuple[str, ...]]] = {}


def register(name: str, suffixes: tuple[str, ...]) -> Callable[[Adapter], Adapter]:
    """Decorator: register ``open(path, channel_map, chunk_rows) -> SourceRun`` under ``name``."""

    def deco(fn: Adapter) -> Adapter:
        ADAPTERS[name] = (fn, suffixes)
        return fn

    return deco


def sniff(path: Path) -> str:
    """What the file's bytes say it is: parquet, mat5, mat73, hdf5, text, empty or binary."""
    size = path.stat().st_size
    if size == 0:
        return "empty"
    with open(path, "rb") as fh:
        head = fh.read(1024)
    if head[:4] == b"PAR1":
        return "parquet"
    if head[:10] == b"MATLAB 5.0":
        return "mat5"
    if head[:10] == b"MATLAB 7.3" or head[512:520] == b"\x89HDF\r\n\x1a\n":
        return "mat73"
    if head[:8] == b"\x89HDF\r\n\x1a\n":
        return "hdf5"
    if b"\x00" in head:
        return "binary"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:  # a multi-byte char cut at the end of the sample is fine
            return "binary"
    return "text"


def check_kind(path: Path, expected: tuple[str, ...], label: str) -> None:
    """Raise Empty/FormatMismatch errors when the bytes are not ``expected``."""
    kind = sniff(path)
    if kind == "empty":
        raise EmptyFileError(path, "file is empty (0 bytes)")
    if kind not in expected:
        raise FormatMismatchError(path, f"extension says {label} but the content looks like {kind}")
