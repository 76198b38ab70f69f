"""Band-limited interpolation of a uniformly sampled signal (inputs below the target rate).

Pure numerics, no I/O. A logger or phone at 40-100 Hz is brought onto the
100 Hz grid by Lanczos interpolation of its uniform-grid samples rather than by
straight lines: linear interpolation acts as a triangular filter that both
attenuates the top of the band and images it above the input Nyquist frequency.
"""

from __future__ import annotations

import numpy as np


def lanczos_kernel(x: np.ndarray, lobes: int) -> np.ndarray:
    """Lanczos window ``sinc(x) sinc(x / a)`` for ``|x| < a``, else 0 [-].

    Notes
    -----
    Duchon, C. E. (1979), "Lanczos filtering in one and two dimensions",
    J. Appl. Meteorol. 18, 1016-1022: a sinc (ideal low-pass at the input
    Nyquist frequency) tapered by the central lobe of a wider sinc. At integer
    ``x`` it is 1 at 0 and 0 elsewhere, so input samples are reproduced (to rounding).
    """
    x = np.asarray(x, dtype=float)
    out = np.sinc(x) * np.sinc(x / lobes)
    return np.where(np.abs(x) < lobes, out, 0.0)


def lanczos_at(xu: np.ndarray, pos: np.ndarray, lobes: int) -> np.ndarray:
    """Values of the uniform series ``xu`` at fractional sample positions ``pos``.

    Parameters
    ----------
    xu : (n, c) samples on a uniform grid [any unit]
    pos : (m,) positions in samples of that grid, ``0 <= pos <= n - 1`` [-]
    lobes : Lanczos order ``a``: ``2 a`` input samples weigh on each output [-]

    Returns
    -------
    (m, c) interpolated values; the series is extended by its end values
    (edge padding) and the weights are normalised to sum to one, so a constant
    is kept exactly. Each output is one fixed dot product of neighbouring
    samples, so chunked and one-shot evaluation agree exactly.
    """
    xu = np.asarray(xu, dtype=float)
    n = len(xu)
    base = np.floor(pos).astype(np.int64)
    offsets = np.arange(-lobes + 1, lobes + 1)
    idx = base[:, None] + offsets[None, :]                       # (m, 2a) neighbour indices
    w = lanczos_kernel(pos[:, None] - idx, lobes)
    w /= w.sum(axis=1, keepdims=True)
    vals = xu[np.clip(idx, 0, n - 1)]                            # (m, 2a, c), edge padded
    return np.einsum("mk,mkc->mc", w, vals)
