"""A step journal for a multi-step job that must finish what it started, even across kills.

``WORK/journal.json`` records the job in flight: what it started from (e.g. the
runs that were new) and each finished step with what it produced. A job killed
at any point finds its unfinished journal on the next call and resumes from the
first unfinished step, for the same data, instead of starting over (or, worse,
concluding that there is nothing new because the killed call already appended
it somewhere). A finished job's journal is kept as ``journal-done.json``.
Every write is atomic, so the journal is always a complete JSON document.
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Any

from pipeline.storage import read_json, write_json_atomic

JOURNAL = "journal.json"
DONE = "journal-done.json"


class Journal:
    """The journal of one job in ``work``: ``started``, ``steps`` (name -> what it produced), ``context``."""

    def __init__(self, work: str | Path):
        self.path = Path(work) / JOURNAL
        self.data: dict[str, Any] | None = read_json(self.path) if self.path.exists() else None

    @property
    def unfinished(self) -> bool:
        """True when a previous call started a job and did not finish it."""
        return self.data is not None

    def start(self, **context: Any) -> None:
        """Begin a job with its context (JSON-ready values)."""
        self.data = {"started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                     "pid": os.getpid(), "context": context, "steps": {}}
        write_json_atomic(self.data, self.path)

    @property
    def context(self) -> dict[str, Any]:
        return dict((self.data or {}).get("context", {}))

    def done(self, step: str) -> dict[str, Any] | None:
        """What ``step`` produced, or None when it has not finished."""
        return (self.data or {}).get("steps", {}).get(step)

    def mark(self, step: str, **result: Any) -> None:
        """Record that ``step`` finished, with what it produced."""
        if self.data is None:
            raise RuntimeError(f"{self.path}: mark({step!r}) before start()")
        self.data["steps"][step] = result
        write_json_atomic(self.data, self.path)

    def finish(self) -> None:
        """The job is complete: keep its journal as ``journal-done.json``."""
        if self.data is not None:
            os.replace(self.path, self.path.with_name(DONE))
            self.data = None
