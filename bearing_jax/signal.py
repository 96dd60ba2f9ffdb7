"""Envelope analysis of vibration signals: pure functions of JAX arrays.

Everything here is jit-, vmap- and grad-safe, so parameter identification can differentiate a
spectral feature (the amplitude of a fault line in the squared envelope spectrum, say) back to the
simulator's parameters:

- array shapes come from Python ints (signal lengths, window sizes, numbers of levels), never from
  traced values, so one compiled function serves every parameter value;
- `sqrt`, `log` and divisions are guarded with the double-`where` pattern, so a zero magnitude
  (a masked bin, a silent signal) gives a finite gradient instead of NaN;
- band edges and sample rates may be traced: filters have raised-cosine edges, so gains, and
  therefore gradients, vary smoothly with `f_lo` and `f_hi`.

Signals run along the last axis. Frequencies are in Hz and sample rates `fs` in Hz (samples per
second). Spectra are one-sided *amplitude* spectra, in the units of the analysed quantity (for
squared envelopes: signal units squared); dB values are `20 log10` of amplitude ratios.

The public functions are wrapped in `jax.jit` (integer sizes and window names static): run op by
op, their many small gathers and FFTs would each compile separately; inside a caller's `jit` the
wrapper costs nothing.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

Array = jax.Array

__all__ = [
    "Kurtogram",
    "Lines",
    "analytic_signal",
    "bandpass",
    "cepstral_prewhiten",
    "crest_factor",
    "envelope",
    "envelope_spectrum",
    "fast_kurtogram",
    "harmonics",
    "kurtosis",
    "lines_at",
    "line_amplitude",
    "prominence_db",
    "rms",
    "sidebands",
    "spectral_kurtosis",
    "squared_envelope_spectrum",
    "averaged_squared_envelope_spectrum",
]

# ---------------------------------------------------------------------------------------------
# Safe primitives (double-where: the untaken branch must not produce inf/NaN, or its cotangent
# poisons the gradient even though its value is discarded).
# ---------------------------------------------------------------------------------------------


def _safe_sqrt(s: Array) -> Array:
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def _safe_div(a: Array, b: Array) -> Array:
    """`a / b`, and 0 where `b == 0`."""
    nz = b != 0
    return jnp.where(nz, a / jnp.where(nz, b, 1.0), 0.0)


def _abs2(z: Array) -> Array:
    return jnp.real(z) ** 2 + jnp.imag(z) ** 2


def _cabs(z: Array) -> Array:
    # `jnp.abs` of a complex zero has gradient z/|z| = 0/0.
    return _safe_sqrt(_abs2(z))


def _safe_log(y: Array) -> Array:
    tiny = jnp.finfo(jnp.result_type(y, float)).tiny
    pos = y > tiny
    return jnp.where(pos, jnp.log(jnp.where(pos, y, 1.0)), jnp.log(tiny))


def _rfft_freqs(n: int, fs: ArrayLike) -> Array:
    """Bin frequencies of `rfft` of `n` samples at `fs` Hz (works with a traced `fs`)."""
    return jnp.arange(n // 2 + 1) * (jnp.asarray(fs) / n)


def _frames(x: Array, starts, length: int) -> Array:
    """The frames `x[..., s : s + length]` for each start `s` of `starts` (static integers),
    stacked on a new axis before the last: shape (..., len(starts), length)."""
    return x[..., np.asarray(starts)[:, None] + np.arange(length)[None, :]]


def _hann(n: int) -> Array:
    """Periodic Hann window (the `fftbins=True` variant, as `scipy.signal.get_window`)."""
    return 0.5 - 0.5 * jnp.cos(2.0 * jnp.pi * jnp.arange(n) / n)


def _window(n: int, window: str | None) -> Array | None:
    if window is None:
        return None
    if window == "hann":
        return _hann(n)
    raise ValueError(f"window must be None or 'hann', got {window!r}")


# ---------------------------------------------------------------------------------------------
# Filtering and the analytic signal
# ---------------------------------------------------------------------------------------------


def _raised_cosine_step(f: Array, f0: ArrayLike, width: ArrayLike) -> Array:
    """0 below `f0 - width/2`, 1 above `f0 + width/2`, half a cosine in between (C1-smooth)."""
    u = jnp.clip((f - f0) / width, -0.5, 0.5)
    return 0.5 * (1.0 + jnp.sin(jnp.pi * u))


@jax.jit
def bandpass(
    x: ArrayLike,
    fs: ArrayLike,
    f_lo: ArrayLike,
    f_hi: ArrayLike,
    *,
    edge_hz: ArrayLike | None = None,
) -> Array:
    """Zero-phase band-pass filter in the frequency domain (rfft, gain mask, irfft).

    **Arguments:**

    - `x`: real signal, samples along the last axis.
    - `fs`: sample rate in Hz.
    - `f_lo`, `f_hi`: band edges in Hz, where the gain is 1/2 (-6 dB). May be traced.
    - `edge_hz`: width in Hz of each raised-cosine transition; the gain is exactly 0 below
      `f_lo - edge_hz/2` and above `f_hi + edge_hz/2`, and exactly 1 between
      `f_lo + edge_hz/2` and `f_hi - edge_hz/2`. Defaults to four frequency bins, `4 fs / n`, so
      that a few bins always lie on each edge and the output is differentiable in `f_lo`, `f_hi`.

    **Returns:** the filtered real signal, same shape as `x`. The filter is circular (the FFT
    treats the record as periodic).
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    return jnp.fft.irfft(jnp.fft.rfft(x, axis=-1) * _band_gain(n, fs, f_lo, f_hi, edge_hz), n=n)


def _band_gain(n: int, fs: ArrayLike, f_lo: ArrayLike, f_hi: ArrayLike, edge_hz) -> Array:
    """`bandpass`'s gain at the `n // 2 + 1` frequencies of an `n`-sample rfft."""
    f = _rfft_freqs(n, fs)
    if edge_hz is None:
        edge_hz = 4.0 * jnp.asarray(fs) / n
    return _raised_cosine_step(f, f_lo, edge_hz) * (1.0 - _raised_cosine_step(f, f_hi, edge_hz))


@jax.jit
def analytic_signal(x: ArrayLike) -> Array:
    """Analytic signal `x + i H[x]` via the FFT, as `scipy.signal.hilbert` (along the last axis).

    Negative frequencies are zeroed, positive ones doubled, DC (and Nyquist for even lengths)
    kept, so `real(analytic_signal(x)) == x` and the imaginary part is the Hilbert transform.
    """
    x = jnp.asarray(x)
    return _analytic_from_rfft(jnp.fft.rfft(x, axis=-1), x.shape[-1])


def _analytic_from_rfft(spectrum: Array, n: int) -> Array:
    """The analytic signal of the `n`-sample real signal whose rfft is `spectrum`: its
    positive frequencies doubled (DC, and Nyquist for even `n`, kept), the negative ones zero,
    one inverse FFT. A band-pass filter's gain applied to `spectrum` first gives the band's
    analytic signal without transforming the band-passed signal back and forth."""
    pad = [(0, 0)] * (spectrum.ndim - 1) + [(0, n - spectrum.shape[-1])]
    return jnp.fft.ifft(jnp.pad(spectrum * _one_sided(n), pad), axis=-1)


def _one_sided(n: int) -> np.ndarray:
    """Weights of an `n`-sample rfft's bins that fold the negative frequencies onto the
    positive ones: 2, except 1 at DC and (even `n`) at Nyquist."""
    weights = np.full(n // 2 + 1, 2.0)
    weights[0] = 1.0
    if n % 2 == 0:
        weights[-1] = 1.0
    return weights


def _band_analytic(x: Array, fs: ArrayLike, band, edge_hz) -> Array:
    """`analytic_signal(bandpass(x, fs, *band, edge_hz=edge_hz))` (no band: of `x`), with one
    forward and one inverse transform."""
    n = x.shape[-1]
    spectrum = jnp.fft.rfft(x, axis=-1)
    if band is not None:
        spectrum = spectrum * _band_gain(n, fs, band[0], band[1], edge_hz)
    return _analytic_from_rfft(spectrum, n)


@jax.jit
def envelope(x: ArrayLike) -> Array:
    """Envelope `|analytic_signal(x)|` of a real signal, in the units of `x` (safe at zeros)."""
    return _cabs(analytic_signal(x))


# ---------------------------------------------------------------------------------------------
# Envelope spectra
# ---------------------------------------------------------------------------------------------


def _amplitude_spectrum(y: Array, fs: ArrayLike, window: str | None) -> tuple[Array, Array]:
    n = y.shape[-1]
    w = _window(n, window)
    if w is None:
        spec = jnp.fft.rfft(y, axis=-1) / n
    else:
        # Divide by the coherent gain sum(w), so a tone centred on a bin reads its amplitude.
        spec = jnp.fft.rfft(y * w, axis=-1) / jnp.sum(w)
    return _rfft_freqs(n, fs), _cabs(spec) * _one_sided(n)


@functools.partial(jax.jit, static_argnames=("window", "squared"))
def _envelope_spectrum(x, fs, band, window, edge_hz, squared: bool) -> tuple[Array, Array]:
    z = _band_analytic(jnp.asarray(x), fs, band, edge_hz)
    # The squared envelope is |z|**2 directly: no sqrt, so no gradient singularity.
    env = _abs2(z) if squared else _cabs(z)
    env = env - jnp.mean(env, axis=-1, keepdims=True)
    return _amplitude_spectrum(env, fs, window)


def squared_envelope_spectrum(
    x: ArrayLike,
    fs: ArrayLike,
    band: tuple[ArrayLike, ArrayLike] | None = None,
    *,
    window: str | None = None,
    edge_hz: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """One-sided amplitude spectrum of the squared envelope (SES), mean removed.

    **Arguments:**

    - `x`: real signal, samples along the last axis, in signal units `u`.
    - `fs`: sample rate in Hz.
    - `band`: optional `(f_lo, f_hi)` in Hz to `bandpass` first (e.g. `Kurtogram.band_hz`).
    - `window`: `None` (rectangular) or `"hann"`, applied to the squared envelope. Use `"hann"`
      (and the same `window` in `line_amplitude`) when lines may fall between bins.
    - `edge_hz`: passed to `bandpass`.

    **Returns:** `(freqs_hz, spectrum)`, with `n // 2 + 1` bins spaced `fs / n` Hz.

    Normalisation: a component `a cos(2 pi f t + phi)` of the squared envelope, with `f` on a bin,
    reads `spectrum == a` (in `u**2`); the DC bin is ~0 since the mean is removed. For the AM
    signal `(1 + m cos(2 pi f_m t)) cos(2 pi f_c t)` the squared envelope is
    `1 + m**2/2 + 2 m cos(2 pi f_m t) + (m**2/2) cos(4 pi f_m t)`, so the line at `f_m` reads `2 m`.
    """
    return _envelope_spectrum(x, fs, band, window, edge_hz, True)


@functools.partial(jax.jit, static_argnames=("n_segments",))
def averaged_squared_envelope_spectrum(
    x: ArrayLike, fs: ArrayLike, band: tuple[ArrayLike, ArrayLike] | None = None, *, n_segments: int
) -> tuple[Array, Array]:
    """Squared envelope spectrum averaged over segments (Welch's method on the squared envelope).

    The squared envelope of `x` (band-passed to `band` first, as `squared_envelope_spectrum`) is
    cut into `2 * n_segments - 1` segments of `n // n_segments` samples overlapping by half; each
    has its mean removed and a Hann window applied, and the result is the square root of their
    mean power spectrum, normalised as `squared_envelope_spectrum`'s (a component
    `a cos(2 pi f t)` on a bin reads `a`). The resolution is `n_segments` times coarser and the
    noise's scatter from bin to bin much smaller: a line broadened by random modulation (wider
    than the full record's bin) stands out more steadily, a stable line by
    `10 log10(n_segments)` dB less over the noise.

    **Returns:** `(freqs_hz, spectrum)`, with `seg // 2 + 1` bins spaced `fs / seg` Hz,
    `seg = n // n_segments`.
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    if isinstance(n_segments, bool) or int(n_segments) != n_segments or n_segments < 1:
        raise ValueError(f"n_segments must be a positive integer, got {n_segments!r}")
    seg = n // int(n_segments)
    if seg < 4:
        raise ValueError(f"{n} samples are too few for {n_segments} segments")
    env = _abs2(_band_analytic(x, fs, band, None))
    hop = seg // 2
    pieces = _frames(env, hop * np.arange(2 * int(n_segments) - 1), seg)
    pieces = pieces - jnp.mean(pieces, axis=-1, keepdims=True)
    w = _hann(seg)
    spec = jnp.fft.rfft(pieces * w, axis=-1) / jnp.sum(w)
    power = jnp.mean(_abs2(spec), axis=-2)
    fold = jnp.full(seg // 2 + 1, 2.0).at[0].set(1.0)
    if seg % 2 == 0:
        fold = fold.at[-1].set(1.0)
    return _rfft_freqs(seg, fs), _safe_sqrt(power) * fold


def envelope_spectrum(x, fs, band=None, *, window=None, edge_hz=None) -> tuple[Array, Array]:
    """One-sided amplitude spectrum of the envelope `|analytic_signal|`, mean removed.

    Same arguments and normalisation as `squared_envelope_spectrum`, but of the envelope itself
    (units of `x`): the AM signal `(1 + m cos(2 pi f_m t)) cos(2 pi f_c t)`, `m <= 1`, reads `m` at
    `f_m`.
    """
    return _envelope_spectrum(x, fs, band, window, edge_hz, False)


# ---------------------------------------------------------------------------------------------
# Scalar indicators
# ---------------------------------------------------------------------------------------------


@jax.jit
def rms(x: ArrayLike) -> Array:
    """Root mean square along the last axis (mean not removed), in the units of `x`."""
    return _safe_sqrt(jnp.mean(jnp.square(jnp.asarray(x)), axis=-1))


@jax.jit
def crest_factor(x: ArrayLike) -> Array:
    """Peak over RMS, `max |x| / rms(x)`, along the last axis (dimensionless; sine: sqrt 2)."""
    x = jnp.asarray(x)
    return _safe_div(jnp.max(jnp.abs(x), axis=-1), rms(x))


@jax.jit
def kurtosis(x: ArrayLike) -> Array:
    """Kurtosis `E[(x - mu)**4] / E[(x - mu)**2]**2` along the last axis (dimensionless).

    Non-excess (Pearson) kurtosis: a Gaussian gives 3, a sine 1.5, an impulse train much more.
    The biased (population) moments are used; a constant signal gives 0.
    """
    x = jnp.asarray(x)
    d = x - jnp.mean(x, axis=-1, keepdims=True)
    m2 = jnp.mean(d**2, axis=-1)
    m4 = jnp.mean(d**4, axis=-1)
    return _safe_div(m4, m2**2)


# ---------------------------------------------------------------------------------------------
# Spectral kurtosis and the fast kurtogram (Antoni 2006, 2007)
# ---------------------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("nperseg", "noverlap"))
def spectral_kurtosis(
    x: ArrayLike, fs: ArrayLike, nperseg: int = 256, *, noverlap: int | None = None
) -> tuple[Array, Array]:
    """STFT-based spectral kurtosis (Antoni 2006), `SK(f) = <|X|**4> / <|X|**2>**2 - 2`.

    **Arguments:**

    - `x`: real 1-D signal.
    - `fs`: sample rate in Hz.
    - `nperseg`: STFT frame length in samples (static); frequency resolution `fs / nperseg` Hz.
    - `noverlap`: frame overlap in samples (static); defaults to `3 * nperseg // 4`.

    **Returns:** `(freqs_hz, sk)`, `nperseg // 2 + 1` bins (periodic Hann frames); `<.>` averages
    over frames. `sk` is ~0 for stationary Gaussian noise (at the real DC and Nyquist bins the
    Gaussian value 3 rather than 2 is subtracted, so there too), -1 for a steady tone, and large
    in bands where the signal is impulsive.
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    if noverlap is None:
        noverlap = 3 * nperseg // 4
    hop = nperseg - noverlap
    if not 0 < hop <= nperseg or n < nperseg:
        raise ValueError("need 0 <= noverlap < nperseg <= len(x)")
    n_frames = 1 + (n - nperseg) // hop
    frames = _frames(x, hop * np.arange(n_frames), nperseg) * _hann(nperseg)
    p = _abs2(jnp.fft.rfft(frames, axis=-1))
    # Real Gaussian bins (DC, and Nyquist for even frames) have E|X|**4 / (E|X|**2)**2 = 3, not 2.
    gauss = jnp.full(nperseg // 2 + 1, 2.0).at[0].set(3.0)
    if nperseg % 2 == 0:
        gauss = gauss.at[-1].set(3.0)
    sk = _safe_div(jnp.mean(p**2, axis=-2), jnp.mean(p, axis=-2) ** 2) - gauss
    return _rfft_freqs(nperseg, fs), sk


class Kurtogram(eqx.Module):
    """Result of `fast_kurtogram`.

    **Fields:**

    - `kurtosis`: `(2 * n_levels, 3 * 2**n_levels)` map of spectral kurtosis (excess: 0 for
      Gaussian noise) of each band's complex envelope; row `i` is level `levels[i]`, and each band
      of that level fills `3 * 2**n_levels / n_bands[i]` adjacent columns (as in Antoni's figure).
    - `levels`: `(2 * n_levels,)` level of each row: `0, 1, log2 3, 2, 1 + log2 3, ...,
      n_levels`; a row at level `k` has `2**k` bands of width `fs / 2**(k + 1)` Hz.
    - `n_bands`: `(2 * n_levels,)` number of bands of each row.
    - `freqs_hz`: `(3 * 2**n_levels,)` centre frequency of each column, in Hz.
    - `level`, `centre_hz`, `bandwidth_hz`, `max_kurtosis`: the band of largest kurtosis.
    - `band_hz`: `(f_lo, f_hi)` of that band in Hz, for `bandpass` or the `band` argument of
      `squared_envelope_spectrum`.
    """

    kurtosis: Array
    levels: Array
    n_bands: Array
    freqs_hz: Array
    level: Array
    centre_hz: Array
    bandwidth_hz: Array
    max_kurtosis: Array
    band_hz: tuple[Array, Array]


def _kurtogram_rows(n_levels: int) -> list[int]:
    """Number of bands of each row of the 1/3-binary tree: 1, 2, 3, 4, 6, 8, 12, ..., 2**K."""
    rows = [1]
    for k in range(1, n_levels + 1):
        rows.append(2**k)
        if k < n_levels:
            rows.append(3 * 2 ** (k - 1))
    return rows


def _tukey(n: int, fraction: float) -> Array:
    """Tukey window: flat, with raised-cosine tapers over `fraction / 2` of `n` at each end."""
    m = int(fraction * n / 2)
    if m < 1:
        return jnp.ones(n)
    ramp = 0.5 - 0.5 * jnp.cos(jnp.pi * (jnp.arange(m) + 0.5) / m)
    return jnp.concatenate([ramp, jnp.ones(n - 2 * m), ramp[::-1]])


def fast_kurtogram(
    x: ArrayLike, fs: ArrayLike, n_levels: int = 6, *, taper: float = 0.1
) -> Kurtogram:
    """Fast kurtogram (Antoni 2007): spectral kurtosis over the 1/3-binary tree of bands.

    The bands are those of Antoni's fast kurtogram: at level `k` the band `[0, fs/2]` is cut
    into `2**k` bands, and at the intermediate levels `k + log2 3 - 1` into `3 * 2**(k-1)`, for
    `k = 1..n_levels`. For each band the kurtosis of its complex envelope is
    `E|c|**4 / (E|c|**2)**2 - 2` (0 for Gaussian noise). Unlike Antoni's MATLAB code, which gets
    `c` from a cascade of quasi-analytic FIR filters and decimators, here `c` is the inverse FFT
    of the band's bins of the analytic signal's spectrum: the same paving of the time-frequency
    plane with brick-wall, decimated filters, computed in JAX with static shapes (one gather
    and one batched small FFT per row), so it runs under `jit` and `vmap`.

    **Arguments:**

    - `x`: real 1-D signal (the mean is removed first).
    - `fs`: sample rate in Hz (may be traced; used only for the frequency labels).
    - `n_levels`: number of binary levels `K` (static). The finest bands hold
      `len(x) / 2**(K+1)` samples, which must be at least 16.
    - `taper`: fraction of the record under the cosine tapers of a Tukey window applied first
      (static; 0 for none). The FFT filter bank is circular, so without it a strong tone's jump
      where the record wraps around is an impulse, whose leakage makes the bands next to the
      tone look impulsive. The kurtosis is divided by that of the taper itself, so stationary
      Gaussian noise still gives 0.

    **Returns:** a `Kurtogram`. The selection (an argmax) is not differentiable; `band_hz` is a
    value to filter with, not a quantity to differentiate.
    """
    x = jnp.asarray(x)
    if x.ndim != 1:
        raise ValueError("fast_kurtogram takes a 1-D signal; use jax.vmap for batches")
    n = x.shape[-1]
    if n_levels < 1 or n // 2 ** (n_levels + 1) < 16:
        raise ValueError(f"n_levels={n_levels} too large for {n} samples")
    if not 0.0 <= taper < 1.0:
        raise ValueError("taper must be in [0, 1)")
    # One compiled graph: run op by op, the many small per-row gathers compile for seconds.
    return _fast_kurtogram(x, jnp.asarray(fs, dtype=jnp.result_type(float)), n_levels, taper)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _fast_kurtogram(x: Array, fs: Array, n_levels: int, taper: float) -> Kurtogram:
    n = x.shape[-1]
    half = n // 2
    w = _tukey(n, taper)
    x = (x - jnp.mean(x)) * w
    # For noise of slowly varying amplitude w, E|c|**4 / (E|c|**2)**2 = 2 E w**4 / (E w**2)**2.
    w_ratio = jnp.mean(w**4) / jnp.mean(w**2) ** 2
    rows = _kurtogram_rows(n_levels)
    # Positive-frequency half of the analytic signal's spectrum (DC .. just below Nyquist).
    spec = jnp.fft.fft(x)[:half]
    n_cols = 3 * 2**n_levels
    # Bands of 3 * 2**(k-1) do not split `half` bins evenly: every band of a row gathers the same
    # (static) number of bins, so the last one may run a bin past the end, onto zero padding.
    pad = max(((nb - 1) * half) // nb + math.ceil(half / nb) - half for nb in rows)
    spec = jnp.concatenate([spec, jnp.zeros(max(pad, 0), spec.dtype)])
    kmap = []
    for nb in rows:
        length = math.ceil(half / nb)
        starts = [(i * half) // nb for i in range(nb)]
        p = _abs2(jnp.fft.ifft(_frames(spec, starts, length), axis=-1))
        ratio = _safe_div(jnp.mean(p**2, axis=-1), jnp.mean(p, axis=-1) ** 2)
        kmap.append(jnp.repeat(ratio / w_ratio - 2.0, n_cols // nb))
    kmap = jnp.stack(kmap)
    levels = [0.0]
    for k in range(1, n_levels + 1):
        levels.append(float(k))
        if k < n_levels:
            levels.append(k + math.log2(3) - 1)
    levels = jnp.asarray(levels)
    n_bands = jnp.asarray(rows)

    flat = jnp.argmax(kmap)
    r, col = flat // n_cols, flat % n_cols
    nb = n_bands[r]
    band = col // (n_cols // nb)
    bw = fs / 2 / nb
    fc = (band + 0.5) * bw
    return Kurtogram(
        kurtosis=kmap,
        levels=levels,
        n_bands=n_bands,
        freqs_hz=(jnp.arange(n_cols) + 0.5) * (fs / 2 / n_cols),
        level=levels[r],
        centre_hz=fc,
        bandwidth_hz=bw,
        max_kurtosis=kmap[r, col],
        band_hz=(fc - bw / 2, fc + bw / 2),
    )


# ---------------------------------------------------------------------------------------------
# Pre-whitening
# ---------------------------------------------------------------------------------------------


@jax.jit
def cepstral_prewhiten(x: ArrayLike) -> Array:
    """Cepstral pre-whitening (Sawalhi & Randall): unit magnitude spectrum, phase kept.

    Returns `irfft(X / |X|)` with `X = rfft(x)` along the last axis, which is the same as
    zeroing the real cepstrum except at quefrency 0. Deterministic tones and resonance shaping
    are flattened; impulsive (phase-coherent) content survives. The DC bin is set to zero (mean
    removed), and a bin where `|X| == 0` stays zero (value and gradient finite). Every other
    bin of `rfft` of the result has magnitude exactly 1 (so the result's RMS is ~`1/sqrt(n/2)`).
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    spec = jnp.fft.rfft(x, axis=-1)
    mag = _cabs(spec)
    white = spec / jnp.where(mag > 0, mag, 1.0)
    white = white.at[..., 0].set(0.0)
    return jnp.fft.irfft(white, n=n, axis=-1)


# ---------------------------------------------------------------------------------------------
# Reading lines off a spectrum
# ---------------------------------------------------------------------------------------------


class Lines(eqx.Module):
    """Spectral lines read by `harmonics` or `sidebands` (one entry per line).

    **Fields:**

    - `order`: integer order of each line (harmonic number `k`, or signed sideband order).
    - `nominal_hz`: the frequency asked for, in Hz.
    - `freqs_hz`: the refined frequency found, in Hz.
    - `amplitude`: the interpolated amplitude, in the spectrum's units.
    - `prominence_db`: amplitude over the local median of the spectrum, in dB.

    Iterating gives `(freqs_hz, amplitude, prominence_db)`, so `f, a, p = harmonics(...)` works.
    """

    order: Array
    nominal_hz: Array
    freqs_hz: Array
    amplitude: Array
    prominence_db: Array

    def __iter__(self):
        return iter((self.freqs_hz, self.amplitude, self.prominence_db))


def _peak_bin(freqs, spectrum, f_hz, search_hz, max_bins):
    """Index of the largest bin within `+-search_hz` of `f_hz` (at most `+-max_bins` bins)."""
    n = spectrum.shape[-1]
    df = freqs[1] - freqs[0]
    f_hz = jnp.asarray(f_hz, dtype=df.dtype)
    if search_hz is None:
        search_hz = 2.0 * df
    # Index arithmetic carries no gradient; stop it so integer casts see no tangents.
    k0 = jnp.round(jax.lax.stop_gradient((f_hz - freqs[0]) / df)).astype(jnp.int32)
    idx = jnp.clip(k0 + jnp.arange(-max_bins, max_bins + 1), 1, n - 2)
    # Half a bin of slack, so that a line between two bins is found from either side.
    inside = jnp.abs(freqs[idx] - f_hz) <= jnp.maximum(search_hz, 0.5 * df) + 1e-9 * df
    cand = jnp.where(inside, spectrum[idx], -jnp.inf)
    return idx[jnp.argmax(cand)]


def _refine(freqs, spectrum, k, window):
    """Refined frequency and amplitude of the line peaking at bin `k` (window-matched)."""
    df = freqs[1] - freqs[0]
    y0 = spectrum[k]
    ym, yp = spectrum[k - 1], spectrum[k + 1]
    side = jnp.where(yp >= ym, 1.0, -1.0)
    alpha = jnp.clip(_safe_div(jnp.maximum(ym, yp), y0), 0.0, 1.0)
    # Closed-form offset (in bins) and scalloping gain for a pure tone under each window:
    # rectangular |W(d)| = sinc(d); Hann |W(d)| = sinc(d) / (1 - d**2) (normalised at d = 0).
    if window is None:
        d = alpha / (1.0 + alpha)
        gain = jnp.sinc(d)
    elif window == "hann":
        d = jnp.clip((2.0 * alpha - 1.0) / (alpha + 1.0), 0.0, 0.5)
        gain = jnp.sinc(d) / (1.0 - d**2)
    else:
        raise ValueError(f"window must be None or 'hann', got {window!r}")
    return freqs[k] + side * d * df, y0 / gain


@functools.partial(jax.jit, static_argnames=("window", "max_bins"))
def line_amplitude(
    freqs: ArrayLike,
    spectrum: ArrayLike,
    f_hz: ArrayLike,
    search_hz: ArrayLike | None = None,
    *,
    window: str | None = None,
    max_bins: int = 8,
) -> tuple[Array, Array]:
    """Amplitude of the spectral line near `f_hz`, interpolated between bins.

    The largest bin within `+-search_hz` of `f_hz` is refined with the pair of it and its larger
    neighbour: for a pure tone the ratio of the two fixes the offset from the bin exactly, and
    the window's main-lobe shape then undoes the scalloping loss (a closed-form interpolation
    instead of a parabola, which under-reads by up to ~7 % with Hann and ~30 % without window).

    **Arguments:**

    - `freqs`, `spectrum`: 1-D uniform bin frequencies in Hz and amplitude spectrum, as returned
      by `squared_envelope_spectrum` (use `jax.vmap` for batches).
    - `f_hz`: nominal line frequency in Hz (may be traced).
    - `search_hz`: half-width in Hz of the search (may be traced); default two bins. Capped at
      `max_bins` bins, and never less than half a bin.
    - `window`: the window the spectrum was computed with: `None` (rectangular) or `"hann"`.
    - `max_bins`: static half-width, in bins, of the window of bins gathered around `f_hz`.

    **Returns:** `(refined_hz, amplitude)`. Differentiable in `spectrum` (and so in whatever made
    it); the choice of bin is not differentiated.
    """
    freqs = jnp.asarray(freqs)
    spectrum = jnp.asarray(spectrum)
    k = _peak_bin(freqs, spectrum, f_hz, search_hz, max_bins)
    return _refine(freqs, spectrum, k, window)


def _masked_median(values: Array, keep: Array) -> Array:
    """Median of `values[keep]` with static shapes (excluded entries sorted to the end)."""
    m = jnp.sum(keep)
    s = jnp.sort(jnp.where(keep, values, jnp.inf))
    lo = jnp.maximum((m - 1) // 2, 0)
    hi = jnp.maximum(m // 2, 0)
    return jnp.where(m > 0, 0.5 * (s[lo] + s[hi]), 0.0)


@functools.partial(jax.jit, static_argnames=("window", "max_bins", "context_bins", "exclude_bins"))
def prominence_db(
    freqs: ArrayLike,
    spectrum: ArrayLike,
    f_hz: ArrayLike,
    search_hz: ArrayLike | None = None,
    *,
    window: str | None = None,
    max_bins: int = 8,
    context_bins: int = 50,
    exclude_bins: int = 3,
) -> Array:
    """Prominence of the line near `f_hz`: `20 log10(amplitude / local median)`, in dB.

    `amplitude` is `line_amplitude(freqs, spectrum, f_hz, search_hz, window=window,
    max_bins=max_bins)`. The local median is taken over `2 * context_bins + 1` bins centred on
    the line's peak bin (shifted to stay inside the spectrum), leaving out the DC bin and the
    line's own bins, within `+-exclude_bins` of its peak (the Hann main lobe is +-2 bins wide).
    All sizes are static ints. A clean tone in noise gives tens of dB, noise alone a few dB.
    """
    freqs = jnp.asarray(freqs)
    spectrum = jnp.asarray(spectrum)
    n = spectrum.shape[-1]
    k = _peak_bin(freqs, spectrum, f_hz, search_hz, max_bins)
    _, amp = _refine(freqs, spectrum, k, window)
    width = min(2 * context_bins + 1, n)
    start = jnp.clip(k - context_bins, 0, n - width)
    idx = start + jnp.arange(width)
    keep = (jnp.abs(idx - k) > exclude_bins) & (idx > 0)
    background = _masked_median(spectrum[idx], keep)
    return (20.0 / jnp.log(10.0)) * (_safe_log(amp) - _safe_log(background))


@functools.partial(
    jax.jit, static_argnames=("orders", "window", "max_bins", "context_bins", "exclude_bins")
)
def lines_at(
    freqs: ArrayLike,
    spectrum: ArrayLike,
    base_hz: ArrayLike,
    spacing_hz: ArrayLike,
    orders: tuple[int, ...],
    search_hz: ArrayLike | None = None,
    *,
    window: str | None = None,
    max_bins: int = 8,
    context_bins: int = 50,
    exclude_bins: int = 3,
) -> Lines:
    """The lines at `base_hz + k * spacing_hz` for `k` in `orders` (static), each read as
    `line_amplitude` and `prominence_db` (same keyword arguments). Returns `Lines` with
    `order = orders`."""
    freqs = jnp.asarray(freqs)
    spectrum = jnp.asarray(spectrum)
    order = jnp.asarray(orders)
    nominal = jnp.asarray(base_hz, freqs.dtype) + order * jnp.asarray(spacing_hz, freqs.dtype)
    line = dict(window=window, max_bins=max_bins)

    def one(f):
        f_ref, amp = line_amplitude(freqs, spectrum, f, search_hz, **line)
        context = dict(context_bins=context_bins, exclude_bins=exclude_bins)
        prom = prominence_db(freqs, spectrum, f, search_hz, **line, **context)
        return f_ref, amp, prom

    f_ref, amp, prom = jax.vmap(one)(nominal)
    return Lines(order=order, nominal_hz=nominal, freqs_hz=f_ref, amplitude=amp, prominence_db=prom)


def harmonics(
    freqs: ArrayLike,
    spectrum: ArrayLike,
    f0_hz: ArrayLike,
    n: int = 3,
    search_hz: ArrayLike | None = None,
    **options,
) -> Lines:
    """The lines at `k * f0_hz`, `k = 1..n` (`n` static): `lines_at` (same keyword
    arguments). Returns `Lines` with `order = 1..n`."""
    return lines_at(freqs, spectrum, 0.0, f0_hz, tuple(range(1, n + 1)), search_hz, **options)


def sidebands(
    freqs: ArrayLike,
    spectrum: ArrayLike,
    f_hz: ArrayLike,
    fr_hz: ArrayLike,
    orders: tuple[int, ...] = (1,),
    search_hz: ArrayLike | None = None,
    **options,
) -> Lines:
    """The sidebands at `f_hz -+ k * fr_hz` for `k` in `orders` (static), e.g. the shaft-rate
    modulation `fr_hz` of an inner-race line `f_hz`: `lines_at` (same keyword arguments).
    Returns `Lines` ordered lower sidebands first (`order = -k`, in the order given), then
    upper (`order = +k`)."""
    both = tuple(-k for k in orders) + tuple(orders)
    return lines_at(freqs, spectrum, f_hz, fr_hz, both, search_hz, **options)
