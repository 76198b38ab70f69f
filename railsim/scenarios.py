"""Adhesion scenarios: which creep-law parameters act where and when.

Pure numerics. An :class:`AdhesionProfile` describes the
adhesion along the track and in time: a constant level, a step (at a time, or
at a distance that each wheelset reaches in turn), contaminated patches on a
base level, or a continuously varying, seeded profile. Every profile is
reduced to one continuous *level coordinate* u(t, x) in [0, 3] (0 dry,
1 wet, 2 low, 3 very low); :func:`polach_arrays` maps u to Polach parameters,
interpolating between adjacent levels for fractional u.

Glossary: ``u`` level coordinate [-]; ``time_s`` time [s]; ``distance_m``
distance along the track of the wheelset in question [m].
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from railsim.params import AdhesionLevel, AdhesionLevels

__all__ = ["AdhesionProfile", "PROFILE_KINDS", "level_coordinate", "polach_arrays"]

PROFILE_KINDS = ("constant", "step", "patches", "varying")
_N_LEVELS = len(AdhesionLevel)
_U_MAX = float(_N_LEVELS - 1)


@dataclass(frozen=True)
class AdhesionProfile:
    """Adhesion along the track and in time. Build it with the class-method constructors.

    Attributes
    ----------
    kind : str
        "constant", "step", "patches" or "varying".
    level : AdhesionLevel
        Constant level; the level before a step; the base of patches.
    to_level : AdhesionLevel or None
        Level after a step.
    at_s, at_m : float or None
        Step time [s] or step distance [m] (exactly one for a step).
    patches_m : tuple of (start_m, length_m, AdhesionLevel)
        Contaminated stretches [m, m, -]; a later patch wins where they overlap.
    knot_spacing_m : float or None
        Spacing of the varying profile's knots, the first at 0 m [m].
    knot_u : tuple of float
        Level coordinate at the knots of a varying profile [-], in [0, 3].
    """

    kind: str
    level: AdhesionLevel = AdhesionLevel.DRY
    to_level: AdhesionLevel | None = None
    at_s: float | None = None
    at_m: float | None = None
    patches_m: tuple = ()
    knot_spacing_m: float | None = None
    knot_u: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in PROFILE_KINDS:
            raise ValueError(f"AdhesionProfile.kind must be one of {', '.join(PROFILE_KINDS)}, got {self.kind!r}")
        object.__setattr__(self, "level", AdhesionLevel.parse(self.level))
        if self.kind == "step":
            if self.to_level is None:
                raise ValueError("AdhesionProfile step: to_level is required")
            object.__setattr__(self, "to_level", AdhesionLevel.parse(self.to_level))
            if (self.at_s is None) == (self.at_m is None):
                raise ValueError("AdhesionProfile step: give exactly one of at_s (time) or at_m (distance)")
            at = self.at_s if self.at_s is not None else self.at_m
            if not np.isfinite(at):
                raise ValueError(f"AdhesionProfile step: the step position must be finite, got {at!r}")
        if self.kind == "patches":
            clean = []
            for i, entry in enumerate(self.patches_m):
                try:
                    start, length, lvl = entry
                except (TypeError, ValueError):
                    raise ValueError(f"AdhesionProfile patch {i}: expected (start_m, length_m, level), "
                                     f"got {entry!r}") from None
                if not (np.isfinite(start) and np.isfinite(length) and length > 0):
                    raise ValueError(f"AdhesionProfile patch {i}: start_m must be finite and length_m "
                                     f"positive, got start_m={start!r}, length_m={length!r}")
                clean.append((float(start), float(length), AdhesionLevel.parse(lvl)))
            object.__setattr__(self, "patches_m", tuple(clean))
        if self.kind == "varying":
            u = np.asarray(self.knot_u, dtype=float)
            if u.ndim != 1 or u.size < 2 or not np.all(np.isfinite(u)) or np.any((u < 0) | (u > _U_MAX)):
                raise ValueError(f"AdhesionProfile varying: knot_u must be >= 2 finite values in [0, {_U_MAX:g}]")
            if not (self.knot_spacing_m is not None and self.knot_spacing_m > 0):
                raise ValueError(f"AdhesionProfile varying: knot_spacing_m must be positive, "
                                 f"got {self.knot_spacing_m!r}")
            object.__setattr__(self, "knot_u", tuple(float(v) for v in u))

    # --- constructors ---
    @classmethod
    def constant(cls, level) -> "AdhesionProfile":
        """One level everywhere and always."""
        return cls(kind="constant", level=AdhesionLevel.parse(level))

    @classmethod
    def step(cls, from_level, to_level, at_s: float | None = None, at_m: float | None = None) -> "AdhesionProfile":
        """``from_level`` before, ``to_level`` from time ``at_s`` [s] on, or from distance ``at_m`` [m] on."""
        return cls(kind="step", level=AdhesionLevel.parse(from_level), to_level=AdhesionLevel.parse(to_level),
                   at_s=None if at_s is None else float(at_s), at_m=None if at_m is None else float(at_m))

    @classmethod
    def patches(cls, base, patches) -> "AdhesionProfile":
        """``base`` level with contaminated stretches ``[(start_m, length_m, level), ...]``."""
        return cls(kind="patches", level=AdhesionLevel.parse(base), patches_m=tuple(tuple(p) for p in patches))

    @classmethod
    def varying(cls, rng, length_m: float, period_m: float = 200.0, step_std: float = 0.8,
                start_level=None) -> "AdhesionProfile":
        """A seeded, smoothly varying profile: a reflected random walk of u over knots.

        Parameters
        ----------
        rng : numpy.random.Generator or int
            Generator, or a seed for ``numpy.random.default_rng``.
        length_m : float
            Track length the knots must cover [m]; beyond it the last value holds.
        period_m : float
            Knot spacing, the length scale of the variation [m].
        step_std : float
            Standard deviation of the walk's step between knots, in levels [-].
        start_level : AdhesionLevel or str, optional
            Value at 0 m; default drawn uniformly in [0, 3].

        Notes
        -----
        u_{k+1} = reflect(u_k + N(0, step_std^2)) into [0, 3]; between knots
        u(x) = u_k + (u_{k+1} - u_k) (1 - cos(pi f)) / 2, f the fraction of the
        knot interval: continuous slope, no overshoot, so u stays in [0, 3].
        """
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if not (length_m > 0 and period_m > 0 and step_std >= 0):
            raise ValueError("AdhesionProfile.varying: length_m and period_m must be positive, step_std >= 0")
        n = int(np.ceil(length_m / period_m)) + 1
        u = np.empty(max(n, 2))
        u[0] = gen.uniform(0.0, _U_MAX) if start_level is None else float(AdhesionLevel.parse(start_level))
        steps = gen.normal(0.0, step_std, size=u.size - 1)
        for k in range(1, u.size):  # reflect at the bounds (period 2 U_MAX)
            v = np.mod(u[k - 1] + steps[k - 1], 2 * _U_MAX)
            u[k] = 2 * _U_MAX - v if v > _U_MAX else v
        return cls(kind="varying", knot_spacing_m=float(period_m), knot_u=tuple(u))

    # --- evaluation ---
    def level_coordinate(self, time_s, distance_m) -> np.ndarray:
        """Level coordinate u in [0, 3] at the given times [s] and distances [m] (broadcast)."""
        t = np.asarray(time_s, dtype=float)
        x = np.asarray(distance_m, dtype=float)
        shape = np.broadcast_shapes(t.shape, x.shape)
        if self.kind == "constant":
            return np.full(shape, float(self.level))
        if self.kind == "step":
            after = (t >= self.at_s) if self.at_s is not None else (x >= self.at_m)
            return np.broadcast_to(np.where(after, float(self.to_level), float(self.level)), shape).copy()
        if self.kind == "patches":
            u = np.full(shape, float(self.level))
            xb = np.broadcast_to(x, shape)
            for start, length, lvl in self.patches_m:
                u[(xb >= start) & (xb < start + length)] = float(lvl)
            return u
        knots = np.asarray(self.knot_u)
        pos = np.clip(np.broadcast_to(x, shape) / self.knot_spacing_m, 0.0, knots.size - 1.0)
        i = np.minimum(pos.astype(np.intp), knots.size - 2)
        w = 0.5 * (1.0 - np.cos(np.pi * (pos - i)))
        return knots[i] + w * (knots[i + 1] - knots[i])

    def to_dict(self) -> dict:
        """JSON-safe description (for run metadata); :meth:`from_dict` inverts it."""
        d = {"kind": self.kind, "level": self.level.label}
        if self.kind == "step":
            d.update(to_level=self.to_level.label, at_s=self.at_s, at_m=self.at_m)
        elif self.kind == "patches":
            d["patches_m"] = [[s, ln, lv.label] for s, ln, lv in self.patches_m]
        elif self.kind == "varying":
            d.update(knot_spacing_m=self.knot_spacing_m, knot_u=list(self.knot_u))
            del d["level"]
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "AdhesionProfile":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        known = {"kind", "level", "to_level", "at_s", "at_m", "patches_m", "knot_spacing_m", "knot_u"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"AdhesionProfile.from_dict: unknown key(s) {', '.join(unknown)}; "
                             f"known: {', '.join(sorted(known))}")
        kw = dict(data)
        kw["patches_m"] = tuple(tuple(p) for p in kw.get("patches_m", ()))
        kw["knot_u"] = tuple(kw.get("knot_u", ()))
        return cls(**kw)


_PARAM_NAMES = ("mu0", "kA", "kS", "A", "B_s_m")
_GEOMETRIC = ("mu0", "kA", "kS")  # interpolated log-linearly (they span an order of magnitude)


@functools.lru_cache(maxsize=16)
def _level_table(levels: AdhesionLevels) -> dict:
    """Per-parameter arrays over levels 0..3, with level 3 repeated (so u = 3 has a next row)."""
    params = levels.as_list()
    table = {name: np.array([getattr(p, name) for p in params] + [getattr(params[-1], name)])
             for name in _PARAM_NAMES}
    log_slope = np.log(table["kA"][:_N_LEVELS] + table["kS"][:_N_LEVELS])
    if np.any(np.diff(log_slope) >= 0):
        raise ValueError("AdhesionLevels: kA + kS (the initial slope) must fall from dry to very_low")
    table["_mid_log_slope"] = 0.5 * (log_slope[:-1] + log_slope[1:])  # decreasing
    return table


def level_coordinate(profile: AdhesionProfile, time_s, distance_m) -> np.ndarray:
    """Same as ``profile.level_coordinate(time_s, distance_m)``."""
    return profile.level_coordinate(time_s, distance_m)


def polach_arrays(profile: AdhesionProfile, levels: AdhesionLevels, time_s, distance_m, labels: bool = True) -> dict:
    """Polach parameters of the profile at the given times and distances.

    Parameters
    ----------
    profile : AdhesionProfile
    levels : AdhesionLevels
        Parameter sets of the four levels (``configs/adhesion_levels.yaml``).
    time_s : float or array_like
        Time [s], broadcast with ``distance_m``.
    distance_m : array_like
        Distance of each wheelset along the track [m] (wheelsets 2-4 reach a
        distance step later than wheelset 1).
    labels : bool
        False: a varying profile's ``level`` is left out (the integrator's inputs need only the
        parameters; the label's logarithm is about a fifth of the cost).

    Returns
    -------
    dict of ndarray, all of the broadcast shape of ``time_s`` and ``distance_m``
        ``mu0``, ``kA``, ``kS``, ``A``, ``B_s_m`` (keyword arguments of
        :func:`railsim.creep.polach_creep_forces`), ``mu`` (= mu0, the truth
        column), ``level`` (int8 AdhesionLevel, the label) and ``u`` (the
        continuous level coordinate).

    Notes
    -----
    At a level coordinate u with i = floor(u), f = u - i the parameters are
    interpolated between levels i and i + 1: log-linearly for mu0, kA, kS
    (p = p_i (p_{i+1} / p_i)^f, so the initial slope changes geometrically)
    and linearly for A and B. Integer u returns the configured values exactly.
    ``level`` is the level nearest in initial slope on a log scale: the level
    whose log(kA + kS) is closest to that of the interpolated set (f11 cancels).
    Cost: about 30 element-wise numpy operations on the output shape (a few
    tens of microseconds for (4, 64) arrays); a constant profile is cheaper.
    Call it once per integrator step rather than per stage if that matters.

    References
    ----------
    O. Polach, Wear 258 (2005) 992-1000 (the parameter sets); docs/simulator.md.
    """
    table = _level_table(levels)
    if profile.kind == "constant":  # fast path: no interpolation
        shape = np.broadcast_shapes(np.shape(time_s), np.shape(distance_m))
        p = levels[profile.level]
        out = {name: np.full(shape, getattr(p, name)) for name in _PARAM_NAMES}
        out.update(level=np.full(shape, int(profile.level), dtype=np.int8), u=np.full(shape, float(profile.level)))
        out["mu"] = out["mu0"]
        return out
    u = profile.level_coordinate(time_s, distance_m)
    i = np.clip(np.floor(u).astype(np.intp), 0, _N_LEVELS - 1)
    if profile.kind != "varying":  # integer levels only: a table look-up
        out = {name: table[name][i] for name in _PARAM_NAMES}
        out.update(level=i.astype(np.int8), mu=out["mu0"], u=u)
        return out
    f = u - i
    out = {}
    for name in _PARAM_NAMES:
        lo, hi = table[name][i], table[name][i + 1]
        out[name] = lo * (hi / lo) ** f if name in _GEOMETRIC else lo + f * (hi - lo)
    if labels:
        log_slope = np.log(out["kA"] + out["kS"])
        out["level"] = np.sum(log_slope[..., None] < table["_mid_log_slope"], axis=-1).astype(np.int8)
    out["mu"] = out["mu0"]
    out["u"] = u
    return out
