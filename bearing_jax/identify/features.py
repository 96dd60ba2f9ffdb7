"""Differentiable features of a vibration signal for fitting defect size.

All features are powers (signal units squared), so an unknown linear transfer path from the
bearing to the sensor multiplies every one of them by the same factor, which the loss fits
in closed form (see `loss`). They are:

- `bands`: mean power spectral density (u^2/Hz) in log-spaced bands from `band_lo_hz` to
  0.45 fs. The impact spectrum's shape carries the time a ball spends in the defect
  (entry to exit), hence the width.
- `raw_lines`: power (u^2) of the raw spectrum's lines at k times the fault frequency, for
  every harmonic up to `n_raw_lines` (by default all below 0.45 fs, at most 96). A
  recording's periodic part concentrates in these lines, so they stand far above white
  sensor noise even at a few dB of SNR, and their shape over k is the impact spectrum (the
  width). The first one or two, where the healthy bearing's varying compliance and the
  quasi-static load redistribution dominate, are the only features whose *shape* depends on
  d_r (a 10 % change of d_r moves the BPFO line by ~0.3 decades against the others; the other
  harmonics move by ~0.01): they carry the depth, but they are weak (~1e-9 of the signal
  power), so sensor noise buries them long before it reaches the other features. Each line
  is read within two bins of k f0, at the recording's own f0 (`line_frequency_scale`), and
  an inner-race harmonic that the window blends with a line of the healthy bearing is left
  out (`blended_harmonics`).
- `envelope_lines`: heights above the local median (u^2) of the squared envelope spectrum's
  lines at k times the fault frequency (and, for inner-race faults, the +-fr sidebands of
  the first harmonics): the paper's diagnostic lines.
- `envelope_kurtosis` (reported, not fitted: noise lowers it) and, where the sample rate
  resolves it (at least 8 samples per entry-exit interval), `impact_interval_s` from the
  envelope's autocorrelation (Figs. 13-14), also reported only.

A recording is longer than the window the fit simulates, and these features are not
length-invariant (the frequency resolution sets how line leakage and the local-median floor
fall, and an inner-race window holds a fractional number of shaft turns), so
`recording_features` computes them Welch-style on windows of the simulated length (50 %
overlap) and averages: the recording and the model are then read through the same window.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from .. import signal as sig
from ..defects import InnerRaceDefect, NoDefect, OuterRaceDefect, defect_type
from ..geometry import BearingGeometry

FITTED_DEFECTS = (OuterRaceDefect, InnerRaceDefect)
"""The defect types `identify` fits: the race defects."""
FITTED_FAULTS = tuple(kind.fault for kind in FITTED_DEFECTS)
"""Their fault names: "outer", "inner"."""
# Entry-exit intervals of CWRU-size pits are 0.1-0.35 ms at ~1750 rpm (the pit's width over
# the contact point's rolling speed, `interval.rolling_speed`): below 24 kHz they span fewer
# than ~3 samples and the read-out is meaningless.
MIN_INTERVAL_FS = 24_000.0
MAX_INTERVAL_S = 1.5e-3
MAX_RAW_LINES = 96
# BPFO harmonics a healthy bearing's varying compliance puts into the raw spectrum strongly
# enough to blend with an inner-race line (measured, the 6205 model at 1760 rpm: n <= 12
# within a factor 10 of the strongest, n = 16-50 at 5e-3 to 6e-5 of it).
COMPLIANCE_HARMONICS = 12
# Relative error of one window's read of a raw line below which `recording_features` keeps
# the line's average over the windows instead of reading it from the whole recording.
# Per window, not of the mean: the mean's error shrinks with the recording's length, and
# judged by it a longer recording would hand ever weaker lines to the per-window read, whose
# floor-corrected height is biased for a weak line (16 s inner-race recordings at 48 kHz then
# fit d_r 16-29 % low under noise). 0.3 is a 10 % error of the mean of a 4 s recording's
# eight independent 0.5 s windows (0.1 sqrt(8)).
CLEAR_LINE_ERROR = 0.3
# How far (in noise deviations) a comb of raw lines must stand out for `line_frequency_scale`
# to move the fault frequency.
COMB_SIGNIFICANCE = 6.0


class FeatureSpec(eqx.Module):
    """Which features to compute (all static).

    Attributes:
        fault: "outer" or "inner".
        n_bands: number of log-spaced PSD bands.
        band_lo_hz: lower edge of the first band (Hz); above the strong raw lines.
        n_raw_lines: raw-spectrum harmonics of the fault frequency (`for_recording` picks
            all below 0.45 fs).
        line_search: relative range of fault frequencies (1 +- line_search times the nominal)
            within which `recording_features` locates a recording's raw lines (room for a
            speed error; see `line_frequency_scale`). Each line is then read within two bins.
        n_envelope_lines: squared-envelope harmonics of the fault frequency.
        n_sideband_harmonics: inner race only: harmonics whose +-fr sidebands are read.
        blended_raw_lines: raw harmonics (1-based) read but left out of the features:
            `for_recording` names those the feature window blends with another line
            (`blended_harmonics`).
    """

    fault: str = eqx.field(static=True, default="outer")
    n_bands: int = eqx.field(static=True, default=16)
    band_lo_hz: float = eqx.field(static=True, default=400.0)
    n_raw_lines: int = eqx.field(static=True, default=3)
    line_search: float = eqx.field(static=True, default=0.002)
    n_envelope_lines: int = eqx.field(static=True, default=5)
    n_sideband_harmonics: int = eqx.field(static=True, default=2)
    blended_raw_lines: tuple[int, ...] = eqx.field(static=True, default=())

    def __check_init__(self):
        if self.fault not in FITTED_FAULTS:
            raise ValueError(f"fault must be one of {FITTED_FAULTS}, got {self.fault!r}")
        if not set(self.blended_raw_lines) < set(range(1, self.n_raw_lines + 1)):
            raise ValueError(
                f"blended_raw_lines {self.blended_raw_lines} must leave some of harmonics "
                f"1..{self.n_raw_lines}"
            )

    @classmethod
    def for_recording(
        cls,
        fault: str,
        fs: float,
        rpm: float,
        geometry: BearingGeometry,
        window_s: float | None = None,
        **kwargs,
    ) -> FeatureSpec:
        """The default spec for a recording: the raw harmonics below 0.45 fs (at most 96),
        their count rounded down to a multiple of 8 so that nearby speeds share a shape (and
        the compiled fit); with the feature window's length `window_s`, less the harmonics
        it blends (`blended_harmonics`)."""
        f0 = float(defect_type(fault).fault_frequency(geometry, rpm))
        n_below = math.floor(0.45 * fs / f0)
        n_raw = int(min(MAX_RAW_LINES, max(3, n_below - n_below % 8 if n_below >= 8 else n_below)))
        if window_s is not None and "blended_raw_lines" not in kwargs:
            kwargs["blended_raw_lines"] = blended_harmonics(geometry, rpm, fault, n_raw, window_s)
        return cls(fault=fault, n_raw_lines=n_raw, **kwargs)

    def band_edges(self, fs: float) -> np.ndarray:
        """Band edges (Hz) at sample rate fs (a Python float: they set shapes)."""
        hi = 0.45 * fs
        if hi <= self.band_lo_hz * 1.5:
            raise ValueError(f"fs = {fs:g} Hz is too low for bands from {self.band_lo_hz:g} Hz")
        return np.geomspace(self.band_lo_hz, hi, self.n_bands + 1)


class Features(eqx.Module):
    """Features of one signal (see the module docstring); units u^2/Hz and u^2.

    Each fitted group has a `*_sigma`: its standard error from the signal's own noise
    (a band mean over M periodogram bins has relative error ~ sqrt(2 / M); a line height's
    error is the local floor it stands on), so the loss can weight each entry by how well
    the recording measures it.
    """

    bands: Array
    raw_lines: Array
    envelope_lines: Array
    bands_sigma: Array
    raw_lines_sigma: Array
    envelope_lines_sigma: Array
    envelope_kurtosis: Array
    impact_interval_s: Array

    def fitted(self) -> tuple[Array, Array, Array]:
        """The groups the loss compares: bands, raw lines, envelope lines."""
        return self.bands, self.raw_lines, self.envelope_lines

    def sigmas(self) -> tuple[Array, Array, Array]:
        return self.bands_sigma, self.raw_lines_sigma, self.envelope_lines_sigma


def blended_harmonics(
    geometry: BearingGeometry, rpm: float, fault: str, n: int, window_s: float
) -> tuple[int, ...]:
    """Harmonics k = 1..n of an inner-race fault frequency that a Hann window of `window_s`
    seconds blends with one of the first `COMPLIANCE_HARMONICS` harmonics of BPFO (closer
    than its main lobe's half-width 2 / window_s); none for an outer-race fault.

    A healthy bearing's varying compliance vibrates at BPFO and its harmonics. With the 6205,
    2 BPFI (10.830 fr) lies 0.076 fr from 3 BPFO (2.2 Hz at 1750 rpm), inside the main lobe
    of a 0.5 s window, which then reads the two lines' sum at their relative phase: a phase
    the single simulated window and the recording's windows do not share. Measured at the
    truth, noise-free: a 48 kHz recording's windows read that line 15 % above the model's;
    at 12 kHz the whole recording, which resolves the two, read it 35-47 % below the
    windows; the other harmonics agree within 1 %. (Such a line pulled 4 s, 12 kHz fits of
    small defects 9-14 % high in d_r.)
    """
    kind = defect_type(fault)
    if kind.family == NoDefect.family:  # the fault's own lines are the compliance's
        return ()
    bpfi = float(kind.fault_frequency(geometry, rpm))
    bpfo = float(NoDefect.fault_frequency(geometry, rpm))
    k = np.arange(1, n + 1)
    partners = np.arange(1, COMPLIANCE_HARMONICS + 1) * bpfo
    gap = np.min(np.abs(k[:, None] * bpfi - partners[None, :]), axis=1)
    return tuple(int(i) for i in k[gap < 2.0 / window_s])


def sideband_resolving_turns(geometry: BearingGeometry) -> int:
    """Whole shaft turns a Hann window must span to resolve each harmonic k BPFI of an
    inner-race fault from the shaft-rate sideband (k + 1) BPFI - m fr of the next one, m the
    integer nearest BPFI / fr: their gap |BPFI - m fr| must exceed the main lobe's
    half-width 2 / window.

    The impacts are modulated once per shaft turn, so every harmonic carries +-fr sidebands,
    and where BPFI lies near a multiple of fr the lines of neighbouring harmonics blend; the
    window then reads their sum at a relative phase that the recording's windows and the
    single simulated one do not share. The 6203 (BPFI = 4.947 fr: a gap of 0.053 fr) needs
    38 turns; measured at the truth of a noise-free 4 s inner-race recording at 12 kHz, the
    loss was 6.4 (1797 rpm) and 8.5 (1730 rpm) with the 15 turns closest to 0.5 s, 0.017
    and 0.018 with 38. The 6205 (5.415 fr) and the paper's bearing (5.423 fr) need 5.
    """
    ratio = float(InnerRaceDefect.fault_frequency(geometry, 60.0))  # BPFI / fr: at 1 rev/s
    gap = abs(ratio - round(ratio))
    return math.ceil(2.0 / max(gap, 1e-3))


def _psd(x: Array, fs: float) -> tuple[np.ndarray, Array]:
    n = x.shape[-1]
    w = np.hanning(n)
    spec = jnp.abs(jnp.fft.rfft((x - jnp.mean(x)) * jnp.asarray(w, x.dtype))) ** 2
    # One-sided PSD in u^2/Hz: white noise of variance s^2 reads 2 s^2 / fs.
    return np.fft.rfftfreq(n, 1.0 / fs), 2.0 * spec / (float(np.sum(w**2)) * fs)


def band_powers(x: Array, fs: float, edges: np.ndarray) -> tuple[Array, Array]:
    """Mean PSD (u^2/Hz) of x in each band [edges[i], edges[i+1]), and its standard error."""
    freqs, psd = _psd(x, fs)
    # Each bin's band (bins outside every band go to one extra segment, dropped): one
    # segment sum, which XLA compiles in a fraction of the time a reduction per band takes.
    n_bands = len(edges) - 1
    band = np.searchsorted(edges, freqs, side="right") - 1
    band = np.where((band >= 0) & (band < n_bands), band, n_bands)
    counts = np.bincount(band, minlength=n_bands + 1)[:n_bands]
    if np.any(counts == 0):
        lo, hi = edges[int(np.argmin(counts))], edges[int(np.argmin(counts)) + 1]
        raise ValueError(f"signal too short for a band {lo:.0f}-{hi:.0f} Hz")
    sums = jax.ops.segment_sum(psd, jnp.asarray(band), num_segments=n_bands + 1)
    bands = sums[:n_bands] / jnp.asarray(counts, psd.dtype)
    # Hann-windowed bins overlap: about M / 1.5 independent chi-square(2) values.
    rel = 1.0 / np.sqrt(np.maximum(counts / 1.5, 1.0))
    return bands, bands * jnp.asarray(rel, bands.dtype)


def _impact_interval(envelope: Array, fs: float, max_interval_s: float) -> Array:
    """Lag (s) of the first local maximum of the envelope's autocorrelation after zero lag,
    below `max_interval_s`: the entry-to-exit interval of Fig. 13 when it is resolved."""
    e = envelope - jnp.mean(envelope)
    n = e.shape[-1]
    spec = jnp.abs(jnp.fft.rfft(e, 2 * n)) ** 2
    ac = jnp.fft.irfft(spec)[: max(4, int(max_interval_s * fs))]
    ac = ac / jnp.maximum(ac[0], 1e-300)
    lags = jnp.arange(ac.shape[0])
    is_peak = (ac[1:-1] > ac[:-2]) & (ac[1:-1] >= ac[2:]) & (lags[1:-1] >= 2)
    first = jnp.argmax(is_peak) + 1
    return jnp.where(jnp.any(is_peak), jax.lax.stop_gradient(first) / fs, jnp.nan)


def features(
    x: ArrayLike,
    fs: float,
    rpm: ArrayLike,
    geometry: BearingGeometry,
    spec: FeatureSpec,
) -> Features:
    """Features of signal `x` (any units u) sampled at `fs` (Hz, static) at `rpm`."""
    x = jnp.asarray(x)
    x = x - jnp.mean(x)
    n = x.shape[-1]
    kind = defect_type(spec.fault)
    f0 = kind.fault_frequency(geometry, rpm)
    side_hz = kind.sideband_frequency(geometry, rpm)  # fr for the inner race, else None

    bands, bands_sigma = band_powers(x, fs, spec.band_edges(fs))

    # Raw spectrum lines: Hann-windowed amplitude spectrum, power = amplitude^2 / 2.
    w = jnp.asarray(np.hanning(n), x.dtype)
    raw = jnp.abs(jnp.fft.rfft(x * w)) * (2.0 / jnp.sum(w))
    raw_freqs = jnp.asarray(np.fft.rfftfreq(n, 1.0 / fs))
    # Within two bins of k f0: the fault frequency is the recording's own (`recording_features`
    # locates it), and a wider search would read a line buried in noise as the largest of its
    # noise bins.
    raw_lines = sig.harmonics(raw_freqs, raw, f0, n=spec.n_raw_lines, window="hann")

    raw_h, raw_floor = _height(raw_lines)
    if spec.blended_raw_lines:
        keep = np.setdiff1d(np.arange(spec.n_raw_lines), np.asarray(spec.blended_raw_lines) - 1)
        raw_h, raw_floor = raw_h[keep], raw_floor[keep]

    ses_freqs, ses = sig.squared_envelope_spectrum(x, fs, window="hann")
    env = [_height(sig.harmonics(ses_freqs, ses, f0, n=spec.n_envelope_lines, window="hann"))]
    if side_hz is not None:
        for k in range(1, spec.n_sideband_harmonics + 1):
            side = sig.sidebands(ses_freqs, ses, k * f0, side_hz, orders=(1,), window="hann")
            env.append(_height(side))

    envelope = sig.envelope(x)
    if fs >= MIN_INTERVAL_FS:
        interval = _impact_interval(envelope, fs, MAX_INTERVAL_S)
    else:
        interval = jnp.asarray(jnp.nan, x.dtype)
    return Features(
        bands=bands,
        raw_lines=0.5 * raw_h**2,
        envelope_lines=jnp.concatenate([h for h, _ in env]),
        bands_sigma=bands_sigma,
        # Power 0.5 h^2 of a height h known to +-floor: +-(h floor + 0.5 floor^2).
        raw_lines_sigma=jnp.abs(raw_h) * raw_floor + 0.5 * raw_floor**2,
        envelope_lines_sigma=jnp.concatenate([f for _, f in env]),
        envelope_kurtosis=sig.kurtosis(envelope),
        impact_interval_s=interval,
    )


def line_frequency_scale(x: ArrayLike, fs: float, f0_hz: ArrayLike, spec: FeatureSpec) -> Array:
    """The factor s in 1 +- `spec.line_search` that puts the raw lines of recording `x` at
    k s f0_hz, k = 1..`spec.n_raw_lines`: 1 where no comb of lines stands out of the noise.

    A speed known to 0.1 % leaves the 96th harmonic of a 48 kHz inner-race recording 15 Hz
    (60 bins of 4 s) from its nominal frequency, and searching each line that far reads a
    line buried in noise as the largest of its noise bins (measured, 4 s inner-race
    recordings at 48 kHz, 3-20 dB: d_r fitted 6-27 % low on average over noise draws). So the
    lines are located together, as the comb that maximises the sum over k of the log power
    at k s f0 (logs, so that every harmonic counts alike and the highest, which fix s most
    finely, are not outweighed by the strongest), on a grid that moves the highest harmonic
    by half a bin per step. The choice of s is not differentiated.
    """
    x = jnp.asarray(x)
    x = x - jnp.mean(x)
    n = x.shape[-1]
    power = jnp.abs(jnp.fft.rfft(x * jnp.asarray(np.hanning(n), x.dtype))) ** 2
    df = fs / n
    n_grid = 2 * math.ceil(spec.line_search * 0.45 * fs / (0.5 * df)) + 1
    scales = 1.0 + spec.line_search * jnp.linspace(-1.0, 1.0, n_grid, dtype=x.dtype)
    k = jnp.arange(1, spec.n_raw_lines + 1, dtype=x.dtype)
    hz = jax.lax.stop_gradient(scales[:, None] * k[None, :] * jnp.asarray(f0_hz, x.dtype))
    bins = jnp.clip(jnp.round(hz / df).astype(jnp.int32), 1, power.shape[-1] - 1)
    log_power = jnp.log(power + 1e-30 * jnp.mean(power) + jnp.finfo(x.dtype).tiny)
    score = jnp.sum(log_power[bins], axis=1)
    # On noise alone each log power scatters by pi / sqrt(6) (log of an exponential): a comb
    # counts only if it stands COMB_SIGNIFICANCE such deviations of its sum above the median.
    spread = math.pi / math.sqrt(6.0) * math.sqrt(spec.n_raw_lines)
    found = jnp.max(score) - jnp.median(score) > COMB_SIGNIFICANCE * spread
    return jax.lax.stop_gradient(jnp.where(found, scales[jnp.argmax(score)], 1.0))


def segment_starts(n_samples: int, segment: int) -> np.ndarray:
    """Start indices of 50 %-overlapping windows of `segment` samples covering `n_samples`
    (the last window ends at the recording's end)."""
    if not 0 < segment <= n_samples:
        raise ValueError(f"segment of {segment} samples does not fit {n_samples} samples")
    hop = max(segment // 2, 1)
    starts = np.arange(0, n_samples - segment + 1, hop)
    if starts[-1] != n_samples - segment:
        starts = np.append(starts, n_samples - segment)
    return starts


def segments(x: Array, segment: int) -> Array:
    """The 50 %-overlapping windows of `segment` samples of x (`segment_starts`), stacked."""
    starts = segment_starts(x.shape[-1], segment)
    return x[jnp.asarray(starts)[:, None] + jnp.arange(segment)[None, :]]


def recording_features(
    x: ArrayLike,
    fs: float,
    rpm: ArrayLike,
    geometry: BearingGeometry,
    spec: FeatureSpec,
    segment: int,
    coherent_raw_lines: bool = True,
) -> Features:
    """Features of a recording averaged over 50 %-overlapping windows of `segment` samples.

    Each fitted feature is the mean over the windows; its standard error is the larger of the
    windows' own error (from the noise floor) and their scatter, divided by the square root of
    the number of independent (non-overlapping) windows: so a recording that varies from
    window to window (slip, speed drift) weights its features by how repeatable they are.

    With `coherent_raw_lines` (the default), a raw-spectrum line that one window does not
    measure to within `CLEAR_LINE_ERROR` (relative error) is instead read from the whole
    recording: a steady line's amplitude does not depend on the window's length
    (measured: the BPFO line of a 4 s recording and of a 0.2 s simulation agree to 0.2 %),
    while the noise per bin falls with it, so the weak low harmonics that carry d_r stand
    sqrt(n / segment) times higher above sensor noise than in the averaged windows. Lines the
    windows measure clearly keep the windows' average (read within two bins, the two reads of
    a noise-free recording agree to 1 %). A recording whose speed wanders smears the lines:
    pass False to average them all.

    Every feature is read at the recording's own fault frequency: `line_frequency_scale`
    times the nominal one at `rpm`.
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    # The recording's own fault frequency (all kinematic lines scale with the speed).
    f0 = defect_type(spec.fault).fault_frequency(geometry, rpm)
    rpm = rpm * line_frequency_scale(x, fs, f0, spec)
    windows = segments(x, segment)
    per_window = jax.vmap(lambda w: features(w, fs, rpm, geometry, spec))(windows)
    independent = max(n / segment, 1.0)

    def mean_and_error(values, sigma):
        scatter = jnp.var(values, axis=0) if values.shape[0] > 1 else jnp.zeros_like(values[0])
        own = jnp.mean(sigma**2, axis=0)
        return jnp.mean(values, axis=0), jnp.sqrt(jnp.maximum(own, scatter) / independent)

    bands, bands_sigma = mean_and_error(per_window.bands, per_window.bands_sigma)
    raw, raw_sigma = mean_and_error(per_window.raw_lines, per_window.raw_lines_sigma)
    if coherent_raw_lines:
        whole = features(x, fs, rpm, geometry, spec)
        # One window's error (see CLEAR_LINE_ERROR): the same lines at any length.
        clear = raw > raw_sigma * math.sqrt(independent) / CLEAR_LINE_ERROR
        raw = jnp.where(clear, raw, whole.raw_lines)
        raw_sigma = jnp.where(clear, raw_sigma, whole.raw_lines_sigma)
    env, env_sigma = mean_and_error(per_window.envelope_lines, per_window.envelope_lines_sigma)
    intervals = per_window.impact_interval_s
    resolved = jnp.isfinite(intervals)
    interval = jnp.where(
        jnp.any(resolved),
        jnp.sum(jnp.where(resolved, intervals, 0.0)) / jnp.maximum(jnp.sum(resolved), 1),
        jnp.nan,
    )
    kurtosis = jnp.mean(per_window.envelope_kurtosis)
    fitted = dict(bands=bands, raw_lines=raw, envelope_lines=env)
    sigmas = dict(
        bands_sigma=bands_sigma, raw_lines_sigma=raw_sigma, envelope_lines_sigma=env_sigma
    )
    return Features(**fitted, **sigmas, envelope_kurtosis=kurtosis, impact_interval_s=interval)


# For noise of Rayleigh-distributed bin amplitudes, E|noise|^2 = 2 / (2 ln 2) median^2.
_NOISE_POWER_PER_MEDIAN2 = 1.0 / math.log(2.0)


def _height(lines: sig.Lines) -> tuple[Array, Array]:
    """Line amplitude with the noise floor's power taken out, and that floor.

    A bin holding a line L and noise N reads |L + N|, whose mean square is L^2 + E|N|^2;
    the local median of the spectrum estimates the noise, so sqrt(A^2 - E|N|^2) is an
    (approximately) unbiased line amplitude, where plain A - median is biased low.
    """
    floor = lines.amplitude * 10.0 ** (-lines.prominence_db / 20.0)
    power = lines.amplitude**2 - _NOISE_POWER_PER_MEDIAN2 * floor**2
    positive = power > 0
    height = jnp.where(positive, jnp.sqrt(jnp.where(positive, power, 1.0)), 0.0)
    return height, floor


def coherent_fraction(x: ArrayLike, fs: float, f0_hz: float, segment: int, n: int) -> Array:
    """The share of each harmonic's power that stands in its line: for k = 1..n (static), the
    power of the Hann-windowed spectrum's three bins nearest k f0_hz over its power in
    [(k - 1/2) f0_hz, (k + 1/2) f0_hz), both averaged over 50 %-overlapping windows of
    `segment` samples (`segment_starts`).

    A periodic signal holds all its power in its lines: 1 at every harmonic (a Hann window
    puts an on-bin line into three bins). Power that is not phase-locked to the fault
    frequency lowers it: a background (shaft, motor, structure) and sensor noise by their share
    of the harmonic's interval, and timing jitter of the impacts, of rms sigma_t each, to
    exp(-(2 pi k f0 sigma_t)^2) (the coherent part of a jittered impulse train; the rest is
    spread over the spectrum). A linear path scales a line and its interval alike, so the
    fraction is free of the path and the gain: the same number in the recording and in the
    model that reproduces it. Not differentiated, not fitted: a read-out of how far the
    recording is from the model's periodic impacts (docs/identification.md, "Loss").
    """
    df = fs / segment
    k = np.arange(1, n + 1)
    if (n + 0.5) * f0_hz >= fs / 2.0 or f0_hz < 4.0 * df:
        raise ValueError(
            f"{n} harmonics of {f0_hz:g} Hz need a window of more than 4 bins per harmonic and"
            f" the last one below {fs / 2.0:g} Hz"
        )
    x = jnp.asarray(x)
    x = x - jnp.mean(x)
    windows = segments(x, segment)
    w = jnp.asarray(np.hanning(segment), x.dtype)
    power = jnp.mean(jnp.abs(jnp.fft.rfft(windows * w, axis=-1)) ** 2, axis=0)
    centre = np.rint(k * f0_hz / df).astype(int)
    lo = np.rint((k - 0.5) * f0_hz / df).astype(int)
    hi = np.rint((k + 0.5) * f0_hz / df).astype(int)
    cumulative = jnp.concatenate([jnp.zeros(1, power.dtype), jnp.cumsum(power)])
    line = cumulative[centre + 2] - cumulative[centre - 1]
    interval = cumulative[hi] - cumulative[lo]
    return line / jnp.maximum(interval, jnp.finfo(power.dtype).tiny)


def line_frequencies(spec: FeatureSpec, geometry: BearingGeometry, rpm: ArrayLike) -> tuple:
    """The impact-train frequencies (Hz) behind the line features `features` reads at `rpm`,
    in the features' order: the raw lines' (k f0, the blended ones left out) and the envelope
    lines' (k f0, then for the inner race h f0 twice for the sidebands h f0 -+ fr of each
    harmonic h whose sidebands are read: the shaft-locked load-zone modulation, which makes
    them, does not jitter, so they keep their harmonic's coherence)."""
    f0 = defect_type(spec.fault).fault_frequency(geometry, rpm)
    k = np.setdiff1d(np.arange(1, spec.n_raw_lines + 1), np.asarray(spec.blended_raw_lines))
    sides = np.repeat(np.arange(1, spec.n_sideband_harmonics + 1), 2)
    has_sides = defect_type(spec.fault).sideband_frequency(geometry, rpm) is not None
    orders = np.concatenate([np.arange(1, spec.n_envelope_lines + 1), sides if has_sides else []])
    dtype = jnp.result_type(f0)
    return jnp.asarray(k, dtype) * f0, jnp.asarray(orders, dtype) * f0


def jittered(f: Features, jitter_s: ArrayLike, raw_hz: Array, envelope_hz: Array) -> Features:
    """Features `f` of perfectly periodic impacts as they read when each impact's time
    jitters by a Gaussian of rms `jitter_s` (s) within the window: the slip of a real
    bearing, whose cage speed wanders by about 1-2 %. `raw_hz`, `envelope_hz`: the
    impact-train frequencies behind each line (`line_frequencies`).

    A line at frequency f keeps the coherent part of the jittered impact train, its amplitude
    times the characteristic function exp(-(2 pi f jitter_s)^2 / 2); the rest spreads into the
    continuum around it, which the bands (power means) keep. So a raw line (a power) is
    scaled by exp(-(2 pi f jitter_s)^2) and an envelope line (an amplitude of the squared
    envelope) by exp(-(2 pi f jitter_s)^2 / 2); the bands are unchanged. Measured on the
    model with `Slip` of 1 % rms (an outer-race 0.5 mm x 3 um defect, 1750 rpm, 12 kHz, 2 s
    read in 0.2 s windows): one jitter of 82 us gives the windows' raw lines 1-9 to 1.5 % and
    their envelope lines 1-5 to 0.5 % of the slip-free model's times these factors
    (docs/identification.md, "The model fitted").
    """
    phase = (2.0 * jnp.pi * jitter_s) ** 2
    return eqx.tree_at(
        lambda g: (g.raw_lines, g.envelope_lines),
        f,
        (
            f.raw_lines * jnp.exp(-phase * raw_hz**2),
            f.envelope_lines * jnp.exp(-0.5 * phase * envelope_hz**2),
        ),
    )
