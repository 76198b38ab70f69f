"""Check that an address is a live Dask scheduler before ``distributed.Client`` touches it.

``distributed`` bounds only the TCP connect by its timeout: it then waits for the
peer's handshake with no limit (a listener that never answers hangs it for ever),
and reads the handshake's frame length from the first 8 bytes (junk makes it
allocate gigabytes and die with ``MemoryError``). A Dask server writes its
handshake as soon as a connection opens (``distributed.comm.core.connect`` and
``Server.on_connection`` both write, then read), so this probe connects, reads
that one message within the timeout and checks its framing, then closes.
"""

from __future__ import annotations

import socket
import struct
import time
from urllib.parse import urlsplit

#: schemes whose handshake this probe can read; others are passed to distributed unprobed
PROBED_SCHEMES = ("tcp",)
KNOWN_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")
#: a handshake is a small msgpack dict (~200 B); more than this is not a Dask peer
MAX_HANDSHAKE_BYTES = 1 << 16


class ProbeError(OSError):
    """The address is not a reachable Dask scheduler (the message says why, in one line)."""


def parse_scheduler_address(address: str) -> tuple[str, str, int | None]:
    """``(scheme, host, port)`` of a scheduler address (``tcp://host:port``; no scheme means tcp)."""
    text = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(text)
    scheme = parts.scheme.lower()
    if scheme not in KNOWN_SCHEMES:
        raise ProbeError(f"Dask scheduler {address!r}: unknown scheme {scheme!r}; expected one of "
                         f"{', '.join(KNOWN_SCHEMES)} (e.g. tcp://host:8786)")
    try:
        port = parts.port
    except ValueError:
        raise ProbeError(f"Dask scheduler {address!r}: the port is not a number in 0-65535") from None
    if scheme in PROBED_SCHEMES and (not parts.hostname or port is None):
        raise ProbeError(f"Dask scheduler {address!r}: expected {scheme}://HOST:PORT")
    return scheme, parts.hostname or "", port


def _recv_exactly(sock: socket.socket, n: int, deadline: float, address: str) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise ProbeError(f"Dask scheduler {address!r}: the peer accepted the connection but sent no Dask "
                             f"handshake in time (not a Dask scheduler?)")
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(buf))
        except socket.timeout:
            continue
        if not chunk:
            raise ProbeError(f"Dask scheduler {address!r}: the peer closed the connection during the handshake "
                             f"(not a Dask scheduler?)")
        buf += chunk
    return bytes(buf)


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Raise :class:`ProbeError` unless ``address`` answers like a Dask scheduler within ``timeout_s`` [s]."""
    scheme, host, port = parse_scheduler_address(address)
    if scheme not in PROBED_SCHEMES:
        return
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise ProbeError(f"Dask scheduler {address!r} unreachable within {timeout_s:g} s: "
                         f"{exc.strerror or type(exc).__name__}") from None
    with sock:
        (total,) = struct.unpack("<Q", _recv_exactly(sock, 8, deadline, address))
        if not 16 <= total <= MAX_HANDSHAKE_BYTES:
            raise ProbeError(f"Dask scheduler {address!r}: the peer's first message is not a Dask handshake "
                             f"(frame length {total} B)")
        body = _recv_exactly(sock, total, deadline, address)
    (n_frames,) = struct.unpack_from("<Q", body)
    lengths = struct.unpack_from(f"<{n_frames}Q", body, 8) if 0 < n_frames <= 16 and 8 + 8 * n_frames <= total else None
    if lengths is None or 8 + 8 * n_frames + sum(lengths) != total:
        raise ProbeError(f"Dask scheduler {address!r}: the peer's first message is not a Dask handshake "
                         f"(bad framing)")
