"""An exclusive lock on a file (``fcntl.flock``) that a second process waits on, then refuses.

The kernel drops a ``flock`` when its holder dies (SIGKILL included), so a lock
file left behind never blocks anyone: a holder recorded in it that no longer
holds the lock is reported as stale and taken over. The file holds the holder's
pid, host and start time while held (for the message a waiting process prints)
and is empty otherwise. Used by ingest (one writer per dataset) and retrain (one
retrain per work folder). ``flock`` works on local file systems only.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import time
from datetime import datetime, timezone
from pathlib import Path

log = logging.getLogger(__name__)

#: exit status of a command refused because another process holds the lock (EX_TEMPFAIL)
EXIT_LOCKED = 75


class LockedError(RuntimeError):
    """Another process held the lock for longer than the timeout."""


class FileLock:
    """``with FileLock(path, timeout_s):`` holds an exclusive ``flock`` on ``path``.

    Parameters
    ----------
    path : the lock file (created if absent; never removed)
    timeout_s : how long to wait for a holder to finish before raising :class:`LockedError` [s]
    what : what the lock guards, for the error message (default: the lock file's folder)
    job : what holds such a lock, for the error message ("another retrain holds the lock")
    poll_s : interval between attempts [s]

    After :meth:`acquire`, ``stale_holder`` is the record a dead holder left, or None.
    """

    def __init__(self, path: str | Path, timeout_s: float = 0.0, what: str = "", job: str = "process",
                 poll_s: float = 0.1):
        self.path = Path(path)
        self.timeout_s = float(timeout_s)
        self.what = what or str(self.path.parent)
        self.job = job
        self.poll_s = poll_s
        self.stale_holder: dict | None = None
        self._fd: int | None = None

    def acquire(self) -> "FileLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = _read_holder(fd)
                    os.close(fd)
                    raise LockedError(f"{self.what}: another {self.job} holds the lock {self.path} "
                                      f"(pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
                                      f"started {holder.get('started', '?')}); waited {self.timeout_s:g} s") from None
                time.sleep(self.poll_s)
        previous = _read_holder(fd)
        if previous:
            self.stale_holder = previous
            log.warning("%s: stale lock of pid %s (started %s) taken over", self.path, previous.get("pid"),
                        previous.get("started"))
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # an idle lock file is empty (stable in a DVC output)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "FileLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> dict:
    try:
        raw = os.pread(fd, 4096, 0).decode()
        return json.loads(raw) if raw.strip() else {}
    except (ValueError, OSError):
        return {"pid": "?"}
