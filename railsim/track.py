"""Lateral track alignment: ERRI B176 spectrum, seeded realisations, degradation.

Pure numerics. A track section is one realisation of the
spectrum (seed + spectrum + scale). :func:`generate_alignment` builds it as a
sum of cosines with random phases, evaluated by an inverse real FFT on a
uniform distance grid; :meth:`TrackAlignment.at` interpolates it at any
distance (the dynamics evaluates it at each wheelset's own position).

Glossary: ``omega_rad_m`` spatial angular frequency Omega = 2 pi / wavelength
[rad/m]; ``A_a`` spectrum roughness constant [m rad]; ``S`` one-sided PSD
[m^2/(rad/m)]; ``dx_m`` grid step [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FRA_ALIGNMENT_A_CM2",
    "TRACK_SPECTRA",
    "fra_alignment_psd",
    "spectrum_psd",
    "B176_HIGH_A",
    "B176_LOW_A",
    "OMEGA_C",
    "OMEGA_R",
    "TrackAlignment",
    "TrackSpec",
    "TrackStack",
    "b176_alignment_psd",
    "band_rms_m",
    "degrade_alignment",
    "from_measured",
    "generate_alignment",
]

# ERRI B176 ("German") lateral alignment spectrum constants (ERRI B176/DT 290, 1993).
B176_LOW_A = 2.119e-7   # [m rad] low interference
B176_HIGH_A = 6.125e-7  # [m rad] high interference
OMEGA_C = 0.8246        # [rad/m]
OMEGA_R = 0.0206        # [rad/m]
_INTERFERENCE = {"low": B176_LOW_A, "high": B176_HIGH_A}
# FRA lateral alignment spectra of track classes 4-6 (Hamid & Yang 1981, from the FRA track-geometry
# measurements; as tabulated in Garg & Dukkipati, Dynamics of Railway Vehicle Systems (1984), ch. 3):
# S_a(Omega) = k A_a Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2)) [cm^2/(rad/m)], k = 0.25,
# Omega_c = 0.8245 rad/m; A_a [cm^2 rad/m] by class.
FRA_K = 0.25
FRA_OMEGA_C = 0.8245        # [rad/m]
FRA_ALIGNMENT_A_CM2 = {"fra4": 0.3027, "fra5": 0.0762, "fra6": 0.0339}
#: the track-spectrum families (configs/variants.yaml)
TRACK_SPECTRA = ("b176_low", "b176_high", "fra4", "fra5", "fra6")


def b176_alignment_psd(omega_rad_m, A_a):
    """One-sided ERRI B176 lateral alignment PSD.

    Parameters
    ----------
    omega_rad_m : array_like
        Spatial angular frequency Omega [rad/m].
    A_a : float
        Roughness constant, ``B176_LOW_A`` or ``B176_HIGH_A`` [m rad].

    Returns
    -------
    ndarray
        S_a(Omega) [m^2/(rad/m)], one-sided: var = int_0^inf S dOmega.

    Notes
    -----
    S_a(Omega) = A_a Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2)),
    Omega_c = 0.8246 rad/m, Omega_r = 0.0206 rad/m. Low interference gives
    about 1.4 mm RMS over 3-70 m wavelengths.

    References
    ----------
    ERRI B176/DT 290, "Bogies with steered or steering wheelsets", Utrecht
    (1993).

    Examples
    --------
    >>> round(float(b176_alignment_psd(0.0, B176_LOW_A)) / B176_LOW_A * OMEGA_R**2, 12)
    1.0
    """
    w2 = np.square(np.asarray(omega_rad_m, dtype=float))
    return A_a * OMEGA_C**2 / ((w2 + OMEGA_R**2) * (w2 + OMEGA_C**2))


def fra_alignment_psd(omega_rad_m, A_a_cm2):
    """One-sided FRA lateral alignment PSD in SI units [m^2/(rad/m)].

    ``1e-4 k A_a Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2))`` with ``A_a`` in cm^2 rad/m
    (:data:`FRA_ALIGNMENT_A_CM2`); infinite at Omega = 0 (the band of a realisation excludes it).

    >>> round(float(fra_alignment_psd(FRA_OMEGA_C, 0.0339)) * 2 * FRA_OMEGA_C**2 / (1e-4 * 0.25 * 0.0339), 12)
    1.0
    """
    w2 = np.square(np.asarray(omega_rad_m, dtype=float))
    with np.errstate(divide="ignore"):
        return 1e-4 * FRA_K * A_a_cm2 * FRA_OMEGA_C**2 / (w2 * (w2 + FRA_OMEGA_C**2))


def spectrum_psd(spectrum: str, omega_rad_m):
    """PSD of a named track spectrum (:data:`TRACK_SPECTRA`) [m^2/(rad/m)]; ValueError naming it if unknown."""
    if spectrum in ("b176_low", "b176_high"):
        return b176_alignment_psd(omega_rad_m, _INTERFERENCE[spectrum[len("b176_"):]])
    if spectrum in FRA_ALIGNMENT_A_CM2:
        return fra_alignment_psd(omega_rad_m, FRA_ALIGNMENT_A_CM2[spectrum])
    raise ValueError(f"unknown track spectrum {spectrum!r}: expected one of {', '.join(TRACK_SPECTRA)}")


def _checked_series(distance_m, alignment_m, who: str) -> tuple[np.ndarray, np.ndarray]:
    """(distance, alignment) as float arrays: 1-D, equal length >= 2, finite; ValueError naming ``who``."""
    x = np.asarray(distance_m, dtype=float)
    y = np.asarray(alignment_m, dtype=float)
    if x.ndim != 1 or y.shape != x.shape or x.size < 2:
        raise ValueError(f"{who}: distance_m and alignment_m must be 1-D of equal length >= 2, "
                         f"got shapes {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"{who}: distance_m and alignment_m must be finite (no NaN/inf)")
    return x, y


@dataclass(frozen=True)
class TrackAlignment:
    """Lateral alignment y_t(x) of one track section on a uniform grid.

    Attributes
    ----------
    distance_m : ndarray
        Uniform, increasing 1-D grid of distances along the track [m].
    alignment_m : ndarray
        Lateral alignment at ``distance_m`` [m], same length.
    """

    distance_m: np.ndarray
    alignment_m: np.ndarray

    def __post_init__(self) -> None:
        x, y = _checked_series(self.distance_m, self.alignment_m, "TrackAlignment")
        dx = np.diff(x)
        if np.any(dx <= 0) or not np.allclose(dx, dx[0], rtol=1e-6, atol=0):
            raise ValueError("TrackAlignment: distance_m must be a uniform increasing grid "
                             "(use from_measured to resample)")
        x.setflags(write=False)
        y.setflags(write=False)
        object.__setattr__(self, "distance_m", x)
        object.__setattr__(self, "alignment_m", y)

    @property
    def dx_m(self) -> float:
        """Grid step [m]."""
        return float((self.distance_m[-1] - self.distance_m[0]) / (self.distance_m.size - 1))

    @property
    def length_m(self) -> float:
        """Distance covered by the grid [m]."""
        return float(self.distance_m[-1] - self.distance_m[0])

    def at(self, x_m, outside: str = "error"):
        """Alignment at distances ``x_m`` by linear interpolation [m].

        Parameters
        ----------
        x_m : array_like
            Distances, any shape [m].
        outside : {"error", "clamp"}
            Beyond the grid: raise ``ValueError`` (default; generate the track
            with a margin for the wheelset offsets and the last integrator
            stage), or hold the end values.

        Returns
        -------
        ndarray
            y_t(x_m), shape of ``x_m`` [m].

        Notes
        -----
        O(1) per point (index arithmetic on the uniform grid, no search).
        """
        x = np.asarray(x_m, dtype=float)
        x0 = self.distance_m[0]
        n = self.distance_m.size
        u = (x - x0) * (1.0 / self.dx_m)
        if outside == "error":
            if np.any(u < -1e-9) or np.any(u > n - 1 + 1e-9) or np.any(np.isnan(u)):
                raise ValueError(f"TrackAlignment.at: distance outside the track "
                                 f"[{x0:.3f}, {self.distance_m[-1]:.3f}] m: min {np.nanmin(x):.3f}, "
                                 f"max {np.nanmax(x):.3f} m")
        elif outside != "clamp":
            raise ValueError(f"TrackAlignment.at: outside must be 'error' or 'clamp', got {outside!r}")
        return _lerp(self.alignment_m, u, n, 0)


def _lerp(y, u, n, base):
    """Linear interpolation at grid coordinate u (clamped to [0, n - 1]) in y[base:base + n]."""
    u = np.clip(u, 0.0, n - 1.0)
    i = np.minimum(u.astype(np.intp), n - 2)
    frac = u - i
    i = i + base
    return y[i] + frac * (y[i + 1] - y[i])


class TrackStack:
    """Several runs' alignments in one array, so one call interpolates a whole batch.

    ``stack.at(x_m)`` with ``x_m`` of shape (..., n_runs) equals ``tracks[r].at(x_m[..., r])``
    for every run r (the same arithmetic; a test compares them).

    Parameters
    ----------
    tracks : sequence of TrackAlignment
        Grids starting at 0 m (as :func:`generate_alignment` makes them).
    """

    def __init__(self, tracks):
        if any(t.distance_m[0] != 0.0 for t in tracks):
            raise ValueError("TrackStack: every track grid must start at 0 m")
        self.n_pts = np.array([t.distance_m.size for t in tracks], dtype=np.intp)
        self.base = np.concatenate([[0], np.cumsum(self.n_pts)[:-1]]).astype(np.intp)
        self.inv_dx = np.array([1.0 / t.dx_m for t in tracks])
        self.y = np.concatenate([t.alignment_m for t in tracks])
        self.end_m = np.array([t.distance_m[-1] for t in tracks])

    def at(self, x_m) -> np.ndarray:
        """Alignment at distances ``x_m`` (..., n_runs) [m]; ``ValueError`` outside a run's track."""
        x = np.asarray(x_m, dtype=float)
        u = x * self.inv_dx
        n = self.n_pts
        if np.any(u < -1e-9) or np.any(u > n - 1 + 1e-9) or np.any(np.isnan(u)):
            bad = int(np.flatnonzero(np.any((u < -1e-9) | (u > n - 1 + 1e-9) | np.isnan(u),
                                            axis=tuple(range(u.ndim - 1))))[0])
            raise ValueError(f"TrackStack.at: distance outside the track of run {bad} "
                             f"[0, {self.end_m[bad]:.3f}] m")
        return _lerp(self.y, u, n, self.base)


@dataclass(frozen=True)
class TrackSpec:
    """Track-irregularity settings (``configs/track.yaml``), the keywords of :func:`generate_alignment`.

    Attributes
    ----------
    interference : str
        "low" or "high" (ERRI B176 level).
    dx_m : float
        Grid step [m].
    wavelength_min_m, wavelength_max_m : float
        Band of the realisation [m].
    amplitude_factor : float
        The one calibration factor of the irregularity amplitude at scale 1.0, fitted on the dry
        lateral creep force (docs/simulator.md, RMS table) [-].
    margin_m : float
        Extra length generated beyond the run and the wheelset offsets [m].
    """

    interference: str = "low"
    dx_m: float = 0.25
    wavelength_min_m: float = 2.0
    wavelength_max_m: float = 150.0
    amplitude_factor: float = 1.0
    margin_m: float = 50.0

    def __post_init__(self) -> None:
        if self.interference not in _INTERFERENCE:
            raise ValueError(f"TrackSpec.interference must be 'low' or 'high', got {self.interference!r}")
        _check_band(self.wavelength_min_m, self.wavelength_max_m)
        if not 0 < self.dx_m <= self.wavelength_min_m / 4:
            raise ValueError(f"TrackSpec.dx_m must be in (0, wavelength_min_m/4], got {self.dx_m!r}")
        if not self.amplitude_factor >= 0:
            raise ValueError(f"TrackSpec.amplitude_factor must be non-negative, got {self.amplitude_factor!r}")
        if not self.margin_m >= 0:
            raise ValueError(f"TrackSpec.margin_m must be non-negative, got {self.margin_m!r}")

    @property
    def spectrum(self) -> str:
        """The default track-spectrum family of these settings (``b176_low`` or ``b176_high``)."""
        return f"b176_{self.interference}"

    def generate(self, rng: np.random.Generator, length_m: float, scale: float = 1.0,
                 spectrum: str | None = None) -> TrackAlignment:
        """:func:`generate_alignment` with these settings (``length_m`` + ``margin_m``).

        ``spectrum`` (:data:`TRACK_SPECTRA`) replaces the configured ERRI B176 level; the amplitude
        factor and band apply to every spectrum.
        """
        return generate_alignment(rng, length_m + self.margin_m, dx_m=self.dx_m, interference=self.interference,
                                  scale=scale, amplitude_factor=self.amplitude_factor,
                                  wavelength_min_m=self.wavelength_min_m, wavelength_max_m=self.wavelength_max_m,
                                  spectrum=spectrum)


def _check_band(wavelength_min_m: float, wavelength_max_m: float) -> None:
    if not (0 < wavelength_min_m < wavelength_max_m):
        raise ValueError(f"need 0 < wavelength_min_m < wavelength_max_m, got "
                         f"{wavelength_min_m!r}, {wavelength_max_m!r}")


def generate_alignment(rng: np.random.Generator, length_m: float, *, dx_m: float = 0.25,
                       interference: str = "low", scale: float = 1.0, amplitude_factor: float = 1.0,
                       wavelength_min_m: float = 2.0, wavelength_max_m: float = 150.0,
                       spectrum: str | None = None) -> TrackAlignment:
    """A seeded realisation of the ERRI B176 (or FRA) lateral alignment.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the random phases; the same state gives the same track.
    length_m : float
        Track length from 0 [m] (include a margin for wheelset offsets).
    dx_m : float
        Grid step [m]; must resolve ``wavelength_min_m`` (dx <= wavelength_min/4).
    interference : {"low", "high"}
        Spectrum level, A_a = ``B176_LOW_A`` or ``B176_HIGH_A``.
    scale : float
        Irregularity scale: 1.0 full, 0.5 half (the paper's "full"/"half") [-].
    amplitude_factor : float
        The one calibration factor (configs/track.yaml, docs/simulator.md) [-].
    wavelength_min_m, wavelength_max_m : float
        Band limits of the realisation [m].
    spectrum : str, optional
        A family of :data:`TRACK_SPECTRA`; replaces ``interference`` when given.

    Returns
    -------
    TrackAlignment
        On the grid 0, dx, ..., >= length_m.

    Notes
    -----
    Sum of cosines with deterministic amplitudes and uniform random phases,

        y_t(x) = scale f sum_k sqrt(2 S_a(Omega_k) dOmega) cos(Omega_k x + phi_k),

    Omega_k = k dOmega, dOmega = 2 pi / L_p, over 2 pi / wavelength_max <=
    Omega_k <= 2 pi / wavelength_min, evaluated by one inverse real FFT on a
    period L_p = max(n_out dx, 4 wavelength_max) (so the band's low end is
    resolved on short tracks), then cut to the n_out = ceil(length/dx) + 1
    grid points; a long track is exactly one period, so its periodogram has
    no leakage outside the band. The variance is the
    Riemann sum of int S_a dOmega over the band.

    References
    ----------
    M. Shinozuka and C.-M. Jan, "Digital simulation of random processes and
    its applications", J. Sound Vib. 25 (1972); ERRI B176 (1993).
    """
    if interference not in _INTERFERENCE:
        raise ValueError(f"generate_alignment: interference must be 'low' or 'high', got {interference!r}")
    spectrum = f"b176_{interference}" if spectrum is None else spectrum
    spectrum_psd(spectrum, 1.0)  # ValueError naming an unknown spectrum
    _check_band(wavelength_min_m, wavelength_max_m)
    if not (length_m > 0 and dx_m > 0):
        raise ValueError(f"generate_alignment: length_m and dx_m must be positive, got {length_m!r}, {dx_m!r}")
    if dx_m > wavelength_min_m / 4:
        raise ValueError(f"generate_alignment: dx_m = {dx_m} does not resolve wavelength_min_m = "
                         f"{wavelength_min_m} (need dx <= wavelength_min/4)")
    if scale < 0 or amplitude_factor < 0:
        raise ValueError("generate_alignment: scale and amplitude_factor must be non-negative")
    n_out = int(np.ceil(length_m / dx_m - 1e-9)) + 1
    n_fft = max(n_out, int(np.ceil(4 * wavelength_max_m / dx_m)))  # a long track is exactly one period
    period = n_fft * dx_m
    d_omega = 2 * np.pi / period
    k = np.arange(n_fft // 2 + 1)
    omega = k * d_omega
    band = (omega >= 2 * np.pi / wavelength_max_m) & (omega <= 2 * np.pi / wavelength_min_m)
    if spectrum == f"b176_{interference}":  # today's arithmetic, bit for bit
        psd = b176_alignment_psd(omega, _INTERFERENCE[interference])
    else:
        psd = np.where(band, spectrum_psd(spectrum, np.where(band, omega, 1.0)), 0.0)
    amp = np.where(band, np.sqrt(2.0 * psd * d_omega), 0.0)
    phase = rng.uniform(0.0, 2 * np.pi, size=k.size)
    # irfft(c)[j] = (1/n) sum_k w_k Re(c_k e^{i 2 pi k j / n}), w = 2 except k = 0, n/2
    spectrum = (0.5 * n_fft * scale * amplitude_factor) * amp * np.exp(1j * phase)
    y = np.fft.irfft(spectrum, n=n_fft)[:n_out]
    return TrackAlignment(distance_m=np.arange(n_out) * dx_m, alignment_m=y)


def band_rms_m(track: TrackAlignment, wavelength_min_m: float = 3.0, wavelength_max_m: float = 70.0) -> float:
    """RMS of the alignment within a wavelength band, by FFT of the realisation [m].

    Parameters
    ----------
    track : TrackAlignment
    wavelength_min_m, wavelength_max_m : float
        Band limits [m] (default 3-70 m, the band of the ~1.4 mm RMS figure).

    Returns
    -------
    float
        sqrt(sum of the one-sided periodogram over the band) [m].

    Notes
    -----
    Parseval: var = sum_k |Y_k|^2 w_k / n^2 with w_k = 2 for 0 < k < n/2.
    The record is treated as one period (no window); use a long record.
    """
    _check_band(wavelength_min_m, wavelength_max_m)
    y = track.alignment_m - track.alignment_m.mean()
    n = y.size
    Y = np.fft.rfft(y)
    omega = 2 * np.pi * np.fft.rfftfreq(n, d=track.dx_m)
    w = np.full(Y.size, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    band = (omega >= 2 * np.pi / wavelength_max_m) & (omega <= 2 * np.pi / wavelength_min_m)
    return float(np.sqrt(np.sum(w[band] * np.abs(Y[band]) ** 2) / n**2))


def degrade_alignment(track: TrackAlignment, rng: np.random.Generator, fraction: float) -> TrackAlignment:
    """The same section after a little degradation between runs.

    Parameters
    ----------
    track : TrackAlignment
    rng : numpy.random.Generator
        Source of the change; same state, same degraded track.
    fraction : float
        Amplitude share of the independent change, 0 <= fraction <= 1 [-]
        (e.g. 0.05 from configs/track.yaml).

    Returns
    -------
    TrackAlignment
        y' = sqrt(1 - f^2) y + f z on the same grid.

    Notes
    -----
    z is a phase-randomised surrogate of y (same periodogram, uniform random
    phases), i.e. an independent realisation of the same spectrum, so the RMS
    and the spectrum stay about constant and the correlation of y' with y is
    about sqrt(1 - f^2).

    References
    ----------
    J. Theiler et al., "Testing for nonlinearity in time series: the method of
    surrogate data", Physica D 58 (1992).
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"degrade_alignment: fraction must be in [0, 1], got {fraction!r}")
    if fraction == 0.0:
        return track
    y = track.alignment_m
    mean = y.mean()
    Y = np.fft.rfft(y - mean)
    phase = rng.uniform(0.0, 2 * np.pi, size=Y.size)
    Z = np.abs(Y) * np.exp(1j * phase)
    Z[0] = 0.0
    if y.size % 2 == 0:
        Z[-1] = Y[-1].real  # the Nyquist bin is real
    z = np.fft.irfft(Z, n=y.size)
    y_new = mean + np.sqrt(1.0 - fraction**2) * (y - mean) + fraction * z
    return TrackAlignment(distance_m=track.distance_m, alignment_m=y_new)


def from_measured(distance_m, alignment_m, dx_m: float | None = None) -> TrackAlignment:
    """A TrackAlignment from a measured alignment record.

    Parameters
    ----------
    distance_m : array_like
        Strictly increasing distances, 1-D [m].
    alignment_m : array_like
        Lateral alignment at those distances [m].
    dx_m : float, optional
        Grid step [m]. If omitted and the record is uniform, it is kept as is;
        otherwise it is resampled (linear interpolation) at the median step.

    Returns
    -------
    TrackAlignment

    Raises
    ------
    ValueError
        Naming the problem: shapes, non-finite values, or distance not
        strictly increasing (with the first offending index).
    """
    x, y = _checked_series(distance_m, alignment_m, "from_measured")
    dx = np.diff(x)
    if np.any(dx <= 0):
        i = int(np.argmax(dx <= 0)) + 1
        raise ValueError(f"from_measured: distance_m must be strictly increasing; "
                         f"distance_m[{i}] = {x[i]!r} after {x[i - 1]!r}")
    uniform = np.allclose(dx, dx[0], rtol=1e-6, atol=0)
    if dx_m is None and uniform:
        return TrackAlignment(distance_m=x, alignment_m=y)
    step = float(np.median(dx)) if dx_m is None else float(dx_m)
    if not step > 0:
        raise ValueError(f"from_measured: dx_m must be positive, got {dx_m!r}")
    grid = x[0] + step * np.arange(int(np.floor((x[-1] - x[0]) / step + 1e-9)) + 1)
    return TrackAlignment(distance_m=grid, alignment_m=np.interp(grid, x, y))
