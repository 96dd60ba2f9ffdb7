"""The severity features of one signal, computed inside the sweep's compiled chunk."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from ..defects import defect_type
from ..geometry import BearingGeometry
from ..signal import crest_factor, envelope_spectrum, harmonics, kurtosis, rms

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
