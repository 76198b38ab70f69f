"""Errors of the input adapters: one class per reject kind (``error_class`` in ``rejects.jsonl``)."""

from __future__ import annotations

from pathlib import Path


class IngestError(ValueError):
    """An input file cannot be ingested; names the file, the column and the problem.

    ``error_class`` (the subclass name) is what goes into ``rejects.jsonl``.
    """

    def __init__(self, file: str | Path | None, message: str, column: str | None = None):
        self.file = str(file) if file is not None else None
        self.column = column
        self.problem = message
        where = f"{self.file}" if self.file else "<input>"
        if column:
            where += f": column {column!r}"
        super().__init__(f"{where}: {message}")

    @property
    def error_class(self) -> str:
        return type(self).__name__


class EmptyFileError(IngestError):
    """The file has no bytes, or no data rows."""


class CorruptFileError(IngestError):
    """The file is truncated or cannot be decoded in its format."""


class FormatMismatchError(IngestError):
    """The file's content is not what its extension says."""


class MissingColumnError(IngestError):
    """A column (or MATLAB variable) the channel map or contract requires is absent."""


class MissingVariableError(MissingColumnError):
    """A MATLAB file lacks a variable the channel map names."""


class NonNumericError(IngestError):
    """A channel holds values that are not numbers."""


class AllNaNChannelError(IngestError):
    """A channel has no finite value at all."""


class TimeOrderError(IngestError):
    """Timestamps go backwards or repeat with different values."""


class SampleRateError(IngestError):
    """The input sample rate is too low for the target rate (or cannot be determined)."""


class RangeError(IngestError):
    """A channel has values outside its physical range."""


class SpeedDistanceError(IngestError):
    """A speed column and a distance column (or the time axis) disagree."""
