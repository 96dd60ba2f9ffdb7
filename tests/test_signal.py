"""Tests of `bearing_jax.signal`: envelope analysis against closed forms, scipy and physics."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.signal  # noqa: E402

from bearing_jax import signal as sg  # noqa: E402

FS = 1000.0  # Hz
N = 2000  # samples: 2 s, bins of 0.5 Hz
T = np.arange(N) / FS
DF = FS / N


def am_signal(m, fm=10.0, fc=200.0):
    """`(1 + m cos(2 pi fm t)) cos(2 pi fc t)`: envelope `1 + m cos(2 pi fm t)`."""
    t = jnp.asarray(T)
    return (1.0 + m * jnp.cos(2 * jnp.pi * fm * t)) * jnp.cos(2 * jnp.pi * fc * t)


def impulsive_resonance(
    rng, noise=3.0, tone=2.0, tone_hz=30.0, n=2**15, fs=20_000.0, f_res=6000.0, f_fault=97.3
):
    """Decaying resonance at `f_res` Hz (3 % damping) struck every `1 / f_fault` s, buried in
    white noise (`noise` times the impulses' RMS), plus a strong tone (shaft rate, gear mesh):
    the textbook case for the kurtogram and for pre-whitening."""
    zeta = 0.03
    t = np.arange(n) / fs
    tt = np.arange(400) / fs
    ring = np.exp(-zeta * 2 * np.pi * f_res * tt) * np.sin(2 * np.pi * f_res * tt)
    x = np.zeros(n)
    for t0 in np.arange(0.003, n / fs, 1 / f_fault):
        i = int(round(t0 * fs))
        seg = ring[: n - i]
        x[i : i + len(seg)] += seg
    x = x + noise * np.std(x) * rng.standard_normal(n) + tone * np.sin(2 * np.pi * tone_hz * t)
    return x, fs, f_res, f_fault


# ---------------------------------------------------------------------------------------------
# Hilbert transform and envelopes
# ---------------------------------------------------------------------------------------------


def test_analytic_signal_of_cosine_is_exp():
    x = np.cos(2 * np.pi * 50.0 * T + 0.3)
    z = sg.analytic_signal(x)
    np.testing.assert_allclose(jnp.real(z), x, atol=1e-12)
    np.testing.assert_allclose(jnp.imag(z), np.sin(2 * np.pi * 50.0 * T + 0.3), atol=1e-12)
    np.testing.assert_allclose(sg.envelope(x), 1.0, atol=1e-12)


@pytest.mark.parametrize("n", [256, 257])
def test_analytic_signal_matches_scipy(n):
    x = np.random.default_rng(n).standard_normal((3, n))
    np.testing.assert_allclose(sg.analytic_signal(x), scipy.signal.hilbert(x), atol=1e-12)


def test_envelope_recovers_amplitude_modulation():
    m, fm = 0.6, 10.0
    np.testing.assert_allclose(
        sg.envelope(am_signal(m, fm)), 1.0 + m * np.cos(2 * np.pi * fm * T), atol=1e-10
    )


@pytest.mark.parametrize("window", [None, "hann"])
def test_squared_envelope_spectrum_of_am_signal(window):
    m, fm = 0.4, 10.0
    f, s = sg.squared_envelope_spectrum(am_signal(m, fm), FS, window=window)
    assert f.shape == s.shape == (N // 2 + 1,)
    np.testing.assert_allclose(f[1] - f[0], DF)
    # Squared envelope 1 + m^2/2 + 2 m cos(w t) + (m^2/2) cos(2 w t).
    assert f[jnp.argmax(s)] == fm
    np.testing.assert_allclose(s[int(fm / DF)], 2 * m, rtol=1e-10)
    np.testing.assert_allclose(s[int(2 * fm / DF)], m**2 / 2, rtol=1e-10)
    assert s[0] < 1e-12  # mean removed
    fe, e = sg.envelope_spectrum(am_signal(m, fm), FS, window=window)
    np.testing.assert_allclose(e[int(fm / DF)], m, rtol=1e-10)
    if window is None:  # (Hann spreads each line over +-1 bin)
        assert np.max(np.delete(np.asarray(e), int(fm / DF))) < 1e-10


def test_averaged_squared_envelope_spectrum():
    # One segment: the Hann-windowed SES itself.
    x = am_signal(0.4, 10.0) + 0.3 * np.random.default_rng(0).standard_normal(N)
    f1, s1 = sg.squared_envelope_spectrum(x, FS, band=(100.0, 300.0), window="hann")
    f2, s2 = sg.averaged_squared_envelope_spectrum(x, FS, (100.0, 300.0), n_segments=1)
    np.testing.assert_allclose(s2, s1, rtol=1e-10, atol=1e-14)
    # Four segments of 500 samples: bins 4 times as wide, a stable AM line still reads 2 m.
    m, fm = 0.4, 10.0
    f, s = sg.averaged_squared_envelope_spectrum(am_signal(m, fm), FS, n_segments=4)
    assert f.shape == s.shape == (N // 8 + 1,)
    np.testing.assert_allclose(f[1] - f[0], 4 * DF)
    np.testing.assert_allclose(s[int(fm / (4 * DF))], 2 * m, rtol=1e-9)
    # White noise: the averaged spectrum scatters much less from bin to bin than the full one.
    w = np.random.default_rng(1).standard_normal(N)
    _, full = sg.squared_envelope_spectrum(w, FS, window="hann")
    _, avg = sg.averaged_squared_envelope_spectrum(w, FS, n_segments=8)
    spread = lambda a: np.std(np.diff(np.log(np.asarray(a)[5:-5])))  # noqa: E731
    assert spread(avg) < 0.5 * spread(full)
    with pytest.raises(ValueError, match="n_segments"):
        sg.averaged_squared_envelope_spectrum(w, FS, n_segments=0)


def test_band_removes_interference_before_squaring():
    # A strong low-frequency tone beats with the carrier in the squared envelope of the raw
    # signal; the band-pass in front removes it and leaves the modulation line at 2 m.
    m, fm = 0.4, 10.0
    x = am_signal(m, fm) + 3.0 * np.cos(2 * np.pi * 40.0 * T)
    f, raw = sg.squared_envelope_spectrum(x, FS)
    _, filt = sg.squared_envelope_spectrum(x, FS, band=(150.0, 250.0))
    assert raw[int(160 / DF)] > 1.0  # |200 - 40| Hz beat
    np.testing.assert_allclose(filt[int(fm / DF)], 2 * m, rtol=1e-10)
    assert filt[int(160 / DF)] < 1e-10


# ---------------------------------------------------------------------------------------------
# Filtering
# ---------------------------------------------------------------------------------------------


def test_bandpass_keeps_in_band_and_removes_out_of_band_tones():
    tone = lambda f: np.cos(2 * np.pi * f * T)  # noqa: E731
    y = sg.bandpass(tone(20.0) + tone(100.0) + tone(300.0), FS, 80.0, 150.0)
    assert y.shape == (N,)
    np.testing.assert_allclose(y, tone(100.0), atol=1e-10)
    # -6 dB exactly at the nominal edge (the middle of the raised cosine).
    np.testing.assert_allclose(
        sg.bandpass(tone(80.0), FS, 80.0, 150.0), 0.5 * tone(80.0), atol=1e-10
    )


def test_bandpass_is_differentiable_in_its_edges():
    x = np.cos(2 * np.pi * 80.0 * T)

    def energy(f_lo):
        return jnp.sum(sg.bandpass(x, FS, f_lo, 150.0, edge_hz=4.0) ** 2)

    g = jax.grad(energy)(80.5)
    h = 1e-4
    fd = (energy(80.5 + h) - energy(80.5 - h)) / (2 * h)
    assert g < 0  # raising the lower edge above the tone removes it
    np.testing.assert_allclose(g, fd, rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Scalar indicators
# ---------------------------------------------------------------------------------------------


def test_kurtosis_rms_crest_factor():
    rng = np.random.default_rng(0)
    assert abs(sg.kurtosis(rng.standard_normal(200_000)) - 3.0) < 0.05  # sd sqrt(24/n) ~ 0.011
    sine = np.sin(2 * np.pi * 10.0 * T)
    np.testing.assert_allclose(sg.kurtosis(sine), 1.5, rtol=1e-10)
    np.testing.assert_allclose(sg.rms(sine), np.sqrt(0.5), rtol=1e-10)
    np.testing.assert_allclose(
        sg.crest_factor(np.cos(2 * np.pi * 10.0 * T)), np.sqrt(2), rtol=1e-10
    )
    impulses = np.zeros(N)
    impulses[::100] = 1.0  # duty 1 %: kurtosis ~ 1 / duty
    assert sg.kurtosis(impulses) > 50.0
    assert sg.crest_factor(impulses) == pytest.approx(10.0)
    # Batched along leading axes.
    assert sg.kurtosis(np.stack([sine, impulses])).shape == (2,)


# ---------------------------------------------------------------------------------------------
# Reading lines
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("window", [None, "hann"])
def test_line_amplitude_interpolates_between_bins(window):
    # Tones from on-bin to half a bin off; each spectrum is read with f traced under jit+vmap.
    offsets = np.linspace(0.0, 0.5, 6)
    f_true = (80 + offsets) * DF
    amp_true = 0.7

    @jax.jit
    @jax.vmap
    def read(f0):
        x = amp_true * jnp.cos(2 * jnp.pi * f0 * jnp.asarray(T) + 0.4)
        w = jnp.ones(N) if window is None else 0.5 - 0.5 * jnp.cos(2 * jnp.pi * jnp.arange(N) / N)
        spec = 2 * jnp.abs(jnp.fft.rfft((x - jnp.mean(x)) * w)) / jnp.sum(w)
        freqs = jnp.arange(N // 2 + 1) * DF
        # Nominal 0.3 bins off the truth: the search must find and refine the peak.
        return sg.line_amplitude(freqs, spec, f0 + 0.3 * DF, window=window)

    f_hat, a_hat = read(jnp.asarray(f_true))
    # The residual error is leakage from the line's mirror at -f (~1/(2 pi 160) without window).
    np.testing.assert_allclose(f_hat, f_true, atol=(5e-3 if window is None else 1e-4) * DF)
    np.testing.assert_allclose(a_hat, amp_true, rtol=5e-3 if window is None else 1e-4)


def test_prominence_of_line_in_noise_and_of_noise():
    rng = np.random.default_rng(3)
    noise = 0.3 * rng.standard_normal(N)
    f, s = sg.squared_envelope_spectrum(am_signal(0.5, 37.0) + noise, FS, window="hann")
    assert sg.prominence_db(f, s, 37.0, window="hann") > 25.0
    f, s = sg.squared_envelope_spectrum(noise, FS, window="hann")
    prom = jax.vmap(lambda f0: sg.prominence_db(f, s, f0, window="hann"))(jnp.linspace(20, 400, 40))
    assert float(jnp.mean(prom)) < 8.0
    assert float(jnp.max(prom)) < 15.0


def test_harmonics_and_sidebands():
    f0 = 10.25  # Hz: harmonics 1 and 3 fall half-way between bins
    a = np.array([0.3, 0.2, 0.1])
    t = jnp.asarray(T)
    env = 1.0 + sum(a[k] * jnp.cos(2 * jnp.pi * (k + 1) * f0 * t) for k in range(3))
    f, e = sg.envelope_spectrum(env * jnp.cos(2 * jnp.pi * 300.0 * t), FS, window="hann")
    lines = sg.harmonics(f, e, f0, 3, window="hann")
    np.testing.assert_array_equal(lines.order, [1, 2, 3])
    np.testing.assert_allclose(lines.freqs_hz, f0 * np.arange(1, 4), atol=1e-3 * DF)
    np.testing.assert_allclose(lines.amplitude, a, rtol=2e-3)
    assert np.all(lines.prominence_db > 40.0)
    freqs, amps, proms = lines  # unpacks like a tuple
    np.testing.assert_array_equal(amps, lines.amplitude)

    # Inner-race-like line at fi, modulated at the shaft rate fr: sidebands m b / 2 at fi +- fr.
    fi, fr, m, b = 80.0, 12.5, 0.5, 0.4
    env = (1.0 + b * jnp.cos(2 * jnp.pi * fr * t)) * (1.0 + m * jnp.cos(2 * jnp.pi * fi * t))
    f, e = sg.envelope_spectrum(env * jnp.cos(2 * jnp.pi * 300.0 * t), FS)
    sb = sg.sidebands(f, e, fi, fr, orders=(1, 2))
    np.testing.assert_array_equal(sb.order, [-1, -2, 1, 2])
    np.testing.assert_allclose(sb.nominal_hz, [fi - fr, fi - 2 * fr, fi + fr, fi + 2 * fr])
    np.testing.assert_allclose(sb.amplitude[np.array([0, 2])], m * b / 2, rtol=1e-8)
    assert np.all(sb.amplitude[np.array([1, 3])] < 1e-8)  # no second-order modulation


# ---------------------------------------------------------------------------------------------
# Kurtogram, spectral kurtosis, pre-whitening
# ---------------------------------------------------------------------------------------------


def test_fast_kurtogram_finds_the_resonance_band():
    x, fs, f_res, f_fault = impulsive_resonance(np.random.default_rng(0))
    assert sg.kurtosis(x) < 3.5  # impulses invisible in the raw kurtosis
    kg = sg.fast_kurtogram(x, fs, n_levels=6)
    assert kg.kurtosis.shape == (12, 3 * 2**6)
    np.testing.assert_allclose(kg.levels[:4], [0.0, 1.0, np.log2(3), 2.0])
    np.testing.assert_array_equal(kg.n_bands[:5], [1, 2, 3, 4, 6])
    f_lo, f_hi = kg.band_hz
    assert f_lo < f_res < f_hi
    np.testing.assert_allclose(f_hi - f_lo, kg.bandwidth_hz)
    np.testing.assert_allclose(kg.bandwidth_hz, fs / 2 ** (kg.level + 1), rtol=1e-12)
    assert kg.max_kurtosis > 0.5  # white noise: < 0.4
    # Demodulating the chosen band reveals the fault line that the raw SES hides.
    prom = []
    for band in (None, kg.band_hz):
        f, s = sg.squared_envelope_spectrum(x, fs, band=band, window="hann")
        prom.append(sg.harmonics(f, s, f_fault, 2, 1.0, window="hann").prominence_db)
    assert np.all(prom[1] > 20.0)
    assert np.all(prom[1] > prom[0] + 6.0)


def test_fast_kurtogram_of_gaussian_noise_is_flat():
    kg = sg.fast_kurtogram(np.random.default_rng(1).standard_normal(2**14), 1.0, n_levels=5)
    # The taper is accounted for: stationary Gaussian noise gives zero spectral kurtosis.
    assert abs(float(jnp.mean(kg.kurtosis))) < 0.05
    assert kg.max_kurtosis < 0.6


def test_spectral_kurtosis():
    rng = np.random.default_rng(2)
    _, sk = sg.spectral_kurtosis(rng.standard_normal(2**15), 1.0, nperseg=128)
    assert abs(float(jnp.median(sk))) < 0.1 and abs(float(sk[0])) < 0.3
    x, fs, f_res, _ = impulsive_resonance(rng)
    f, sk = sg.spectral_kurtosis(x, fs, nperseg=64)
    assert abs(f[jnp.argmax(sk)] - f_res) < 500.0


def test_cepstral_prewhitening_flattens_spectrum_and_keeps_impulses():
    # A dominant "gear-mesh" tone masks the impulses in the raw signal.
    rng = np.random.default_rng(4)
    x, fs, f_res, f_fault = impulsive_resonance(rng, noise=0.3, tone=20.0, tone_hz=1234.5)
    y = sg.cepstral_prewhiten(x)
    mag = jnp.abs(jnp.fft.rfft(y))
    np.testing.assert_allclose(mag[1:], 1.0, rtol=1e-9)
    assert mag[0] < 1e-9

    def flatness(v):  # geometric over arithmetic mean of the magnitude spectrum: 1 when flat
        a = np.abs(np.fft.rfft(v))[1:]
        return np.exp(np.mean(np.log(a))) / np.mean(a)

    assert flatness(x) < 0.5
    np.testing.assert_allclose(flatness(y), 1.0, rtol=1e-9)
    # Before whitening the tone dominates the envelope; after, the fault line stands out.
    f, s = sg.squared_envelope_spectrum(x, fs, window="hann")
    assert sg.prominence_db(f, s, f_fault, 1.0, window="hann") < 10.0
    # Whitening removes the tone and shortens each ringing resonance back to an impulse.
    assert sg.kurtosis(x) < 2.0  # ~1.5: a sine
    assert sg.kurtosis(y) > 100.0
    f, s = sg.squared_envelope_spectrum(y, fs, window="hann")
    assert sg.prominence_db(f, s, f_fault, 1.0, window="hann") > 20.0
    # Safe at zero magnitude.
    np.testing.assert_array_equal(sg.cepstral_prewhiten(np.zeros(64)), 0.0)


# ---------------------------------------------------------------------------------------------
# Transformations: jit, vmap, grad
# ---------------------------------------------------------------------------------------------

NOISE = 0.2 * np.random.default_rng(5).standard_normal(N)


def fault_line(m, band=(150.0, 250.0)):
    """Amplitude of the modulation line in the band-passed SES of a noisy AM signal (~2 m)."""
    f, s = sg.squared_envelope_spectrum(am_signal(m) + NOISE, FS, band=band, window="hann")
    return sg.line_amplitude(f, s, 10.0, window="hann")[1]


def test_grad_of_line_amplitude_matches_finite_differences():
    m, h = 0.3, 1e-5
    g = jax.grad(fault_line)(m)
    fd = (fault_line(m + h) - fault_line(m - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    assert g == pytest.approx(2.0, rel=0.1)  # d(2 m)/dm, perturbed by the noise
    np.testing.assert_allclose(jax.jit(jax.grad(fault_line))(m), g, rtol=1e-12)

    # And with respect to a band edge that cuts the lower sideband (200 - 10 Hz).
    def of_edge(f_lo):
        return fault_line(m, band=(f_lo, 250.0))

    g = jax.grad(of_edge)(190.5)
    fd = (of_edge(190.5 + h) - of_edge(190.5 - h)) / (2 * h)
    assert np.isfinite(g) and g != 0.0
    np.testing.assert_allclose(g, fd, rtol=1e-5)


def test_jit_and_vmap_agree_with_eager_and_do_not_recompile():
    ms = jnp.linspace(0.1, 0.8, 5)
    eager = np.array([fault_line(m) for m in ms])
    np.testing.assert_allclose(jax.vmap(fault_line)(ms), eager, rtol=1e-12)
    jitted = jax.jit(fault_line)
    np.testing.assert_allclose([jitted(m) for m in ms], eager, rtol=1e-12)
    assert jitted._cache_size() == 1
    np.testing.assert_allclose(eager, 2 * ms, atol=0.05)  # 2 m, plus noise


def test_traced_sample_rate():
    @jax.jit
    def ses(x, fs):
        return sg.squared_envelope_spectrum(x, fs, band=(150.0, 250.0))

    f, s = ses(am_signal(0.4), FS)
    f0, s0 = sg.squared_envelope_spectrum(am_signal(0.4), FS, band=(150.0, 250.0))
    np.testing.assert_allclose(f, f0)
    np.testing.assert_allclose(s, s0, atol=1e-12)


SILENT_CASES = {
    "envelope": sg.envelope,
    "prewhiten": sg.cepstral_prewhiten,
    "kurtosis": sg.kurtosis,
    "rms": sg.rms,
    "crest_factor": sg.crest_factor,
    "envelope_spectrum": lambda x: sg.envelope_spectrum(x, FS, band=(100.0, 300.0))[1],
    "line_amplitude": lambda x: sg.line_amplitude(
        *sg.squared_envelope_spectrum(x, FS, window="hann"), 10.0, window="hann"
    ),
    "prominence": lambda x: sg.prominence_db(*sg.envelope_spectrum(x, FS), 10.0),
    "kurtogram": lambda x: sg.fast_kurtogram(x, FS, n_levels=3).kurtosis,
}


@pytest.mark.parametrize("name", list(SILENT_CASES))
def test_gradients_are_finite_at_a_silent_signal(name):
    # Zero magnitudes everywhere: the worst case for sqrt, log and division.
    fn = SILENT_CASES[name]

    def loss(x):
        return sum(jnp.sum(leaf) for leaf in jax.tree_util.tree_leaves(fn(x)))

    g = jax.jit(jax.grad(loss))(jnp.zeros(256))
    assert np.all(np.isfinite(g))
