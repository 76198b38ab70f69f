"""High-level simulator: a batch of :class:`RunSpec` -> list of :class:`RunResult`.

One pass integrates all runs of a batch together (states of shape
(30, n_runs)) with fixed-step RK4 at ``SimulatorSettings.dt_s`` (1 kHz),
records the truth at every step, then anti-aliases (40 Hz) and decimates to
100 Hz with ``railsim.sensors.StreamingAntiAlias`` and adds the filtered sensor
noise and bias of ``railsim.sensors.filtered_noise_streams`` (together: ``railsim.sensors.measure``).
Pure numerics: no file I/O; randomness from the seeds in each RunSpec.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import re

import numpy as np

from railsim.contact import contact_patch
from railsim.dynamics import N_STATES, PSI_BODY, PSI_BOGIE, VEL, Y_BODY, Y_BOGIE, Y_WS, PlanViewModel
from railsim.integrate import rk4_step
from railsim.kernel import (N_REC, REC_NAMES, STATE_ROWS, family_order, fill_columns, kernel_constants, rk4_chunk,
                            rk4_chunk_one, stack_constants, track_inputs)
from railsim.params import AdhesionLevels, VehicleParams
from railsim.scenarios import polach_arrays
from railsim.sensors import SensorSuite, StreamingAntiAlias, filtered_noise_streams
from railsim.track import TrackSpec, TrackStack, degrade_alignment
from railsim.variants import nominal_variant


#: batches of fewer runs take the kernel's one-run-at-a-time path (railsim.kernel.rk4_chunk_one; crossover
#: measured between 3 and 4 runs, docs/simulator.md)
SMALL_BATCH = 4


#: the compiled path records and filters the 1 kHz record in blocks of this many output samples (200 steps
#: at 1 kHz -> 100 Hz: 8.8 MB for 128 runs instead of a chunk's 44 MB, which left the cache between the
#: kernel writing it and the filter reading it)
_RECORD_BLOCK = 20


def _record_cuts(c0: int, kc: int, n_settle: int, block: int) -> list[int]:
    """Sub-chunk bounds (steps from the chunk start c0, 0 and kc included) of a chunk of kc steps: the
    record's start and every multiple of ``block`` recorded steps after it. ``block`` is a multiple of the
    decimation factor, so each cut falls on an output instant and the streaming filter's blocks tile
    across it exactly as without the cut (``railsim.sensors._decimate_rows``)."""
    rel0 = c0 - n_settle
    first = -rel0 if rel0 < 0 else (-rel0) % block or block
    return [0, *range(first, kc, block), kc]


class SimulationError(ValueError):
    """A run went unstable or produced NaN."""


@dataclass(frozen=True)
class SimulatorSettings:
    """Numerical and sensor-placement settings (``configs/simulator.yaml``).

    Attributes
    ----------
    dt_s : float
        RK4 integration step [s] (1 ms: primary bush modes near 28 Hz, docs/simulator.md).
    output_rate_Hz : float
        Sample rate of the run files [Hz].
    cutoff_Hz : float
        Anti-alias low-pass corner before decimation [Hz].
    damper_exponent : float
        Bouc-Wen exponent of the elasto-plastic friction yaw damper [-].
    settle_s : float
        Simulated before t = 0 and discarded, so the start transient dies out [s].
    start_distance_m : float
        Position of wheelset 1 along the section at t = 0 [m].
    max_wheelset_lateral_m : float
        |y_w - y_t| beyond this is treated as unstable (flange contact) [m].
    batch_size : int
        Runs integrated together in one pass.
    chunk_steps : int
        Steps whose inputs are precomputed at once.
    engine : str
        ``numba``: the compiled kernel (``railsim.kernel``, the default); ``numpy``: the vectorised
        numpy right-hand side, the reference the tests compare the kernel against.
    """

    dt_s: float = 1e-3
    output_rate_Hz: float = 100.0
    cutoff_Hz: float = 40.0
    damper_exponent: float = 4.0
    settle_s: float = 2.0
    start_distance_m: float = 150.0
    max_wheelset_lateral_m: float = 0.02
    batch_size: int = 32
    chunk_steps: int = 2000
    engine: str = "numba"

    def __post_init__(self) -> None:
        for name in ("dt_s", "output_rate_Hz", "cutoff_Hz", "max_wheelset_lateral_m", "batch_size",
                     "chunk_steps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SimulatorSettings.{name} must be positive, got {getattr(self, name)!r}")
        if self.engine not in ("numba", "numpy"):
            raise ValueError(f"SimulatorSettings.engine must be 'numba' or 'numpy', got {self.engine!r}")
        if self.settle_s < 0 or self.start_distance_m < 0:
            raise ValueError("SimulatorSettings.settle_s and start_distance_m must be non-negative")
        ratio = 1.0 / (self.dt_s * self.output_rate_Hz)
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"SimulatorSettings: 1/dt_s must be a multiple of output_rate_Hz, "
                             f"got dt_s={self.dt_s}, output_rate_Hz={self.output_rate_Hz}")
        if self.cutoff_Hz >= 0.5 * self.output_rate_Hz:
            raise ValueError("SimulatorSettings.cutoff_Hz must be below the output Nyquist frequency")


@dataclass(frozen=True)
class RunSpec:
    """One simulated run.

    Attributes
    ----------
    run_id : str
        Letters, digits, ``-``, ``_`` only (docs/contracts.md).
    speed_m_s : float
        Constant forward speed [m/s].
    duration_s : float
        Recorded duration [s].
    profile : object
        Adhesion profile (``railsim.scenarios.AdhesionProfile``).
    irregularity_scale : float
        Scale of the track alignment (1.0 full, 0.5 half) [-].
    track_seed : int
        Seed of the section's irregularity realisation.
    noise_seed : int
        Seed of the sensor noise.
    section : str
        Track section id.
    pass_index : int
        Repeat index over the section.
    scenario : str
        Scenario name for the metadata.
    degrade_fraction : float
        Track degradation applied to the section for this pass [-] (0: none).
    degrade_seed : int
        Seed of the degradation.
    extra : dict
        More metadata (scenario details).
    vehicle : railsim.variants.VehicleVariant, optional
        The fleet vehicle of the run (its parameters, families and sensor factors); None: the
        simulator's nominal vehicle.
    track_spectrum : str, optional
        Track-spectrum family of the section (``railsim.track.TRACK_SPECTRA``); None: the
        simulator's ``TrackSpec``.
    """

    run_id: str
    speed_m_s: float
    duration_s: float
    profile: Any
    irregularity_scale: float = 1.0
    track_seed: int = 1
    noise_seed: int = 1
    section: str = "S01"
    pass_index: int = 0
    scenario: str = "constant_dry"
    degrade_fraction: float = 0.0
    degrade_seed: int = 0
    extra: dict = field(default_factory=dict)
    vehicle: Any = None
    track_spectrum: str | None = None

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_-]+", self.run_id or ""):
            raise ValueError(f"RunSpec.run_id {self.run_id!r}: only letters, digits, '-' and '_' allowed")
        if not (np.isfinite(self.speed_m_s) and self.speed_m_s > 0):
            raise ValueError(f"run {self.run_id}: speed_m_s must be positive, got {self.speed_m_s!r}")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"run {self.run_id}: duration_s must be positive, got {self.duration_s!r}")
        if not (np.isfinite(self.irregularity_scale) and self.irregularity_scale >= 0):
            raise ValueError(f"run {self.run_id}: irregularity_scale must be >= 0, got {self.irregularity_scale!r}")
        if not 0 <= self.degrade_fraction < 1:
            raise ValueError(f"run {self.run_id}: degrade_fraction must be in [0, 1), got {self.degrade_fraction!r}")


#: sensor channels: name -> (source channel in the 1 kHz record, sensor kind)
def _sensor_channels() -> dict[str, tuple[str, str]]:
    ch: dict[str, tuple[str, str]] = {}
    for k in range(1, 5):
        ch[f"ws{k}_lateral_disp_m"] = (f"y_ws{k}", "disp")
        ch[f"ws{k}_lateral_vel_m_s"] = (f"vy_ws{k}", "vel")
        ch[f"ws{k}_yaw_rad"] = (f"psi_ws{k}", "yaw")
        ch[f"ws{k}_yaw_rate_rad_s"] = (f"vpsi_ws{k}", "gyro")
    for j in range(1, 3):
        ch[f"bogie{j}_lateral_acc_m_s2"] = (f"acc_bogie{j}", "acc")
        ch[f"bogie{j}_lateral_disp_m"] = (f"y_bogie{j}", "disp")
        ch[f"bogie{j}_lateral_vel_m_s"] = (f"vy_bogie{j}", "vel")
        ch[f"bogie{j}_yaw_rad"] = (f"psi_bogie{j}", "yaw")
        ch[f"bogie{j}_yaw_rate_rad_s"] = (f"vpsi_bogie{j}", "gyro")
    ch["body_lateral_disp_m"] = ("y_body", "disp")
    ch["body_lateral_vel_m_s"] = ("vy_body", "vel")
    ch["body_lateral_acc_m_s2"] = ("acc_body", "acc")
    ch["body_yaw_rate_rad_s"] = ("vpsi_body", "gyro")  # body-IMU gyro (issue 10): last, so the others' noise is unchanged
    return ch


SENSOR_CHANNELS = _sensor_channels()
TRUTH_CHANNELS = tuple(f"ws{k}_{q}" for k in range(1, 5) for q in
                       ("lateral_creep_force_N", "creep_moment_Nm", "gravitational_force_N"))
# record layout at the integration rate (one definition, shared with the compiled kernel)
_REC = REC_NAMES
_RI = {name: i for i, name in enumerate(_REC)}
_STATE_ROWS = STATE_ROWS
_R_STATES = slice(_RI["y_ws1"], _RI["vpsi_bogie2"] + 1)  # rows copied from the state, in _STATE_ROWS order
_R_FC = slice(_RI["Fc1"], _RI["Fc4"] + 1)
_R_MC = slice(_RI["Mc1"], _RI["Mc4"] + 1)
_R_FG = slice(_RI["Fg1"], _RI["Fg4"] + 1)
assert len(_STATE_ROWS) == _R_STATES.stop - _R_STATES.start
#: channels added after the first release draw their noise from their own stream (seeded by the run's
#: noise seed and the channel's number here), so the noise of every older channel stays bit-identical
LATE_CHANNELS = ("body_yaw_rate_rad_s",)
_SENSOR_KINDS = {name: kind for name, (_, kind) in SENSOR_CHANNELS.items() if name not in LATE_CHANNELS}


@dataclass
class RunResult:
    """Output of one run at the output rate.

    Attributes
    ----------
    spec : RunSpec
    columns : dict of str -> ndarray
        The docs/contracts.md columns, in order.
    metadata : dict
        Run metadata (docs/contracts.md section 1), JSON-serialisable.
    """

    spec: RunSpec
    columns: dict
    metadata: dict

    def to_frame(self):
        """The run as a pandas DataFrame (one row per sample)."""
        import pandas as pd  # noqa: PLC0415 (lazy: ~0.3 s of `adhesion simulate`, which writes from the arrays)

        return pd.DataFrame(self.columns)


class Simulator:
    """Batched simulator of the 14-DOF plan-view Mk.3 coach.

    Parameters
    ----------
    vehicle : VehicleParams
    levels : AdhesionLevels
    settings : SimulatorSettings
    suite : object, optional
        ``railsim.sensors.SensorSuite`` (noise and bias of each sensor kind).
    track_spec : TrackSpec, optional
        Track irregularity (``configs/track.yaml``): spectrum level, calibrated amplitude factor,
        grid step, wavelength band and margin of the alignment; default ``TrackSpec()``.
    """

    def __init__(self, vehicle: VehicleParams, levels: AdhesionLevels,
                 settings: SimulatorSettings | None = None, suite=None, track_spec=None):
        self.vehicle = vehicle
        self.levels = levels
        self.settings = settings or SimulatorSettings()
        self.suite = suite or SensorSuite.noiseless()
        self.track_spec = track_spec or TrackSpec()
        self.offsets_m = np.asarray(vehicle.wheelset_offsets_m, dtype=float)
        self._contexts: dict = {}
        nominal = self._context(None)
        self.patch, self.model, self._kernel = nominal.patch, nominal.model, nominal.kernel

    def _context(self, variant) -> "_VehicleContext":
        """Model, contact patch, kernel constants and sensor suite of a fleet vehicle (cached by id)."""
        key = None if variant is None else variant.vehicle_id
        ctx = self._contexts.get(key)
        if ctx is None:
            vehicle = self.vehicle if variant is None else variant.params
            geometry = ("bogie_semi_wheelbase_m", "bogie_semi_spacing_m")
            if any(getattr(vehicle, g) != getattr(self.vehicle, g) for g in geometry):
                raise ValueError(f"vehicle {key}: wheelset geometry must be the simulator's (one class per simulator)")
            suite = self.suite if variant is None else variant.sensor_suite(self.suite)
            ctx = _VehicleContext(vehicle, suite, self.settings.damper_exponent, variant)
            self._contexts[key] = ctx
        return ctx

    # --- inputs ------------------------------------------------------------------
    def alignment(self, spec: RunSpec):
        """Track alignment of the run's section (its spectrum family, scaled, degraded for the pass)."""
        length_m = self.settings.start_distance_m + spec.speed_m_s * spec.duration_s
        track = self.track_spec.generate(np.random.default_rng(spec.track_seed), length_m,
                                         scale=spec.irregularity_scale, spectrum=spec.track_spectrum)
        if spec.degrade_fraction > 0:
            track = degrade_alignment(track, np.random.default_rng(spec.degrade_seed), spec.degrade_fraction)
        return track

    def _check_start(self, specs, x1_m: np.ndarray) -> None:
        """ValueError naming the first run whose last wheelset would start before the track (x1_m [m] at the start)."""
        short = np.flatnonzero(x1_m - self.offsets_m[-1] < 0)
        if short.size:
            spec = specs[short[0]]
            raise ValueError(f"run {spec.run_id}: start_distance_m = {self.settings.start_distance_m} m is too "
                             f"short for settle_s = {self.settings.settle_s} s at {spec.speed_m_s:.1f} m/s")

    # --- simulation --------------------------------------------------------------
    def simulate(self, specs: Sequence[RunSpec], record: bool = True, progress=None) -> list[RunResult]:
        """Simulate ``specs`` in batches of ``settings.batch_size``.

        ``progress``, if given, is called with the number of runs finished after each batch.
        Raises :class:`SimulationError` naming the run if a run goes unstable or NaN.
        """
        specs = list(specs)
        out: list[RunResult] = []
        bs = self.settings.batch_size
        for i in range(0, len(specs), bs):
            out.extend(self.simulate_batch(specs[i:i + bs], record=record))
            if progress is not None:
                progress(len(specs[i:i + bs]))
        return out

    def simulate_batch(self, specs: Sequence[RunSpec], record: bool = True, x0: np.ndarray | None = None,
                       keep_raw: bool = False, on_chunk=None, on_result=None):
        """Integrate ``specs`` in one pass.

        Parameters
        ----------
        specs : sequence of RunSpec
            Runs of equal ``duration_s``.
        record : bool
            If False, return the final states (N_STATES, n_runs) only (benchmarks, checks).
        x0 : ndarray, optional
            Initial states (N_STATES, n_runs) at the start of the settling time; default zero.
        keep_raw : bool
            Keep the noise-free 1 kHz record in ``self.last_raw_record`` (checks only: large).
        on_chunk : callable, optional
            Called as ``on_chunk(steps_done, steps_total)`` after each chunk (progress bars).
        on_result : callable, optional
            Called with each :class:`RunResult` as soon as it is made, which is then not kept
            (the return value is an empty list): writes runs out without holding the batch.

        The compiled kernel integrates a batch that mixes fleet vehicles (``RunSpec.vehicle``) and
        model families in one pass (per-run parameters, :func:`railsim.kernel.stack_constants`); the
        numpy reference path integrates one pass per vehicle (each has its own matrices). A run's
        output does not depend on its batch.
        """
        ctxs = [self._context(sp.vehicle) for sp in specs]
        if self.settings.engine == "numba":
            return self._simulate_families(specs, ctxs, record, x0, keep_raw, on_chunk, on_result)
        if len({id(c) for c in ctxs}) <= 1:
            return self._simulate_group(specs, ctxs, record, x0, keep_raw, on_chunk, on_result)
        if keep_raw:
            raise ValueError("simulate_batch: keep_raw needs the runs of one vehicle on the numpy engine")
        groups: dict = {}
        for r, ctx in enumerate(ctxs):
            groups.setdefault(id(ctx), []).append(r)
        X_all = np.empty((N_STATES, len(specs)))
        results: list = [None] * len(specs)
        for rows in groups.values():
            sub = [specs[r] for r in rows]
            x0_g = None if x0 is None else np.array(x0, dtype=float).reshape(N_STATES, len(specs))[:, rows]
            out = self._simulate_group(sub, [ctxs[r] for r in rows], record, x0_g, False, None, on_result)
            if not record:
                X_all[:, rows] = out
            elif on_result is None:
                for r, res in zip(rows, out):
                    results[r] = res
        if not record:
            return X_all
        return [] if on_result is not None else results

    def _simulate_families(self, specs, ctxs: list, record, x0, keep_raw, on_chunk, on_result):
        """The kernel's pass: runs reordered into the family segments of :func:`railsim.kernel.family_order`."""
        n = len(specs)
        order, bounds = family_order([c.model.damper_model == "friction" for c in ctxs],
                                     [c.model.creep_model != "polach" for c in ctxs])
        if np.array_equal(order, np.arange(n)):
            return self._simulate_group(specs, ctxs, record, x0, keep_raw, on_chunk, on_result, bounds)
        back = np.argsort(order)
        x0_o = None if x0 is None else np.array(x0, dtype=float).reshape(N_STATES, n)[:, order]
        out = self._simulate_group([specs[i] for i in order], [ctxs[i] for i in order], record, x0_o, keep_raw,
                                   on_chunk, on_result, bounds)
        if not record:
            return out[:, back]
        if keep_raw:
            self.last_raw_record = self.last_raw_record[:, :, back]
        return out if on_result is not None else [out[i] for i in back]

    def _simulate_group(self, specs, ctxs: list, record, x0, keep_raw, on_chunk, on_result, bounds=None):
        """:meth:`simulate_batch` in one pass; ``ctxs[r]`` is run r's vehicle (one vehicle on the numpy engine).

        ``bounds``: the kernel's family segments (:func:`railsim.kernel.family_order`; the runs are in that order).
        """
        s = self.settings
        n = len(specs)
        h = s.dt_s
        durations = {sp.duration_s for sp in specs}
        if len(durations) != 1:
            raise ValueError("simulate_batch: all runs of a batch need the same duration_s")
        duration = durations.pop()
        n_settle = int(round(s.settle_s / h))
        n_rec = int(round(duration / h))
        n_total = n_settle + n_rec
        tracks = [self.alignment(sp) for sp in specs]
        V = np.array([sp.speed_m_s for sp in specs], dtype=float)
        X = np.zeros((N_STATES, n)) if x0 is None else np.array(x0, dtype=float).reshape(N_STATES, n)
        raw = [] if keep_raw else None
        if record:
            # streaming anti-alias filter + decimation of the 1 kHz record, chunk by chunk
            stream = StreamingAntiAlias(1.0 / h, s.output_rate_Hz, s.cutoff_Hz)
            n_out = -(-n_rec // stream.q)
            block = _RECORD_BLOCK * stream.q
            buf = np.empty((min(s.chunk_steps, block) if s.engine == "numba" else s.chunk_steps, len(_REC), n))
            dec = np.empty((n_out, len(_REC), n), dtype=np.float32)

        def emit(seg):
            if raw is not None:
                raw.append(seg.copy())
            k0, picked = stream.push(seg)
            dec[k0:k0 + len(picked)] = picked
        ctx = ctxs[0] if ctxs else self._context(None)
        model = ctx.model
        # the batch's vehicles: owner[r] indexes run r's vehicle in `vehicles`
        vehicles: list = []
        owner = np.empty(n, dtype=np.int64)
        for r, c in enumerate(ctxs):
            if not any(c is v for v in vehicles):
                vehicles.append(c)
            owner[r] = next(i for i, v in enumerate(vehicles) if v is c)
        members = [np.flatnonzero(owner == i) for i in range(len(vehicles))]
        if s.engine == "numba":
            kernel = stack_constants([v.kernel for v in vehicles], owner).astuple()
        elif len(vehicles) > 1:
            raise ValueError("_simulate_group: the numpy engine integrates one vehicle per pass")

        def f(Xs, u):
            return model.rhs_fast(Xs, u[0], u[1], u[2])

        gy_k = np.array([v.model.K_gy / v.vehicle.wheelset_mass_kg for v in vehicles])[owner]
        K = s.chunk_steps
        stack = TrackStack(tracks)
        keys = ("mu0", "kA", "kS", "A", "B_s_m")
        # constant profiles: one parameter set per run for the whole run
        fixed = [r for r, sp in enumerate(specs) if sp.profile.kind == "constant"]
        varying = [r for r, sp in enumerate(specs) if sp.profile.kind != "constant"]
        const = {key: np.array([getattr(self.levels[specs[r].profile.level], key) for r in fixed]) for key in keys}
        if s.engine == "numba":
            # the constant runs' packed creep inputs, once per batch (each vehicle's pack_inputs on its runs)
            fixed_a = np.array(fixed, dtype=np.int64)
            packed_const = np.empty((5, len(fixed)))
            inv_V, lV = np.empty(n), np.empty(n)
            for v, cols in zip(vehicles, members):
                iv, *rest = v.model.pack_inputs(V[cols], *(np.zeros(len(cols)) for _ in keys))
                inv_V[cols], lV[cols] = iv
                sel = np.flatnonzero(np.isin(fixed_a, cols))
                if sel.size:
                    iv, *rest = v.model.pack_inputs(V[fixed_a[sel]], const["mu0"][sel], const["A"][sel],
                                                    const["B_s_m"][sel], const["kA"][sel], const["kS"][sel])
                    for q, a in enumerate(rest):
                        packed_const[q, sel] = a
            yt = np.empty((2 * K + 1, 4, n))
            gy = np.empty((2 * K + 1, 4, n))
            par_all = np.empty((K, 5, 4, n))
        for c0 in range(0, n_total, K):
            kc = min(K, n_total - c0)
            rec_from = max(n_settle - c0, 0) if record else kc  # first recorded step of the chunk
            if c0 == 0:
                self._check_start(specs, s.start_distance_m + V * ((c0 - n_settle) * h))
            if s.engine == "numba":
                yt, gy = yt[:2 * kc + 1], gy[:2 * kc + 1]
                bad = track_inputs(stack.y, stack.base, stack.n_pts, stack.inv_dx, V, self.offsets_m,
                                   s.start_distance_m, c0 - n_settle, h, gy_k, yt, gy)
                if bad >= 0:
                    raise ValueError(f"TrackStack.at: distance outside the track of run {bad} "
                                     f"[0, {stack.end_m[bad]:.3f}] m")
                par_k = par_all[:kc]
                fill_columns(par_k, fixed_a, packed_const)
                t_step = (c0 - n_settle + np.arange(kc)) * h
                for r in varying:
                    sp = specs[r]
                    pos = (s.start_distance_m + V[r] * t_step)[None, :] - self.offsets_m[:, None]  # (4, kc) [m]
                    t_ws = t_step[None, :] - self.offsets_m[:, None] / sp.speed_m_s
                    arr = polach_arrays(sp.profile, self.levels, t_ws.ravel(), pos.ravel(), labels=False)
                    raw_p = [np.asarray(arr[key], dtype=float).reshape(4, -1).T[:, :, None] for key in keys]
                    mu0, kA, kS, A, B = raw_p
                    _, *rest = ctxs[r].model.pack_inputs(V[r:r + 1], mu0, A, B, kA, kS)
                    for q, a in enumerate(rest):
                        par_k[:, q, :, r] = a[:, :, 0]
                X = np.ascontiguousarray(X)
                # the record in blocks of `block` steps, each filtered while it is in cache: the cuts fall on
                # record samples that are multiples of the decimation factor, so the filter's arithmetic is
                # that of one push per chunk (_record_cuts)
                cuts = _record_cuts(c0, kc, n_settle, block) if record else [0, kc]
                for a, b in zip(cuts[:-1], cuts[1:]):
                    sub_from = min(max(rec_from - a, 0), b - a)
                    rec = buf[:b - a - sub_from] if record else np.empty((0, N_REC, n))
                    args = (X, yt[2 * a:2 * b + 1], gy[2 * a:2 * b + 1], par_k[a:b], inv_V, lV, h, rec, sub_from)
                    if n < SMALL_BATCH:  # a lone run: scalar code per run (railsim.kernel.rk4_chunk_one)
                        rk4_chunk_one(*args, *kernel)
                    else:
                        rk4_chunk(*args, *kernel, bounds)
                    if len(rec):
                        emit(rec)
            else:
                t_half = (c0 - n_settle + 0.5 * np.arange(2 * kc + 1)) * h
                x1 = s.start_distance_m + V * t_half[:, None]             # wheelset 1 (2 kc + 1, n) [m]
                pos = x1[:, None, :] - self.offsets_m[None, :, None]      # every wheelset (2 kc + 1, 4, n) [m]
                yt = stack.at(pos)
                par = {key: np.empty((kc, 4, n)) for key in keys}
                for key in keys:
                    par[key][:, :, fixed] = const[key]
                t_step = t_half[0:2 * kc:2]
                for r in varying:
                    sp = specs[r]
                    t_ws = t_step[None, :] - self.offsets_m[:, None] / sp.speed_m_s
                    arr = polach_arrays(sp.profile, self.levels, t_ws.ravel(), pos[0:2 * kc:2, :, r].T.ravel(),
                                        labels=False)
                    for key in par:
                        par[key][:, :, r] = np.asarray(arr[key], dtype=float).reshape(4, -1).T
                gy = gy_k * yt
                inv_V, m1, m2, nbV, kA, kS = model.pack_inputs(V, par["mu0"], par["A"], par["B_s_m"],
                                                               par["kA"], par["kS"])
                for m in range(kc):
                    pk = (inv_V, m1[m], m2[m], nbV[m], kA[m], kS[m])
                    u0 = (yt[2 * m], gy[2 * m], pk)
                    uh = (yt[2 * m + 1], gy[2 * m + 1], pk)
                    u1 = (yt[2 * m + 2], gy[2 * m + 2], pk)
                    if m >= rec_from:
                        k1, Fc, Mc = model.rhs_fast(X, u0[0], u0[1], pk, return_forces=True)
                        self._record(buf[m - rec_from], X, k1, Fc, Mc, yt[2 * m], ctx)
                        X = rk4_step(f, X, h, u0, uh, u1, k1=k1)
                    else:
                        X = rk4_step(f, X, h, u0, uh, u1)
            self._check(X, yt[-1], specs, (c0 + kc - n_settle) * h)
            if on_chunk is not None:
                on_chunk(c0 + kc, n_total)
            if record and c0 + kc > n_settle and s.engine != "numba":
                emit(buf[:c0 + kc - max(c0, n_settle)])
        if not record:
            return X
        if raw is not None:
            self.last_raw_record = np.concatenate(raw)
        if on_result is None:
            return [self._finish(sp, dec[:, :, r], n_rec, ctxs[r]) for r, sp in enumerate(specs)]
        for r, sp in enumerate(specs):
            on_result(self._finish(sp, dec[:, :, r], n_rec, ctxs[r]))
        return []

    def _record(self, row, X, k1, Fc, Mc, yt, ctx):
        off = ctx.vehicle.bogie_accelerometer_offset_m
        row[_R_STATES] = X[_STATE_ROWS]
        for j in range(2):  # accelerometer at `off` ahead of the bogie centre: y_b'' + off psi_b''
            row[_RI[f"acc_bogie{j + 1}"]] = k1[VEL + Y_BOGIE[j]] + off * k1[VEL + PSI_BOGIE[j]]
        row[_RI["y_body"]] = X[Y_BODY]
        row[_RI["vy_body"]] = X[VEL + Y_BODY]
        row[_RI["acc_body"]] = k1[VEL + Y_BODY]
        row[_R_FC] = Fc
        row[_R_MC] = Mc
        row[_R_FG] = ctx.model.gravitational_force_N(X, yt)
        row[_RI["yt1"]] = yt[0]
        row[_RI["vpsi_body"]] = X[VEL + PSI_BODY]

    def _check(self, X, yt, specs, t_s):
        bad = ~np.all(np.isfinite(X), axis=0)
        bad |= np.max(np.abs(X[list(Y_WS)] - yt), axis=0) > self.settings.max_wheelset_lateral_m
        if np.any(bad):
            names = ", ".join(specs[i].run_id for i in np.flatnonzero(bad))
            raise SimulationError(
                f"simulation unstable or NaN by t = {t_s:.2f} s in run(s) {names}: wheelset lateral "
                f"displacement beyond {self.settings.max_wheelset_lateral_m} m relative to the track")

    def _finish(self, spec: RunSpec, dec: np.ndarray, n_rec: int, ctx) -> RunResult:
        """Columns and metadata of one run from its filtered, decimated record (n_out, n_channels).

        The noise-free channels are the record itself. Measured channels use the linearity of the
        anti-alias filter: ``filter(truth + bias + noise) = filter(truth) + filter(bias + noise)``,
        then the suite's quantisation, as ``railsim.sensors.measure`` does it.
        """
        s = self.settings
        suite = ctx.suite
        n_out = dec.shape[0]
        dec = dec.astype(float)
        true = {name: dec[:, _RI[src]] for name, (src, _) in SENSOR_CHANNELS.items()}
        streams = [(_SENSOR_KINDS, np.random.default_rng(spec.noise_seed))]
        streams += [({name: SENSOR_CHANNELS[name][1]}, np.random.default_rng([spec.noise_seed, i]))
                    for i, name in enumerate(LATE_CHANNELS, start=1)]
        noise = filtered_noise_streams(streams, suite, 1.0 / s.dt_s, n_rec, s.output_rate_Hz, s.cutoff_Hz)
        measured = {}
        for name, (_, kind) in SENSOR_CHANNELS.items():
            y = true[name] + noise[name]
            qz = suite[kind].quantisation
            measured[name] = np.round(y / qz) * qz if qz > 0 else y
        dec_truth = {"track_alignment_m": dec[:, _RI["yt1"]]}
        for k in range(1, 5):
            dec_truth[f"ws{k}_lateral_creep_force_N"] = dec[:, _RI[f"Fc{k}"]]
            dec_truth[f"ws{k}_creep_moment_Nm"] = dec[:, _RI[f"Mc{k}"]]
            dec_truth[f"ws{k}_gravitational_force_N"] = dec[:, _RI[f"Fg{k}"]]
        dec = dec_truth
        t = np.arange(n_out) / s.output_rate_Hz
        x1 = s.start_distance_m + spec.speed_m_s * t
        arr = polach_arrays(spec.profile, self.levels, t, x1)
        cols: dict[str, np.ndarray] = {
            "time_s": t, "distance_m": x1, "speed_m_s": np.full(n_out, spec.speed_m_s),
            "adhesion_level": np.asarray(arr["level"]).astype(np.int8),
            "mu": np.asarray(arr["mu0"], dtype=float),
            "track_alignment_m": dec["track_alignment_m"],
        }
        for k in range(1, 5):
            for q in ("lateral_creep_force_N", "creep_moment_Nm", "gravitational_force_N"):
                cols[f"ws{k}_{q}"] = dec[f"ws{k}_{q}"]
        for name in SENSOR_CHANNELS:
            cols[name] = np.asarray(measured[name]).reshape(-1)[:n_out]
        for name in SENSOR_CHANNELS:
            cols[f"true_{name}"] = np.asarray(true[name]).reshape(-1)[:n_out]
        meta = {
            "run_id": spec.run_id, "source": "sim", "vehicle": self.vehicle.name, "section": spec.section,
            "track_seed": int(spec.track_seed), "noise_seed": int(spec.noise_seed),
            "pass_index": int(spec.pass_index), "speed_m_s": float(spec.speed_m_s),
            "speed_kmh": float(spec.speed_m_s * 3.6), "irregularity_scale": float(spec.irregularity_scale),
            "scenario": spec.scenario, "duration_s": float(spec.duration_s),
            "sample_rate_Hz": float(s.output_rate_Hz), "degrade_fraction": float(spec.degrade_fraction),
            "start_distance_m": float(s.start_distance_m), "interference": self._interference(spec),
            "irregularity_amplitude_factor": float(self.track_spec.amplitude_factor),
            "dt_s": float(s.dt_s), "accelerometer_offset_m": float(ctx.vehicle.bogie_accelerometer_offset_m),
            **self.variant_metadata(spec, ctx),
            **spec.extra,
            "adhesion_profile": spec.profile.to_dict() if hasattr(spec.profile, "to_dict") else repr(spec.profile),
        }
        return RunResult(spec, cols, meta)

    def _interference(self, spec: RunSpec) -> str:
        """ERRI B176 level of the run (``low``/``high``), or the FRA class name for an FRA spectrum."""
        spectrum = spec.track_spectrum or self.track_spec.spectrum
        return spectrum[len("b176_"):] if spectrum.startswith("b176_") else spectrum

    def variant_metadata(self, spec: RunSpec, ctx=None) -> dict:
        """The fleet-variation metadata of a run (docs/contracts.md): vehicle id, families, draw."""
        ctx = ctx or self._context(spec.vehicle)
        variant = ctx.variant or nominal_variant(self.vehicle, self.vehicle.name)
        return {"vehicle_id": variant.vehicle_id, "damper_model": ctx.vehicle.damper_model,
                "creep_model": ctx.vehicle.creep_model,
                "track_spectrum": spec.track_spectrum or self.track_spec.spectrum,
                "variant_seed": int(variant.variant_seed), "vehicle_params_json": variant.params_json()}


class _VehicleContext:
    """What the integration needs of one vehicle: parameters, model, contact patch, kernel constants, sensors."""

    def __init__(self, vehicle: VehicleParams, suite, damper_exponent: float, variant=None):
        self.vehicle, self.suite, self.variant = vehicle, suite, variant
        self.patch = contact_patch(vehicle)
        self.model = PlanViewModel(vehicle, self.patch, damper_exponent=damper_exponent)
        self.kernel = kernel_constants(self.model, vehicle.bogie_accelerometer_offset_m)

