"""Reading the fault lines of one demodulation band: the lines each family predicts, their
prominence at every speed of a grid, and each family's evidence (method: `bearing_jax.diagnose`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import signal as sg
from .defects import DEFECT_FAULTS, defect_type
from .geometry import BearingGeometry, fault_frequencies

SHAFT_LINES = ("fr", "2fr", "3fr")
"""Names of the shaft lines read (and reported last) in every band."""

SHAFT_VISIBLE_DB = 10.0
"""Mean prominence (dB) of fr, 2 fr, 3 fr above which shaft harmonics are masked."""

_SIDEBAND_WEIGHT = 0.25
_SEARCH_BINS = 1.0  # each line is searched within +-1 bin of its frequency at a grid speed
_MAX_BINS = 2
_MASK_BINS = 1.0
_MASK_FRACTION = 1e-3
_FIT_MIN_DB = 6.0  # lines weaker than this (over the local median) do not steer the speed fit
FAMILIES = DEFECT_FAULTS
"""The defect families scored."""


class Line(NamedTuple):
    """One spectral line read off the squared envelope spectrum.

    Attributes:
        name: e.g. "BPFO", "2BPFO", "BPFI-fr", "4BSF+FTF", "fr".
        hz: the interpolated frequency of the peak found (Hz).
        prominence_db: its amplitude over the local median of the spectrum (dB).
    """

    name: str
    hz: float
    prominence_db: float


class LineSpec(NamedTuple):
    name: str
    family: str  # "outer", "inner", "ball", "cage" or "shaft"
    hz_per_rpm: float
    weight: float  # in its order's strength (0: reported only)
    order: int  # the harmonic order k it belongs to


def line_specs(geometry: BearingGeometry, n_harmonics: int) -> list[LineSpec]:
    per_rpm = fault_frequencies(geometry, 1.0).as_dict()
    fr, ftf = per_rpm["fr"], per_rpm["ftf"]
    specs = []
    for family in FAMILIES:
        cls = defect_type(family)
        f0 = float(cls.fault_frequency(geometry, 1.0))
        orders = range(1, n_harmonics + 1)
        specs += [LineSpec(cls.harmonic_label(k), family, k * f0, 1.0, k) for k in orders]
        if cls.sideband_name is not None:
            spacing = float(cls.sideband_frequency(geometry, 1.0))
            for k in orders:
                for sign in (-1, 1):
                    name = cls.sideband_label(k, sign)
                    hz = k * f0 + sign * spacing
                    specs.append(LineSpec(name, family, hz, _SIDEBAND_WEIGHT, k))
    specs.append(LineSpec("FTF", "cage", ftf, 0.0, 1))
    specs += [LineSpec(name, "shaft", k * fr, 1.0, k) for k, name in enumerate(SHAFT_LINES, 1)]
    return specs


@jax.jit
def _band_spectrum(y, fs, f_lo, f_hi):
    return sg.squared_envelope_spectrum(y, fs, (f_lo, f_hi), window="hann")


@jax.jit
def _read_lines(freqs, spectrum, nominal_hz, search_hz):
    """Interpolated frequency and prominence (dB) of the line nearest each of `nominal_hz`."""

    def one(f):
        hz, _ = sg.line_amplitude(freqs, spectrum, f, search_hz, window="hann", max_bins=_MAX_BINS)
        prom = sg.prominence_db(freqs, spectrum, f, search_hz, window="hann", max_bins=_MAX_BINS)
        return hz, prom

    return jax.vmap(one)(nominal_hz)


class Reading(NamedTuple):
    """What one view and band showed."""

    method: str
    band_hz: tuple[float, float]
    evidence: dict[str, float]
    family_rpm: dict[str, float]
    lines: dict[str, list[Line]]  # family (and "shaft") -> lines at its best speed
    shaft_rpm: float | None  # speed of the shaft lines, where visible


def _family_evidence(strength: np.ndarray) -> np.ndarray:
    """Mean over harmonic orders (last axis) of their strengths (dB), the strongest counted
    no higher than the second strongest."""
    if strength.shape[-1] < 2:
        return strength[..., 0]
    s = np.sort(strength, axis=-1)
    s[..., -1] = s[..., -2]
    return s.mean(axis=-1)


def _best_index(values: np.ndarray) -> int:
    """Index of the maximum; of tied maxima (neighbouring speeds reading the same bins), the
    middle one."""
    ties = np.flatnonzero(values >= values.max() - 1e-9)
    return int(ties[len(ties) // 2])


def _fit_rpm(hz, prominence_db, hz_per_rpm, fallback: float) -> float:
    """Speed (rev/min) whose lines best fit the interpolated frequencies `hz`: least squares
    through the origin of `hz = rpm * hz_per_rpm`, weighted by prominence over `_FIT_MIN_DB`;
    `fallback` where no line is that prominent."""
    w = np.clip(np.asarray(prominence_db) - _FIT_MIN_DB, 0.0, None)
    c = np.asarray(hz_per_rpm)
    if not np.any(w > 0):
        return float(fallback)
    return float(np.sum(w * c * np.asarray(hz)) / np.sum(w * c * c))


def _grid(rpm: float, tolerance: float, top_hz_per_rpm: float, df: float) -> np.ndarray:
    """Speeds searched: the highest line moves at most half a bin a step (the count rounded up
    to a power of two plus one, so that few sizes compile)."""
    if tolerance == 0:
        return np.array([rpm])
    steps = 2.0 * tolerance * rpm * top_hz_per_rpm / (0.5 * df)
    n = 2 ** max(4, math.ceil(math.log2(max(steps, 1.0)))) + 1
    return rpm * np.linspace(1.0 - tolerance, 1.0 + tolerance, n)


def read_band(y, fs, rpm, band, tolerance, n_harmonics, method, specs) -> Reading:
    freqs, spectrum = _band_spectrum(y, fs, band[0], band[1])
    df = fs / y.shape[-1]
    hz_per_rpm = np.array([s.hz_per_rpm for s in specs])
    family = np.array([s.family for s in specs])
    weight = np.array([s.weight for s in specs])
    order = np.array([s.order for s in specs])
    grid = _grid(rpm, tolerance, float(hz_per_rpm.max()), df)
    nominal = grid[:, None] * hz_per_rpm[None, :]
    hz, prom = _read_lines(freqs, spectrum, jnp.asarray(nominal.ravel()), _SEARCH_BINS * df)
    hz = np.asarray(hz).reshape(nominal.shape)
    prom = np.asarray(prom).reshape(nominal.shape)
    score = np.clip(prom, 0.0, None)

    # Shaft lines: where visible, fault lines on a shaft harmonic are ambiguous (count 0 dB).
    shaft = np.flatnonzero(family == "shaft")
    j_shaft = _best_index(score[:, shaft].mean(axis=1))
    shaft_rpm = None
    if score[j_shaft, shaft].mean() >= SHAFT_VISIBLE_DB:
        shaft_rpm = _fit_rpm(hz[j_shaft, shaft], prom[j_shaft, shaft], hz_per_rpm[shaft], rpm)
        fr = shaft_rpm / 60.0
        k = np.maximum(np.round(hz / fr), 1.0)
        ambiguous = np.abs(hz - k * fr) <= _MASK_BINS * df + _MASK_FRACTION * k * fr
        score = np.where(ambiguous & np.isin(family, FAMILIES)[None, :], 0.0, score)

    evidence, family_rpm, lines = {}, {}, {}
    for name in FAMILIES:
        strength = np.stack(
            [
                score[:, sel] @ weight[sel] / weight[sel].sum()
                for k in range(1, n_harmonics + 1)
                for sel in [(family == name) & (order == k)]
            ],
            axis=1,
        )
        e = _family_evidence(strength)
        j = _best_index(e)
        cols = np.flatnonzero(family == name)
        evidence[name] = float(e[j])
        family_rpm[name] = _fit_rpm(hz[j, cols], prom[j, cols], hz_per_rpm[cols], grid[j])
        if name == "ball":
            cols = np.append(cols, np.flatnonzero(family == "cage"))
        lines[name] = [Line(specs[c].name, float(hz[j, c]), float(prom[j, c])) for c in cols]
    lines["shaft"] = [
        Line(specs[c].name, float(hz[j_shaft, c]), float(prom[j_shaft, c])) for c in shaft
    ]
    return Reading(method, band, evidence, family_rpm, lines, shaft_rpm)
