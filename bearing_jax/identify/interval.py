"""The entry-exit interval of a race defect, read off a recording: a model-free width.

A ball crossing a localised race defect makes two events, one as it enters and one as it
strikes the far edge; the time between them is the defect's width over the speed at which
the contact point rolls across the race (the seed paper's Figs. 13-14). Read on the raw signal
the two events are smeared by the structure's ringing, so the interval is read after cepstral
pre-whitening (`signal.cepstral_prewhiten`: unit magnitude spectrum, phase kept), which takes
out the transfer path's resonances and leaves impulsive events sharp: the autocorrelation of
the whitened signal's squared envelope then peaks at the entry-exit lag.

For a deep-groove ball bearing the contact point rolls across either race at the same surface
speed, `omega_shaft (D^2 - d^2 cos^2 a) / (4 D)` (about 1.76 m/s for the 6205 at 1797 rpm), so
the width is that speed times the interval. The lag must span a few samples to be read: at
12 kHz a 0.178 mm (0.007") pit lasts ~1.2 samples and is not resolved (`resolved` is False,
and `min_width` says how wide a defect would have to be); at 48 kHz it is.

On the CWRU records the read-out resolves the 0.007" (0.178 mm) pit at 48 kHz and the 0.021"
(0.533 mm) pits at 12 kHz, within 30 % of the nominal EDM diameter (tests/test_interval.py;
the table is in identify/README.md); the 0.007" pits at 12 kHz are unresolved.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import signal as sig
from ..geometry import BearingGeometry
from ..geometry import bearing as resolve_bearing

MIN_LAG_SAMPLES = 3
# The widest defect searched for by default (the interval prior, the CLI's report): a prior,
# not a fit. 0.8 mm covers the EDM sizes of the CWRU sets (0.007-0.028" = 0.18-0.71 mm);
# longer lags are where structural beats live. `identify`'s scan of starts for a spall reads
# up to its search box's widest width, and takes only an interval wider than this.
DEFAULT_MAX_WIDTH = 0.8e-3
# The band whitened: above the shaft and fault-frequency harmonics, below the anti-aliasing
# roll-off of a recorder. Chosen on the CWRU records here (0.4 fs loses 135 and 234, 0.5 fs
# lets the healthy 48 kHz record 97 read a spurious 3-sample interval): not independently
# validated.
BAND_LO_HZ = 500.0
BAND_HI_FRACTION = 0.45
MIN_PROMINENCE = 0.02  # of the normalised autocorrelation, above the dip before the peak

PathResponse = Callable[[np.ndarray], np.ndarray]
"""A transfer path's complex frequency response: frequencies (Hz) to response."""


class EntryExitInterval(eqx.Module):
    """A read entry-exit interval and the width it implies, SI units.

    Attributes:
        resolved: whether a peak was found between `MIN_LAG_SAMPLES` and the widest lag.
        interval_s: the lag of the peak (s), refined between samples; nan when unresolved.
        width_m: `rolling_speed * interval_s` (m); nan when unresolved.
        width_std_m: from the lag read to a sample (uniform rounding: 1 / sqrt(12) samples).
        peak: the normalised autocorrelation at the peak (0..1); nan when unresolved.
        min_width_m: the narrowest width this sample rate resolves (m).
        rolling_speed: the contact point's speed across the race (m/s).
    """

    resolved: bool
    interval_s: float
    width_m: float
    width_std_m: float
    peak: float
    min_width_m: float
    rolling_speed: float

    def as_dict(self) -> dict:
        return {
            "resolved": self.resolved,
            "interval_ms": self.interval_s * 1e3,
            "width_mm": self.width_m * 1e3,
            "width_std_mm": self.width_std_m * 1e3,
            "min_width_mm": self.min_width_m * 1e3,
        }


def rolling_speed(geometry: BearingGeometry, rpm: float) -> float:
    """Speed (m/s) of the ball's contact point across either race (pure rolling)."""
    d, big_d = float(geometry.ball_diameter), float(geometry.pitch_diameter)
    cos_a = math.cos(float(geometry.contact_angle))
    omega = 2.0 * math.pi * rpm / 60.0
    return omega * (big_d**2 - (d * cos_a) ** 2) / (4.0 * big_d)


def _unit(z: jax.Array) -> jax.Array:
    """z over its magnitude: its phase alone (1 where z is 0)."""
    mag = jnp.abs(z)
    return jnp.where(mag > 0, z / jnp.where(mag > 0, mag, 1.0), 1.0)


@jax.jit
def _whitened_envelope_autocorrelation(
    windows: jax.Array, keep: jax.Array, path_response: jax.Array
) -> jax.Array:
    # Pre-whiten (unit magnitude, phase kept) within the kept band only: whitening the
    # anti-aliasing filter's roll-off near Nyquist would turn its noise into a spurious
    # short-lag ringing (measured on the healthy 48 kHz record 97). The path's phase
    # (`path_response` at the window's frequencies; ones for none) is divided out too.
    n = windows.shape[-1]
    spec = jnp.fft.rfft(windows, axis=-1)
    white = jnp.where(keep & (spec != 0), _unit(spec) * jnp.conj(_unit(path_response)), 0.0)
    e = jnp.abs(sig.analytic_signal(jnp.fft.irfft(white, n=n, axis=-1))) ** 2
    e = e - jnp.mean(e, axis=-1, keepdims=True)
    ac = jnp.fft.irfft(jnp.abs(jnp.fft.rfft(e, 2 * n, axis=-1)) ** 2, axis=-1)
    return jnp.mean(ac / ac[..., :1], axis=0)


def _whitened_autocorrelation(
    x: np.ndarray, fs: float, window_s: float, path_response: PathResponse | None = None
) -> np.ndarray:
    """The whitened squared-envelope autocorrelation of recording `x`, averaged over
    50 %-overlapping windows of `window_s` seconds (lag 0 first, normalised to 1 there), with
    the phase of `path_response` (where given) taken out with the magnitude."""
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError("the recording must be one finite channel (1-D)")
    n = min(int(round(window_s * fs)), x.size)
    starts = range(0, x.size - n + 1, max(n // 2, 1))
    windows = jnp.asarray(np.stack([x[s : s + n] for s in starts]))
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    keep = jnp.asarray((freqs >= BAND_LO_HZ) & (freqs <= BAND_HI_FRACTION * fs))
    h = np.ones(freqs.size) if path_response is None else path_response(freqs)
    h = jnp.asarray(np.asarray(h, dtype=complex))
    return np.asarray(_whitened_envelope_autocorrelation(windows, keep, h))


def _peaks(ac: np.ndarray, max_lag: int) -> list[int]:
    """The lags of `ac`'s local maxima between `MIN_LAG_SAMPLES` and `max_lag` that stand
    `MIN_PROMINENCE` above the lowest value before them, highest first."""
    found = []
    for i in range(MIN_LAG_SAMPLES, min(max_lag, ac.size - 1)):
        if ac[i] > ac[i - 1] and ac[i] >= ac[i + 1]:
            if ac[i] - float(np.min(ac[1 : i + 1])) >= MIN_PROMINENCE:
                found.append(i)
    return sorted(found, key=lambda i: -ac[i])


def _refined(ac: np.ndarray, best: int) -> tuple[float, float]:
    """The lag (samples) of the peak at `best`, refined by a parabola through its three
    samples, and the peak's height."""
    a, b, c = ac[best - 1], ac[best], ac[best + 1]
    curvature = a - 2.0 * b + c
    shift = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
    return best + float(np.clip(shift, -0.5, 0.5)), float(b)


def _read(
    signal,
    fs,
    rpm,
    bearing="6205",
    max_width=DEFAULT_MAX_WIDTH,
    window_s=0.2,
    path_response: PathResponse | None = None,
):
    """The whitened autocorrelation of a recording, the rolling speed (m/s) and the lags of
    the autocorrelation's peaks up to a `max_width` defect's, highest first."""
    x = np.asarray(signal, dtype=np.float64)
    ac = _whitened_autocorrelation(x, fs, window_s, path_response)
    speed = rolling_speed(resolve_bearing(bearing), float(rpm))
    return ac, speed, _peaks(ac, int(math.ceil(max_width / speed * fs)) + 1)


def entry_exit_interval(
    signal,
    fs: float,
    rpm: float,
    *,
    bearing: BearingGeometry | str = "6205",
    max_width: float = DEFAULT_MAX_WIDTH,
    window_s: float = 0.2,
    path_response: PathResponse | None = None,
) -> EntryExitInterval:
    """Read the entry-exit interval of a race defect from a recording (1-D, any units).

    The whitened squared-envelope autocorrelation is averaged over 50 %-overlapping windows of
    `window_s` seconds; the interval is its highest local maximum between `MIN_LAG_SAMPLES`
    samples and the lag of a `max_width` defect that stands `MIN_PROMINENCE` above the dip
    before it, refined by a parabola through the three samples around it.

    `path_response` (a callable: frequencies in Hz to the complex response, such as
    `TransferPath.response`) is a transfer path known or estimated between the defect and the
    sensor: its phase is taken out with the magnitude. The whitening alone flattens a
    resonance's magnitude but keeps its phase, whose ringing a lightly damped mode turns into a
    peak a few samples out (docs/identification.md).
    """
    ac, speed, peaks = _read(signal, fs, rpm, bearing, max_width, window_s, path_response)
    min_width = MIN_LAG_SAMPLES / fs * speed
    if not peaks:
        nan = math.nan
        return EntryExitInterval(False, nan, nan, nan, nan, min_width, speed)
    lag, peak = _refined(ac, peaks[0])
    return EntryExitInterval(
        resolved=True,
        interval_s=lag / fs,
        width_m=speed * lag / fs,
        width_std_m=speed / (math.sqrt(12.0) * fs),
        peak=peak,
        min_width_m=min_width,
        rolling_speed=speed,
    )


def interval_candidates(
    signal, fs: float, rpm: float, *, min_width: float = DEFAULT_MAX_WIDTH, count: int = 3, **read
) -> np.ndarray:
    """The widths (m) of the `count` highest peaks of the autocorrelation that
    `entry_exit_interval` reads (`read`: its keywords bearing, max_width, window_s) at
    widths above `min_width`, highest first (fewer where there are fewer). Over lags of
    several millimetres the entry-exit peak of a spall need not be the highest (measured: a
    2.97 mm spall at 1800 rpm peaks highest at 8.2 mm), so a search for a spall's width
    starts from several."""
    ac, speed, peaks = _read(signal, fs, rpm, **read)
    lags = [_refined(ac, i)[0] for i in peaks if i / fs * speed > min_width]
    return speed * np.asarray(lags[:count], dtype=float) / fs
