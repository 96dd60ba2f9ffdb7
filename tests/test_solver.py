import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.antialias import lowpass_taps
from bearing_jax.simulate import solver_step

DEFECT = bj.OuterRaceDefect(width=0.356e-3, depth=3e-6)
KW = dict(rpm=1750.0, duration=0.05, fs=12_000.0, settle=0.0)


@pytest.fixture(scope="module")
def dopri8():
    return bj.simulate(DEFECT, solver=bj.Diffrax(diffrax.Dopri8(), rtol=1e-12, atol=1e-16), **KW)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_rk4_agrees_with_dopri8(dopri8):
    rk4 = bj.simulate(DEFECT, **KW)
    assert _rel(rk4.signal, dopri8.signal) < 1e-6
    assert _rel(rk4.inner_displacement, dopri8.inner_displacement) < 1e-6


def test_rk4_is_fourth_order(dopri8):
    steps, errors = [], []
    for step_deg in (0.01, 0.02, 0.04):
        sim = bj.simulate(DEFECT, step_deg=step_deg, **KW)
        steps.append(float(sim.dt))
        errors.append(_rel(sim.signal, dopri8.signal))
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 3.5 < order < 4.5, (steps, errors, order)


def test_step_fits_the_internal_grid():
    n_sub, dt = solver_step(1750.0, 12_000.0, 0.01, 4)
    assert n_sub * dt == pytest.approx(1 / 48_000.0)
    assert dt <= 0.01 / 360.0 / (1750.0 / 60.0)  # never coarser than asked


def test_decimation_filter_response():
    taps = lowpass_taps(4)
    freqs = np.fft.rfftfreq(16384) * 4.0  # in units of the output rate
    gain_db = 20 * np.log10(np.abs(np.fft.rfft(taps, 16384)) + 1e-300)
    assert np.max(np.abs(gain_db[freqs < 0.4])) < 0.01  # flat pass band
    assert np.max(gain_db[freqs > 0.5]) < -60.0  # what would alias is removed


def test_decimated_output_matches_the_band_limited_fine_run():
    # With a housing resonance at 9 kHz, above 12 kHz's Nyquist frequency, the 12 kHz output
    # must equal the 48 kHz run band-limited to 0.4 * 12 kHz; plain decimation would alias.
    params = bj.ModelParameters(resonator=bj.Resonator(frequency_hz=9000.0))
    kw = dict(rpm=1750.0, duration=0.05, settle=0.005, params=params)
    coarse = np.asarray(bj.simulate(DEFECT, fs=12_000.0, **kw).signal)
    fine = np.asarray(bj.simulate(DEFECT, fs=48_000.0, **kw).signal)
    # The same Hann window on both grids, so the segment edges leak nothing.
    coarse = coarse * np.sin(np.pi * np.arange(coarse.size) / coarse.size) ** 2
    fine = fine * np.sin(np.pi * np.arange(fine.size) / fine.size) ** 2
    f = np.fft.rfftfreq(coarse.size, 1 / 12_000.0)
    band = f < 0.4 * 12_000.0
    ideal = np.fft.rfft(fine)[: f.size] / 4.0  # same bins, 4x as many samples
    err = np.abs(np.fft.rfft(coarse) - ideal)[band]
    naive = np.abs(np.fft.rfft(fine[::4]) - ideal)[band]
    assert np.linalg.norm(err) < 0.02 * np.linalg.norm(ideal[band])
    assert np.linalg.norm(err) < 0.05 * np.linalg.norm(naive)


def test_float32_keeps_phase_with_wrapped_angles():
    sim32 = bj.simulate(DEFECT, rpm=1750.0, duration=0.05, fs=12_000.0, dtype=jnp.float32)
    sim64 = bj.simulate(DEFECT, rpm=1750.0, duration=0.05, fs=12_000.0)
    assert sim32.signal.dtype == jnp.float32
    assert _rel(sim32.signal, sim64.signal) < 1e-2
