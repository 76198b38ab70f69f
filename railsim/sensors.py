"""Sensor models: white noise given as a density, a constant bias per run, anti-alias filter, decimation.

Pure numerics. The simulator integrates at about 1 kHz; each
sensor channel gets white noise of the configured density and a per-run bias
at that rate, then a causal 4th-order Butterworth anti-alias low-pass (40 Hz)
and decimation to 100 Hz, as a real data logger would. The same filter and
decimation without noise gives the ``true_<name>`` columns (docs/contracts.md).
Because the noise is a density [unit/sqrt(Hz)], the filtered noise level does
not depend on the integration rate.

Glossary: ``noise_density`` one-sided amplitude spectral density of the white
noise [unit/sqrt(Hz)]; ``bias_std`` standard deviation of the per-run constant
bias [unit]; ``quantisation`` output resolution, 0 for none [unit]. Kinds and
units: "acc" [m/s^2], "gyro" [rad/s], "disp" [m], "vel" [m/s], "yaw" [rad].
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numba
import numba.extending
import numpy as np
from llvmlite import ir

__all__ = [
    "SENSOR_KINDS",
    "SensorSpec",
    "SensorSuite",
    "StreamingAntiAlias",
    "anti_alias_decimate",
    "butterworth_sos",
    "decimation_factor",
    "filtered_noise",
    "filtered_noise_streams",
    "sosfilt_zi",
    "kind_of_channel",
    "measure",
    "warm_kernels",
]

SENSOR_KINDS = ("acc", "gyro", "disp", "vel", "yaw")
# column-name suffix -> kind, checked in this order (docs/contracts.md units)
_SUFFIX_KIND = (("_m_s2", "acc"), ("_rad_s", "gyro"), ("_m_s", "vel"), ("_rad", "yaw"), ("_m", "disp"))
FILTER_ORDER = 4


@dataclass(frozen=True)
class SensorSpec:
    """Noise model of one sensor kind.

    Attributes
    ----------
    noise_density : float
        One-sided white-noise density [unit/sqrt(Hz)]; per-sample standard
        deviation at rate fs is noise_density sqrt(fs / 2).
    bias_std : float
        Standard deviation of the constant bias drawn once per run [unit].
    quantisation : float
        Resolution of the recorded value, 0 for none [unit].
    """

    noise_density: float
    bias_std: float = 0.0
    quantisation: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value >= 0):
                raise ValueError(f"SensorSpec.{f.name} must be a finite non-negative number, got {value!r}")


@dataclass(frozen=True)
class SensorSuite:
    """Sensor specs by kind (``configs/sensors.yaml``); ``suite["gyro"]`` works too."""

    acc: SensorSpec
    gyro: SensorSpec
    disp: SensorSpec
    vel: SensorSpec
    yaw: SensorSpec

    def __getitem__(self, kind: str) -> SensorSpec:
        if kind not in SENSOR_KINDS:
            raise KeyError(f"unknown sensor kind {kind!r}: expected one of {', '.join(SENSOR_KINDS)}")
        return getattr(self, kind)

    @classmethod
    def noiseless(cls) -> "SensorSuite":
        """A suite with no noise, bias or quantisation (for checks)."""
        zero = SensorSpec(0.0, 0.0, 0.0)
        return cls(zero, zero, zero, zero, zero)


def kind_of_channel(name: str) -> str:
    """Sensor kind of a run-file channel from its unit suffix (docs/contracts.md).

    ``*_m_s2`` acc, ``*_rad_s`` gyro, ``*_m_s`` vel, ``*_rad`` yaw, ``*_m`` disp.
    """
    for suffix, kind in _SUFFIX_KIND:
        if name.endswith(suffix):
            return kind
    raise ValueError(f"channel {name!r}: no sensor kind for its unit suffix "
                     f"(expected one of {', '.join(s for s, _ in _SUFFIX_KIND)})")


def decimation_factor(fs_in_Hz: float, fs_out_Hz: float) -> int:
    """Integer ratio fs_in / fs_out; ``ValueError`` if it is not an integer >= 1."""
    if not (fs_in_Hz > 0 and fs_out_Hz > 0):
        raise ValueError(f"sample rates must be positive, got fs_in={fs_in_Hz!r}, fs_out={fs_out_Hz!r}")
    ratio = fs_in_Hz / fs_out_Hz
    q = int(round(ratio))
    if q < 1 or abs(ratio - q) > 1e-9 * ratio:
        raise ValueError(f"fs_in_Hz / fs_out_Hz = {fs_in_Hz} / {fs_out_Hz} = {ratio:g} is not an integer "
                         f"decimation factor")
    return q


def butterworth_sos(fs_in_Hz: float, cutoff_Hz: float = 40.0, order: int = FILTER_ORDER) -> np.ndarray:
    """Second-order sections of the Butterworth low-pass at ``cutoff_Hz`` [Hz], shape (order / 2, 6).

    Notes
    -----
    Computed from the formula instead of importing ``scipy.signal`` (1.8 s of start-up on this
    machine, issue 11), with the layout of ``scipy.signal.butter(order, cutoff_Hz, fs=fs_in_Hz,
    output="sos")`` (a test compares the two to 1e-12): analog prototype poles
    p_k = exp(j pi (2 k + N - 1) / (2 N)), k = 1..N, pre-warped corner
    Omega_c = 2 fs tan(pi f_c / fs), bilinear transform z = (2 fs + s) / (2 fs - s); N zeros at
    z = -1; overall gain Omega_c^N / prod(2 fs - Omega_c p_k), put on the first section; sections
    ordered as scipy's ``zpk2sos`` orders them, the pole pair nearest the unit circle last.

    References
    ----------
    A.V. Oppenheim and R.W. Schafer, Discrete-time signal processing (2010), sec. 7.2 (bilinear
    transform, pre-warping) and 7.3 (Butterworth poles).
    """
    if not 0 < cutoff_Hz < fs_in_Hz / 2:
        raise ValueError(f"cutoff_Hz = {cutoff_Hz} must be in (0, fs_in/2 = {fs_in_Hz / 2})")
    if order < 2 or order % 2:
        raise ValueError(f"butterworth_sos: order must be even and >= 2, got {order!r}")
    # scipy designs at fs = 2 with the normalised corner Wn = 2 f_c / fs_in: the same numbers
    fs2 = 4.0
    warped = fs2 * math.tan(math.pi * (2.0 * cutoff_Hz / fs_in_Hz) / 2.0)
    k = np.arange(1, order + 1)
    p_analog = warped * np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
    p = (fs2 + p_analog) / (fs2 - p_analog)
    gain = float(np.real(warped ** order / np.prod(fs2 - p_analog)))
    upper = p[np.imag(p) > 0]
    upper = upper[np.argsort(-np.abs(1.0 - np.abs(upper)), kind="stable")]  # furthest from |z| = 1 first
    sos = np.zeros((order // 2, 6))
    sos[:, 0:3] = (1.0, 2.0, 1.0)
    sos[:, 3] = 1.0
    sos[:, 4] = -2.0 * np.real(upper)
    sos[:, 5] = np.abs(upper) ** 2
    sos[0, 0:3] *= gain
    return sos


def sosfilt_zi(sos: np.ndarray) -> np.ndarray:
    """Steady-state filter state of cascaded sections for a unit step input, shape (n_sections, 2).

    As ``scipy.signal.sosfilt_zi`` (a test compares them): in the transposed direct form II
    y = b0 x + z0, z0' = b1 x - a1 y + z1, z1' = b2 x - a2 y, a section at rest on x = 1 has
    y = G = (b0 + b1 + b2) / (1 + a1 + a2), z1 = b2 - a2 G, z0 = b1 + b2 - (a1 + a2) G; each
    section's state is scaled by the DC gain of the sections before it.
    """
    sos = np.asarray(sos, dtype=float)
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for i, (b0, b1, b2, a0, a1, a2) in enumerate(sos):
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        g = (b0 + b1 + b2) / (1.0 + a1 + a2)
        zi[i] = scale * (b1 + b2 - (a1 + a2) * g), scale * (b2 - a2 * g)
        scale *= g
    return zi


class _DecimatingFilter:
    """The cascaded sections as one state-space system, stepped a decimation block at a time.

    The state is scipy's: the sections' transposed-direct-form-II states (n_sections, 2) in
    order, flattened, so :func:`sosfilt_zi` starts it. With s' = A s + B x, y = C s + D x per
    input sample, a block of q samples from an output instant is s(t + q) = A^q s(t) + M x(t..t+q-1),
    M[:, i] = A^(q-1-i) B, and only the output instants need y: 5.6 multiply-adds per input sample,
    all independent across the block, instead of 10 in a chain of dependent ones (2.5x faster on
    the simulator's record, issue 11). The sums are regrouped, so outputs differ from the
    section-by-section loop by rounding only (5e-15 relative; a test holds them to scipy's
    ``sosfilt`` to 1e-12).
    """

    def __init__(self, sos: np.ndarray, q: int):
        sos = np.asarray(sos, dtype=float)
        ns = sos.shape[0]
        n = 2 * ns

        def step(z, x):
            z = z.reshape(ns, 2).copy()
            u = x
            for k in range(ns):
                b0, b1, b2, a0, a1, a2 = sos[k] / sos[k, 3]
                v = b0 * u + z[k, 0]
                z[k, 0], z[k, 1] = b1 * u - a1 * v + z[k, 1], b2 * u - a2 * v
                u = v
            return z.reshape(-1), u

        self.A, self.C = np.empty((n, n)), np.empty(n)
        for j in range(n):
            self.A[:, j], self.C[j] = step(np.eye(n)[j], 0.0)
        self.B, self.D = step(np.zeros(n), 1.0)
        self.M = np.empty((n, q))
        power = np.eye(n)
        for i in range(q - 1, -1, -1):
            self.M[:, i] = power @ self.B
            power = self.A @ power
        self.Aq = power
        self.q = q

    def run(self, x: np.ndarray, state: np.ndarray, phase: int) -> np.ndarray:
        """Filter ``x`` (n_time, n_series) from ``state`` (n_state, n_series, updated in place);
        return the outputs at the input samples whose index, counted from ``phase`` (the index of
        ``x[0]`` modulo q), is a multiple of q."""
        x = np.ascontiguousarray(x, dtype=float)
        y = np.empty((-(-(len(x) + (phase % self.q)) // self.q), x.shape[1]))
        n_out = _decimate_rows(self.A, self.B, self.C, float(self.D), self.Aq, self.M, x, state, phase, y)
        return y[:n_out]


def anti_alias_decimate(x, fs_in_Hz: float, fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0,
                        axis: int = -1, initial=None):
    """Causal anti-alias low-pass, then decimation by an integer factor.

    Parameters
    ----------
    x : array_like
        Signal sampled at ``fs_in_Hz``, time along ``axis``, any batch shape [unit].
    fs_in_Hz, fs_out_Hz : float
        Input and output rates [Hz]; fs_in / fs_out must be an integer.
    cutoff_Hz : float
        -3 dB frequency of the 4th-order Butterworth filter, < fs_out / 2 [Hz].
    axis : int
        Time axis.
    initial : array_like, optional
        Value the filter has settled to before the first sample (its state is
        the steady state for this constant input), shape of ``x`` without
        ``axis``; default the first sample, so a record does not start with a
        filter transient.

    Returns
    -------
    ndarray
        Filtered samples 0, q, 2q, ... (q = fs_in / fs_out) along ``axis``:
        output sample k is at the input time of sample k q.

    Notes
    -----
    H(s) = 1 / B4(s / omega_c), B4 the 4th-order Butterworth polynomial,
    |H(j omega)|^2 = 1 / (1 + (f / f_c)^8), discretised by the bilinear
    transform with pre-warping (:func:`butterworth_sos`) and run as cascaded
    second-order sections (the state-space form of :class:`_DecimatingFilter`, which
    evaluates only the kept samples). Causal, like a real
    logger's filter: it delays the signal (group delay at low
    frequency, 2.613 / (2 pi f_c) = 10.4 ms at 40 Hz). Its equivalent noise bandwidth is
    f_c (pi/8) / sin(pi/8) = 1.026 f_c.

    References
    ----------
    S. Butterworth, "On the theory of filter amplifiers", Wireless Engineer 7
    (1930); A.V. Oppenheim and R.W. Schafer, Discrete-time signal processing (2010).
    """
    q = decimation_factor(fs_in_Hz, fs_out_Hz)
    if not cutoff_Hz < fs_out_Hz / 2:
        raise ValueError(f"cutoff_Hz = {cutoff_Hz} must be below the output Nyquist frequency {fs_out_Hz / 2}")
    sos = butterworth_sos(fs_in_Hz, cutoff_Hz)
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    if x.shape[-1] == 0:
        raise ValueError("anti_alias_decimate: empty time axis")
    x0 = x[..., 0] if initial is None else np.broadcast_to(np.asarray(initial, dtype=float), x.shape[:-1])
    batch = x.shape[:-1]
    rows = np.ascontiguousarray(x.reshape(-1, x.shape[-1]).T)           # (n_time, n_series)
    state = (sosfilt_zi(sos).reshape(-1, 1) * np.reshape(x0, -1)[None, :]).copy()  # steady state on x0
    y = _DecimatingFilter(sos, q).run(rows, state, 0)
    return np.moveaxis(y.T.reshape(*batch, -1), -1, axis)


def measure(truth: dict, kinds: dict, suite: SensorSuite, fs_in_Hz: float, rng: np.random.Generator,
            fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0) -> tuple[dict, dict]:
    """Measured and true sensor channels from the simulator's truth.

    Parameters
    ----------
    truth : dict[str, ndarray]
        Channel name -> true value at the integration rate, shape
        (n_runs, n_samples_in) (any batch shape, time last) [unit of the kind].
    kinds : dict[str, str]
        Channel name -> sensor kind ("acc", "gyro", "disp", "vel", "yaw"); same
        keys as ``truth`` (:func:`kind_of_channel` derives it from the name).
    suite : SensorSuite
        Noise model per kind.
    fs_in_Hz : float
        Integration (input) rate [Hz].
    rng : numpy.random.Generator
        Noise and bias source; channels draw in sorted-name order, so the result
        does not depend on the dict's order.
    fs_out_Hz, cutoff_Hz : float
        Output rate and anti-alias cutoff [Hz].

    Returns
    -------
    measured, true : dict[str, ndarray]
        Filtered and decimated channels, shape (n_runs, n_samples_out), with
        and without noise and bias.

    Notes
    -----
    Per input sample, measured_in = truth + b + n, with b ~ N(0, bias_std^2)
    once per run and channel and n ~ N(0, noise_density^2 fs_in / 2) white;
    both go through :func:`anti_alias_decimate` (filter started in the steady
    state of truth + b), then quantisation round(y / q) q if q > 0. After the
    filter the noise RMS is noise_density sqrt(1.026 cutoff): about
    0.0064 m/s^2 for 0.001 m/s^2/sqrt(Hz) and 0.045 deg/s for
    0.007 deg/s/sqrt(Hz) (configs/sensors.yaml), whatever fs_in.

    References
    ----------
    IEEE Std 952-1997 (gyro noise terms: angle random walk as a
    rate noise density).
    """
    if set(truth) != set(kinds):
        missing, extra = sorted(set(truth) - set(kinds)), sorted(set(kinds) - set(truth))
        raise ValueError(f"measure: kinds must name exactly the truth channels; "
                         f"no kind for {missing}, kind without data for {extra}")
    decimation_factor(fs_in_Hz, fs_out_Hz)
    sigma_scale = math.sqrt(fs_in_Hz / 2.0)
    measured, true = {}, {}
    for name in sorted(truth):
        spec = suite[kinds[name]] if kinds[name] in SENSOR_KINDS else None
        if spec is None:
            raise ValueError(f"measure: channel {name!r} has unknown kind {kinds[name]!r}; "
                             f"expected one of {', '.join(SENSOR_KINDS)}")
        x = np.asarray(truth[name], dtype=float)
        if x.ndim < 1 or not np.all(np.isfinite(x)):
            raise ValueError(f"measure: channel {name!r} must be a finite array with time last")
        bias, noise = _draw_bias_noise(spec, rng, x.shape, sigma_scale)
        noisy = x + bias
        if noise is not None:
            noisy = noisy + noise
        start = x[..., 0] + (bias[..., 0] if spec.bias_std > 0 else 0.0)
        y = anti_alias_decimate(noisy, fs_in_Hz, fs_out_Hz, cutoff_Hz, initial=start)
        if spec.quantisation > 0:
            y = np.round(y / spec.quantisation) * spec.quantisation
        measured[name] = y
        true[name] = anti_alias_decimate(x, fs_in_Hz, fs_out_Hz, cutoff_Hz)
    return measured, true


def _draw_bias_noise(spec: SensorSpec, rng: np.random.Generator, shape: tuple, sigma_scale: float):
    """One channel's draws, bias first: bias (shape[:-1] + (1,)) or 0.0, white noise (shape) or None."""
    bias = rng.normal(0.0, spec.bias_std, size=shape[:-1] + (1,)) if spec.bias_std > 0 else 0.0
    noise = rng.normal(0.0, spec.noise_density * sigma_scale, size=shape) if spec.noise_density > 0 else None
    return bias, noise


def filtered_noise(kinds: dict, suite: SensorSuite, fs_in_Hz: float, rng: np.random.Generator, n_in: int,
                   fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0) -> dict:
    """Filtered, decimated bias + white noise of one run's channels, without the truth.

    Parameters
    ----------
    kinds : dict[str, str]
        Channel name -> sensor kind, as in :func:`measure`.
    suite : SensorSuite
        Noise model per kind.
    fs_in_Hz : float
        Integration (input) rate [Hz].
    rng : numpy.random.Generator
        Noise and bias source, drawn as :func:`measure` draws it (channels in sorted-name order;
        per channel the bias, then the white noise of the ``n_in`` input samples).
    n_in : int
        Input samples of the run.
    fs_out_Hz, cutoff_Hz : float
        Output rate and anti-alias cutoff [Hz].

    Returns
    -------
    dict[str, ndarray]
        Channel name -> filtered noise at the output rate, ``ceil(n_in / q)`` samples [unit of the kind].

    Notes
    -----
    The anti-alias filter is linear, so ``filter(truth + bias + noise) = filter(truth) +
    filter(bias + noise)`` when both filters start settled (truth on its first sample, the noise
    part on the bias): adding this to the filtered truth gives :func:`measure`'s ``measured``
    before quantisation, with the filter designed once for all channels. A test checks it against
    :func:`measure` itself.

    The draws of every channel with both a bias and a noise density come from ONE
    ``standard_normal`` fill of the stream (channel by channel: its bias, then its ``n_in`` noise
    samples), scaled per channel: ``rng.normal(0, s)`` is ``0 + s * standard_normal``, so the values
    are bit for bit those of the per-channel draws (:func:`_filtered_noise_reference`, a test compares
    them), in about half the time. Where ``rng`` is numpy's default PCG64 generator, that fill, the
    scaling and the transposition into the filter's layout are one compiled loop
    (:func:`_normal_noise_rows`: numpy's own PCG64 step and ziggurat, about three times as fast as
    ``standard_normal``; a test holds it to numpy's stream and end state bit for bit), and the filter
    is designed once per rates (issue 11).
    """
    return filtered_noise_streams([(kinds, rng)], suite, fs_in_Hz, n_in, fs_out_Hz, cutoff_Hz)


def filtered_noise_streams(streams, suite: SensorSuite, fs_in_Hz: float, n_in: int, fs_out_Hz: float = 100.0,
                           cutoff_Hz: float = 40.0) -> dict:
    """:func:`filtered_noise` of several ``(kinds, rng)`` pairs (each pair's channels from its own generator),
    filtered in one pass: the filter acts on each channel alone, so the values are those of one
    :func:`filtered_noise` call per pair, bit for bit (a test compares them); channel names must not repeat."""
    q = decimation_factor(fs_in_Hz, fs_out_Hz)
    groups = [(sorted(kinds), rng) for kinds, rng in streams]
    names = [name for group, _ in groups for name in group]
    if len(set(names)) != len(names):
        raise ValueError("filtered_noise_streams: a channel name appears in more than one stream")
    specs = {name: suite[kinds[name]] for kinds, _ in streams for name in kinds}
    if not all(sp.bias_std > 0 and sp.noise_density > 0 for sp in specs.values()):
        out: dict = {}
        for kinds, rng in streams:
            out.update(_filtered_noise_reference(kinds, suite, fs_in_Hz, rng, n_in, fs_out_Hz, cutoff_Hz))
        return out
    sigma_scale = math.sqrt(fs_in_Hz / 2.0)
    bias = np.empty(len(names))
    raw = np.empty((n_in, len(names)))
    c0 = 0
    for group, rng in groups:
        c1 = c0 + len(group)
        bias_std = np.array([specs[name].bias_std for name in group])
        sigma = np.array([specs[name].noise_density * sigma_scale for name in group])
        words = _pcg64_words(rng)
        if words is not None:  # the generator's own draws, compiled (railsim.sensors._normal_noise_rows)
            _normal_noise_rows(words, bias_std, sigma, c0, bias, raw, np.empty((len(group), n_in + 1)))
            _set_pcg64_words(rng, words)
        else:
            z = rng.standard_normal((len(group), n_in + 1))
            bias[c0:c1] = z[:, 0] * bias_std
            raw[:, c0:c1] = (z[:, 1:] * sigma[:, None] + bias[c0:c1, None]).T
        c0 = c1
    filt, zi = _noise_filter(float(fs_in_Hz), float(cutoff_Hz), q)
    state = zi.reshape(-1, 1) * bias[None, :]
    y = filt.run(raw, state, 0)
    return {name: y[:, i] for i, name in enumerate(names)}


@functools.lru_cache(maxsize=8)
def _noise_filter(fs_in_Hz: float, cutoff_Hz: float, q: int) -> tuple:
    """The anti-alias filter of :func:`filtered_noise` and its unit steady state, designed once per rates
    (the design costs more than filtering a short run's noise; never modified)."""
    sos = butterworth_sos(fs_in_Hz, cutoff_Hz)
    return _DecimatingFilter(sos, q), sosfilt_zi(sos)


def _filtered_noise_reference(kinds: dict, suite: SensorSuite, fs_in_Hz: float, rng: np.random.Generator,
                              n_in: int, fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0) -> dict:
    """:func:`filtered_noise` drawn channel by channel as :func:`measure` draws (the reference, and the
    route for a channel without bias or noise)."""
    q = decimation_factor(fs_in_Hz, fs_out_Hz)
    sigma_scale = math.sqrt(fs_in_Hz / 2.0)
    names = sorted(kinds)
    raw = np.zeros((len(names), n_in))
    bias = np.zeros(len(names))
    for i, name in enumerate(names):
        b, noise = _draw_bias_noise(suite[kinds[name]], rng, (n_in,), sigma_scale)
        if suite[kinds[name]].bias_std > 0:
            bias[i] = b[0]
        if noise is not None:
            raw[i] = noise
    raw += bias[:, None]
    sos = butterworth_sos(fs_in_Hz, cutoff_Hz)
    state = sosfilt_zi(sos).reshape(-1, 1) * bias[None, :]
    y = _DecimatingFilter(sos, q).run(raw.T, state, 0)
    return {name: y[:, i] for i, name in enumerate(names)}


# --- numpy's standard normal stream, compiled --------------------------------------------------------
# numpy.random.Generator(PCG64).standard_normal: the PCG64 step (XSL-RR output of the 128-bit LCG,
# M.E. O'Neill, "PCG: a family of simple fast space-efficient statistically good algorithms for random
# number generation", HMC-CS-2014-0905) and numpy's ziggurat (numpy/random/src/distributions/
# distributions.c, random_standard_normal, with its 256-entry tables, which numba ships for its own
# Generator support). Bit for bit numpy's (tests/railsim/test_sensors.py); None where unavailable.
try:
    from numba.np.random._constants import fi_double as _ZIG_F, ki_double as _ZIG_K, wi_double as _ZIG_W
    from numba.np.random._constants import ziggurat_nor_inv_r as _ZIG_INV_R, ziggurat_nor_r as _ZIG_R
    _ZIG_F, _ZIG_K, _ZIG_W = _ZIG_F.copy(), _ZIG_K.copy(), _ZIG_W.copy()
except ImportError:  # pragma: no cover - another numba layout: numpy's own draws
    _ZIG_K = None
_PCG64_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_U64 = (1 << 64) - 1
_U8, _U1, _U11, _MANT = np.uint64(8), np.uint64(1), np.uint64(11), np.uint64(0x000FFFFFFFFFFFFF)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2^-53
_SIGN = np.array([1.0, -1.0])  # x * -1.0 is -x exactly


def _pcg64_words(rng) -> np.ndarray | None:
    """``rng``'s PCG64 state as uint64 words (state high, low, increment high, low), else None."""
    if _ZIG_K is None or type(getattr(rng, "bit_generator", None)) is not np.random.PCG64:
        return None
    st = rng.bit_generator.state["state"]
    return np.array([st["state"] >> 64, st["state"] & _U64, st["inc"] >> 64, st["inc"] & _U64], dtype=np.uint64)


def _set_pcg64_words(rng, words: np.ndarray) -> None:
    """Leave ``rng`` where the compiled draws left the stream (as if it had drawn them itself)."""
    full = rng.bit_generator.state
    full["state"]["state"] = (int(words[0]) << 64) | int(words[1])
    rng.bit_generator.state = full


@numba.extending.intrinsic
def _pcg64_step(typingctx, s_hi, s_lo, i_hi, i_lo):
    """PCG64's step ``s <- s M + inc`` (mod 2^128) in LLVM's 128-bit integers: (state high, low, output)."""
    u64 = numba.types.uint64
    sig = numba.types.UniTuple(u64, 3)(u64, u64, u64, u64)

    def codegen(context, builder, signature, args):
        i128, i64 = ir.IntType(128), ir.IntType(64)
        c64 = ir.Constant(i128, 64)

        def join(hi, lo):
            return builder.or_(builder.shl(builder.zext(hi, i128), c64), builder.zext(lo, i128))

        st = builder.add(builder.mul(join(args[0], args[1]), ir.Constant(i128, _PCG64_MULT)), join(args[2], args[3]))
        hi, lo = builder.trunc(builder.lshr(st, c64), i64), builder.trunc(st, i64)
        x, rot = builder.xor(hi, lo), builder.lshr(hi, ir.Constant(i64, 58))   # XSL-RR output
        left = builder.and_(builder.sub(ir.Constant(i64, 0), rot), ir.Constant(i64, 63))
        out = builder.or_(builder.lshr(x, rot), builder.shl(x, left))
        return context.make_tuple(builder, signature.return_type, [hi, lo, out])

    return sig, codegen


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _normal_noise_rows(words, bias_std, sigma, c0, bias, out, z):
    """Channel by channel (c = 0 .. len(sigma) - 1, column c0 + c of ``bias`` and ``out``): ``bias = z *
    bias_std[c]``, then ``out[t] = z * sigma[c] + bias`` for t = 0 .. n_time - 1, each z the next standard
    normal of the PCG64 stream ``words`` (advanced in place). The draws go to ``z`` (len(sigma), n_time + 1)
    first, then transposed in blocks of 64 samples (column writes straight into ``out`` miss the cache);
    ``z`` comes from numpy, whose large allocations get transparent huge pages (one from numba's allocator
    page-faulted 4 KiB at a time: +1 s of system time in the stage)."""
    n_t, n_c = out.shape[0], sigma.size
    s_hi, s_lo, i_hi, i_lo = words[0], words[1], words[2], words[3]
    for c in range(n_c):
        zc = z[c]
        for t in range(n_t + 1):
            while True:  # numpy's random_standard_normal
                s_hi, s_lo, r = _pcg64_step(s_hi, s_lo, i_hi, i_lo)
                idx = r & np.uint64(0xFF)
                r = r >> _U8
                rabs = (r >> _U1) & _MANT
                # rabs < 2^52: int64 or uint64 to double is exact; the sign from a table, not a branch
                # (a random sign is a mispredicted branch half the time: 8.5 against 3.1 ns per draw)
                x = (np.int64(rabs) * _ZIG_W[idx]) * _SIGN[r & _U1]
                if rabs < _ZIG_K[idx]:
                    break
                if idx == 0:  # the tail
                    while True:
                        s_hi, s_lo, r1 = _pcg64_step(s_hi, s_lo, i_hi, i_lo)
                        xx = -_ZIG_INV_R * np.log1p(-(np.int64(r1 >> _U11) * _TO_UNIT))
                        s_hi, s_lo, r2 = _pcg64_step(s_hi, s_lo, i_hi, i_lo)
                        yy = -np.log1p(-(np.int64(r2 >> _U11) * _TO_UNIT))
                        if yy + yy > xx * xx:
                            break
                    x = -(_ZIG_R + xx) if (rabs >> _U8) & _U1 else _ZIG_R + xx
                    break
                s_hi, s_lo, r1 = _pcg64_step(s_hi, s_lo, i_hi, i_lo)
                u = np.int64(r1 >> _U11) * _TO_UNIT
                if (_ZIG_F[idx - 1] - _ZIG_F[idx]) * u + _ZIG_F[idx] < np.exp(-0.5 * x * x):
                    break
            zc[t] = x
        bias[c0 + c] = z[c, 0] * bias_std[c]
    words[0], words[1] = s_hi, s_lo
    for t0 in range(0, n_t, 64):
        t1 = min(t0 + 64, n_t)
        for c in range(n_c):
            sg = sigma[c]
            b = bias[c0 + c]
            for t in range(t0, t1):
                out[t, c0 + c] = z[c, 1 + t] * sg + b



def warm_kernels(fs_in_Hz: float = 1000.0, fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0) -> None:
    """Compile (or load from numba's cache) the compiled loops of this module, with the argument types the
    simulator passes (:func:`filtered_noise` with noise and bias, :class:`StreamingAntiAlias`), on a few
    samples: ``pipeline.sim_pool`` runs it in a process of its own beside the integration kernel's compile."""
    spec = SensorSpec(1.0, 1.0)
    filtered_noise({"x_m": "disp"}, SensorSuite(spec, spec, spec, spec, spec), fs_in_Hz, np.random.default_rng(0),
                   20, fs_out_Hz, cutoff_Hz)
    StreamingAntiAlias(fs_in_Hz, fs_out_Hz, cutoff_Hz).push(np.zeros((20, 2, 2)))


class StreamingAntiAlias:
    """:func:`anti_alias_decimate` fed chunk by chunk, time along axis 0.

    Parameters
    ----------
    fs_in_Hz, fs_out_Hz, cutoff_Hz : float
        As :func:`anti_alias_decimate` [Hz].

    Notes
    -----
    The filter starts settled on the first sample it is given (as :func:`anti_alias_decimate`
    with ``initial=None``) and carries its state between chunks, so the concatenated output equals
    the one-shot result over the whole record (a test compares them). :meth:`push` returns the
    decimated samples of the chunk and the output index of the first.
    """

    def __init__(self, fs_in_Hz: float, fs_out_Hz: float = 100.0, cutoff_Hz: float = 40.0):
        self.q = decimation_factor(fs_in_Hz, fs_out_Hz)
        if not cutoff_Hz < fs_out_Hz / 2:
            raise ValueError(f"cutoff_Hz = {cutoff_Hz} must be below the output Nyquist frequency {fs_out_Hz / 2}")
        self.sos = butterworth_sos(fs_in_Hz, cutoff_Hz)
        self._filter = _DecimatingFilter(self.sos, self.q)
        self._state = None
        self._n_in = 0  # input samples filtered so far

    def push(self, chunk: np.ndarray) -> tuple[int, np.ndarray]:
        """Filter the next ``chunk`` (time along axis 0); return (first output index, decimated samples)."""
        x = np.ascontiguousarray(chunk, dtype=float).reshape(len(chunk), -1)
        if self._state is None:
            self._state = sosfilt_zi(self.sos).reshape(-1, 1) * x[0][None, :]
        n_done = self._n_in
        picked = self._filter.run(x, self._state, n_done % self.q).reshape(-1, *chunk.shape[1:])
        self._n_in += len(chunk)
        return -(-n_done // self.q), picked


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _decimate_rows(A, B, C, D, Aq, M, x, s, phase, y):
    """:meth:`_DecimatingFilter.run` on x (n_time, n_series), state s (n_state, n_series) in place,
    outputs into y; returns how many. Series innermost, on a local copy of the state (LLVM then
    knows it aliases nothing), so every loop over the series vectorises."""
    n_t, n_x = x.shape
    n, q = M.shape
    z = s.copy()  # copies and buffer swaps, no slice assignment: its error-message code is ~1.5 CPU-s of compile
    tmp = np.empty((n, n_x))
    t = 0
    o = 0
    while t < n_t:
        if (phase + t) % q == 0:
            yr = y[o]
            xr = x[t]
            for m in range(n_x):
                yr[m] = D * xr[m]
            for j in range(n):
                cj = C[j]
                zj = z[j]
                for m in range(n_x):
                    yr[m] += cj * zj[m]
            o += 1
            if t + q <= n_t:  # a whole block: s <- A^q s + M x(t..t+q-1)
                for i in range(n):
                    ti = tmp[i]
                    for m in range(n_x):
                        ti[m] = 0.0
                    for j in range(n):
                        a = Aq[i, j]
                        zj = z[j]
                        for m in range(n_x):
                            ti[m] += a * zj[m]
                    for k in range(q):
                        b = M[i, k]
                        xk = x[t + k]
                        for m in range(n_x):
                            ti[m] += b * xk[m]
                z, tmp = tmp, z
                t += q
                continue
        xr = x[t]  # one sample (a chunk's first samples before an output instant, or its tail)
        for i in range(n):
            ti = tmp[i]
            b = B[i]
            for m in range(n_x):
                ti[m] = b * xr[m]
            for j in range(n):
                a = A[i, j]
                zj = z[j]
                for m in range(n_x):
                    ti[m] += a * zj[m]
        z, tmp = tmp, z
        t += 1
    for i in range(n):
        for m in range(n_x):
            s[i, m] = z[i, m]
    return o
