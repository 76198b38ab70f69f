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


class ChangedWhileReadingError(IngestError):
    """The file's size, mtime, ctime or inode changed between hashing and the end of reading it."""


class UnreadableFileError(IngestError):
    """The file cannot be opened or read (permissions, a symlink loop or dangling link, an I/O error)."""


class InvalidValueError(IngestError):
    """A value cannot be represented (overflow, an undecodable byte sequence, an id that cannot be made safe)."""


class ResourceLimitError(IngestError):
    """Reading the file would need more memory than is available."""


class InternalError(IngestError):
    """An unexpected failure inside the ingest code (a bug: the message names the exception)."""


def as_ingest_error(file: str | Path | None, exc: BaseException) -> IngestError:
    """``exc`` as a documented :class:`IngestError` subclass (docs/ingest.md, "Rejects")."""
    if isinstance(exc, IngestError):
        return exc
    name = type(exc).__name__
    detail = str(exc) or name
    if isinstance(exc, UnicodeDecodeError):
        return CorruptFileError(file, f"bytes that are not valid text ({detail})")
    if isinstance(exc, MemoryError):
        return ResourceLimitError(file, f"out of memory while reading ({detail})")
    if isinstance(exc, OSError):
        return UnreadableFileError(file, f"{exc.strerror or detail} ({name})")
    if isinstance(exc, (ValueError, OverflowError, ArithmeticError)):
        return InvalidValueError(file, f"{detail} ({name})")
    return InternalError(file, f"{name}: {detail}")
