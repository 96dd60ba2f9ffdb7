"""The severity features of one signal, computed inside the sweep's compiled chunk."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from ..defects import defect_type
from ..geometry import BearingGeometry
from ..signal import crest_factor, envelope_spectrum, harmonics, kurtosis, rms
from ..simulate import MIN_OUTPUT_SAMPLES

FEATURES = (
    "fault_hz",
    "line_hz",
    "line_amplitude",
    "line_prominence_db",
    "rms",
    "kurtosis",
    "crest_factor",
    "finite",
)
"""Per-configuration features, as stored (the signal, when kept, comes in addition)."""

_MIN_SEARCH_BINS = 2.0  # lines are searched within at least two bins,
_SLIP_FRACTION = 0.02  # or 2 % of the highest harmonic (slip moves real lines by 1-2 %)
# The record must hold this many periods of the fault frequency: the fundamental then sits at
# bin >= 5 of the envelope spectrum, so neither its +-2-bin search nor the Hann main lobe
# (+-2 bins) of the bin found reaches the DC bin, and the kurtosis and crest factor see
# several impacts rather than one or none.
MIN_FAULT_PERIODS = 5


def features(signal: jax.Array, fs: float, fault_hz: ArrayLike, n_harmonics: int) -> dict:
    """The severity features of one signal (m/s^2) at sample rate `fs` (Hz).

    The lines at `k * fault_hz`, k = 1..n_harmonics, are read off the Hann-windowed envelope
    spectrum of the whole band with `signal.harmonics`, searching within the larger of two bins
    and 2 % of the highest harmonic (slip moves real lines by 1-2 %).
    """
    freqs, spectrum = envelope_spectrum(signal, fs, window="hann")
    df = freqs[1] - freqs[0]
    search = jnp.maximum(_MIN_SEARCH_BINS * df, _SLIP_FRACTION * n_harmonics * fault_hz)
    lines = harmonics(freqs, spectrum, fault_hz, n_harmonics, search, window="hann")
    return {
        "fault_hz": jnp.asarray(fault_hz, signal.dtype),
        "line_hz": lines.freqs_hz,
        "line_amplitude": lines.amplitude,
        "line_prominence_db": lines.prominence_db,
        "rms": rms(signal),
        "kurtosis": kurtosis(signal),
        "crest_factor": crest_factor(signal),
    }


def fault_hz(fault: str, geometry: BearingGeometry, rpm: ArrayLike) -> jax.Array:
    """The characteristic frequency (Hz) of a fault: BPFO, BPFI or 2 BSF at `rpm`."""
    return defect_type(fault).fault_frequency(geometry, rpm)


def _round_up(x: float, digits: int = 3) -> float:
    """`x` rounded up to `digits` significant digits (a minimum that passes when quoted)."""
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return math.ceil(x / scale - 1e-9) * scale


def check_record(
    fault: str, geometry: BearingGeometry, rpms, duration: float, fs: float, n_harmonics: int
) -> None:
    """ValueError where records of `duration` s at `fs` Hz are too short, or sampled too
    slowly, for the features at every speed of `rpms`."""
    rpm_lo, rpm_hi = float(min(rpms)), float(max(rpms))
    f_lo, f_hi = (float(fault_hz(fault, geometry, r)) for r in (rpm_lo, rpm_hi))
    shortest = max(MIN_FAULT_PERIODS / f_lo, MIN_OUTPUT_SAMPLES / fs)
    if duration < shortest * (1 - 1e-12):
        raise ValueError(
            f"duration = {duration:g} s is too short: the features need {MIN_FAULT_PERIODS} "
            f"periods of the slowest fault frequency ({f_lo:.4g} Hz at {rpm_lo:g} rpm) and "
            f"the anti-aliasing filter {MIN_OUTPUT_SAMPLES} samples at fs = {fs:g} Hz: give "
            f"duration >= {_round_up(shortest):g} s"
        )
    df = fs / max(1, round(duration * fs))
    top = n_harmonics * f_hi + max(_MIN_SEARCH_BINS * df, _SLIP_FRACTION * n_harmonics * f_hi)
    if top > fs / 2 - df:
        raise ValueError(
            f"fs = {fs:g} Hz is too low for {n_harmonics} harmonic(s) of the fault frequency "
            f"({f_hi:.4g} Hz at {rpm_hi:g} rpm): the search for the highest line reaches "
            f"{top:.4g} Hz, beyond the envelope spectrum's {fs / 2 - df:.4g} Hz; give fs >= "
            f"{_round_up(2 * (top + df)):g} Hz or fewer harmonics"
        )
