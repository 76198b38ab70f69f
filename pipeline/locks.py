"""Exclusive, crash-safe locks on a file (``fcntl.flock``), for jobs that must not run twice at once.

The kernel drops a ``flock`` when its holder dies, so a lock file left by a
killed process never blocks a later one: it is reported as stale and taken over.
``flock`` works on local file systems only (not across NFS clients).
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import logging
import os
import socket
from pathlib import Path

log = logging.getLogger(__name__)


class LockedError(RuntimeError):
    """Another process holds the lock."""


class FileLock:
    """An exclusive, non-blocking ``flock`` on ``path``, holding ``{pid, host, started}``.

    The kernel drops the lock when its holder dies, so a leftover file never
    blocks a later job (it is reported as stale and taken over).
    """

    def __init__(self, path: str | Path, job: str = "process"):
        self.path = Path(path)
        self.job = job  #: what holds such a lock, for the message ("another retrain holds the lock")
        self._fd: int | None = None
        self.stale_holder: dict | None = None

    def acquire(self) -> "FileLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise LockedError(f"{self.path}: another {self.job} holds the lock "
                              f"(pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
                              f"since {holder.get('started', '?')})") from None
        previous = _read_holder(fd)
        if previous:
            self.stale_holder = previous
            log.warning("%s: stale lock of pid %s (started %s) taken over", self.path, previous.get("pid"),
                        previous.get("started"))
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # an empty file = released cleanly
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "FileLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> dict:
    try:
        raw = os.pread(fd, 4096, 0)
        return json.loads(raw) if raw.strip() else {}
    except (OSError, ValueError):
        return {"pid": "?"}
