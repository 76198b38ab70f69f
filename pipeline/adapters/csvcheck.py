"""Strict structure checks of a CSV file, in bounded memory, before pandas parses it.

pandas fills a short row with NaN, silently shifts columns when a row has one
field too many (with ``usecols``), renames a duplicated column to ``x.1`` and
reads a line of any length into memory. :func:`read_head` finds the header
(after ``skip_rows`` preamble lines or at the first line matching
``header_regex``) and rejects duplicate names; :func:`check_rows` streams the
file in 1 MiB blocks and rejects, naming the line, a NUL byte, a line longer
than ``max_line_bytes``, undecodable bytes and a row whose field count is not
the header's. Memory stays at one block plus one line whatever the input.
"""

from __future__ import annotations

import csv
import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from pipeline.adapters.base import ChannelMap, CorruptFileError, EmptyFileError

BLOCK_BYTES = 1 << 20
#: a header_regex is looked for in this many first lines
MAX_PREAMBLE_LINES = 1000


@dataclass(frozen=True)
class CsvHead:
    """Where the table starts: the 0-based line index of the header, its names, the preamble text."""

    header_index: int
    header: list[str]
    preamble: str


def iter_blocks(path: Path, max_line_bytes: int) -> Iterator[tuple[int, list[bytes]]]:
    """``(1-based number of the first line, lines)`` per 1 MiB block, newlines removed.

    A line longer than ``max_line_bytes`` is a :class:`CorruptFileError`, raised before it is
    held whole in memory.
    """
    lineno, pending = 0, b""
    with open(path, "rb") as fh:
        while True:
            block = fh.read(BLOCK_BYTES)
            if not block:
                break
            parts = (pending + block).split(b"\n")
            pending = parts.pop()
            if parts:
                longest = max(map(len, parts))
                if longest > max_line_bytes:
                    i = next(i for i, p in enumerate(parts) if len(p) > max_line_bytes)
                    raise CorruptFileError(path, f"line {lineno + i + 1} is {len(parts[i])} bytes long, over the "
                                           f"max_line_bytes cap of {max_line_bytes}")
                yield lineno + 1, parts
                lineno += len(parts)
            if len(pending) > max_line_bytes:
                raise CorruptFileError(path, f"line {lineno + 1} is longer than the max_line_bytes cap of "
                                       f"{max_line_bytes} bytes (a binary tail or a missing line end?)")
    if pending:
        yield lineno + 1, [pending]


def iter_lines(path: Path, max_line_bytes: int) -> Iterator[tuple[int, bytes]]:
    """``(1-based line number, line without its newline)``; a line over ``max_line_bytes`` is an error."""
    for first, lines in iter_blocks(path, max_line_bytes):
        for i, line in enumerate(lines):
            yield first + i, line


def _decode(path: Path, lineno: int, line: bytes) -> str:
    if b"\x00" in line:
        raise CorruptFileError(path, f"NUL byte in line {lineno} (binary data in a text file)")
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CorruptFileError(path, f"line {lineno} is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    return text.lstrip("\ufeff") if lineno == 1 else text


def _fields(text: str, delimiter: str) -> list[str]:
    return next(csv.reader([text], delimiter=delimiter), [])


def read_head(path: Path, cmap: ChannelMap) -> CsvHead:
    """The header line (after the preamble) and the preamble text; duplicate names are an error."""
    pattern = re.compile(cmap.header_regex) if cmap.header_regex else None
    preamble: list[str] = []
    for lineno, line in iter_lines(path, cmap.max_line_bytes):
        text = _decode(path, lineno, line).rstrip("\r")
        index = lineno - 1
        found = (pattern.search(text) is not None) if pattern else index == cmap.skip_rows
        if not found:
            preamble.append(text)
            if pattern and index >= MAX_PREAMBLE_LINES:
                break
            continue
        header = [h.strip() for h in _fields(text, cmap.csv_delimiter)]
        seen: dict[str, int] = {}
        for i, name in enumerate(header):
            if name in seen:
                raise CorruptFileError(path, f"column name {name!r} appears twice in the header (line {lineno}, "
                                       f"fields {seen[name] + 1} and {i + 1})", column=name)
            seen[name] = i
        return CsvHead(index, header, "\n".join(preamble))
    if pattern:
        raise CorruptFileError(path, f"no header line matches header_regex {cmap.header_regex!r} in the first "
                               f"{min(len(preamble), MAX_PREAMBLE_LINES)} lines")
    raise EmptyFileError(path, f"CSV has no header line (skip_rows {cmap.skip_rows}, {len(preamble)} line(s))")


def check_rows(path: Path, cmap: ChannelMap, head: CsvHead) -> int:
    """Check every data row below the header; return the number of data rows.

    Raises :class:`CorruptFileError` naming the line and data row (1-based) of the first
    NUL byte, over-long line, undecodable line or row with the wrong number of fields.
    Blocks without a quote character are checked by counting delimiters per line (fast);
    from the first block with a quote on, rows are split by :mod:`csv` (quoted delimiters
    and line breaks inside quotes).
    """
    width = len(head.header)
    delim = cmap.csv_delimiter.encode()
    if len(delim) != 1:
        raise CorruptFileError(path, f"csv_delimiter {cmap.csv_delimiter!r} of {cmap.source_path} must be one byte")
    start = head.header_index + 2  # line number of the first data line
    n_rows = 0
    blocks = iter_blocks(path, cmap.max_line_bytes)
    for first, lines in blocks:
        if first + len(lines) <= start:
            continue
        if first < start:
            lines, first = lines[start - first:], start
        blob = b"\n".join(lines)
        if b"\x00" in blob or not _is_utf8(blob):
            for i, line in enumerate(lines):
                _decode(path, first + i, line)  # raises, naming the line
        if b'"' in blob:
            rest = ((first + i, line) for i, line in enumerate(lines))
            more = ((n, line) for f, ls in blocks for n, line in ((f + i, ln) for i, ln in enumerate(ls)))
            return _check_quoted(path, cmap, width, itertools.chain(rest, more), n_rows)
        n = len(lines)
        a = np.frombuffer(blob, dtype=np.uint8)
        ends = np.append(np.flatnonzero(a == 10), len(a))        # one end per line (the joining newlines)
        starts = np.concatenate([[0], ends[:-1] + 1])
        dpos = np.flatnonzero(a == delim[0])
        counts = np.searchsorted(dpos, ends) - np.searchsorted(dpos, starts)  # delimiters per line
        lens = ends - starts
        blank = lens == 0
        one = lens == 1
        if one.any():
            blank |= one & (a[np.where(one, starts, 0)] == 13)  # a line holding only '\r'
        rows = n_rows + np.cumsum(~blank)  # blank lines are skipped (as pandas does)
        bad = np.flatnonzero(~blank & (counts != width - 1))
        if bad.size:
            i = int(bad[0])
            fields = len(_fields(lines[i].decode("utf-8").rstrip("\r"), cmap.csv_delimiter))
            raise CorruptFileError(path, f"data row {int(rows[i])} (line {first + i}) has {fields} fields, "
                                   f"the header has {width}")
        n_rows = int(rows[-1]) if n else n_rows
    return n_rows


def _is_utf8(blob: bytes) -> bool:
    try:
        blob.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _check_quoted(path: Path, cmap: ChannelMap, width: int, lines, n_rows: int) -> int:
    """The :mod:`csv` route of :func:`check_rows` from some line on (``n_rows`` rows already checked)."""
    numbered = list()
    def text_lines():
        for n, line in lines:
            numbered.append(n)
            yield _decode(path, n, line).rstrip("\r") + "\n"

    reader = csv.reader(text_lines(), delimiter=cmap.csv_delimiter, strict=True)
    try:
        for row in reader:
            if not row or row == [""]:
                continue
            n_rows += 1
            if len(row) != width:
                raise CorruptFileError(path, f"data row {n_rows} (line {numbered[-1]}) has {len(row)} fields, "
                                       f"the header has {width}")
    except csv.Error as exc:
        raise CorruptFileError(path, f"malformed CSV near data row {n_rows + 1}: {exc}") from None
    return n_rows
