"""End-to-end checks of `simulate` with an independent (scipy) envelope analysis."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.signal import hilbert

import bearing_jax as bj

FS = 12_000.0
RPM = 1750.0
G = bj.bearing("6205")
FREQ = bj.fault_frequencies(G, RPM)


def envelope_spectrum(x, fs):
    """Envelope amplitude spectrum by scipy, independent of bearing_jax.signal."""
    x = np.asarray(x) - np.mean(x)
    env = np.abs(hilbert(x))
    env = (env - env.mean()) * np.hanning(env.size)
    return np.fft.rfftfreq(env.size, 1 / fs), np.abs(np.fft.rfft(env)) / env.size


def line(freqs, spec, f0, search=1.5, median_hz=20.0):
    """(frequency, amplitude, prominence in dB over the local median) of the line near f0."""
    near = np.abs(freqs - f0) <= search
    i = np.flatnonzero(near)[np.argmax(spec[near])]
    ring = (np.abs(freqs - f0) <= median_hz) & (np.abs(freqs - f0) > 3.0)
    return freqs[i], spec[i], 20 * np.log10(spec[i] / np.median(spec[ring]))


@pytest.fixture(scope="module")
def outer():
    d = bj.OuterRaceDefect(width=0.356e-3, depth=3e-6)
    return bj.simulate(d, rpm=RPM, duration=2.0, fs=FS)


@pytest.fixture(scope="module")
def healthy():
    return bj.simulate(None, rpm=RPM, duration=2.0, fs=FS)


def test_outer_race_shows_bpfo(outer):
    f, s = envelope_spectrum(outer.signal, FS)
    hz, amp, prom = line(f, s, float(FREQ.bpfo))
    assert abs(hz - float(FREQ.bpfo)) < 1.0
    assert prom > 15.0
    for k in (2, 3):  # harmonics, as in the paper's Table 2
        hz_k, _, prom_k = line(f, s, k * float(FREQ.bpfo))
        assert abs(hz_k - k * float(FREQ.bpfo)) < 1.0 and prom_k > 10.0


def test_healthy_bearing_shows_weaker_ball_pass_line(outer, healthy):
    # Varying compliance makes a healthy loaded bearing vibrate at BPFO too (the paper notes
    # it), but the defect's line must be at least 20 dB stronger.
    f, s_def = envelope_spectrum(outer.signal, FS)
    _, s_ok = envelope_spectrum(healthy.signal, FS)
    _, a_def, _ = line(f, s_def, float(FREQ.bpfo))
    hz_ok, a_ok, prom_ok = line(f, s_ok, float(FREQ.bpfo))
    assert abs(hz_ok - float(FREQ.bpfo)) < 1.0 and prom_ok > 6.0  # it is there
    assert 20 * np.log10(a_def / a_ok) > 20.0


def test_inner_race_shows_bpfi_with_shaft_sidebands():
    d = bj.InnerRaceDefect(width=0.356e-3, depth=3e-6)
    sim = bj.simulate(d, rpm=RPM, duration=2.0, fs=FS)
    f, s = envelope_spectrum(sim.signal, FS)
    bpfi, fr = float(FREQ.bpfi), float(FREQ.fr)
    hz, _, prom = line(f, s, bpfi)
    assert abs(hz - bpfi) < 1.0 and prom > 15.0
    for side in (bpfi - fr, bpfi + fr):
        hz_s, _, prom_s = line(f, s, side)
        assert abs(hz_s - side) < 1.0 and prom_s > 6.0
    hz_r, _, prom_r = line(f, s, fr)  # the load-zone modulation at the shaft frequency
    assert abs(hz_r - fr) < 1.0 and prom_r > 6.0


def test_ball_defect_shows_twice_ball_spin():
    d = bj.BallDefect(width=0.356e-3, depth=3e-6)
    sim = bj.simulate(d, rpm=RPM, duration=2.0, fs=FS)
    f, s = envelope_spectrum(sim.signal, FS)
    hz, _, prom = line(f, s, 2 * float(FREQ.bsf))
    assert abs(hz - 2 * float(FREQ.bsf)) < 1.0 and prom > 10.0


def test_resonator_carries_the_impacts():
    d = bj.OuterRaceDefect(width=0.356e-3, depth=3e-6)
    params = bj.ModelParameters(resonator=bj.Resonator(frequency_hz=3500.0))
    sim = bj.simulate(d, rpm=RPM, duration=0.5, fs=FS, params=params)
    f = np.fft.rfftfreq(sim.signal.size, 1 / FS)

    def share(x):  # fraction of the energy between 3 and 4 kHz
        power = np.abs(np.fft.rfft(np.asarray(x) * np.hanning(x.size))) ** 2
        return power[(f > 3000.0) & (f < 4000.0)].sum() / power.sum()

    assert share(sim.signal) > 0.05
    assert share(sim.signal) > 10 * share(sim.accel_y)


def test_slip_smears_harmonics_and_is_seeded():
    d = bj.OuterRaceDefect(width=0.356e-3, depth=3e-6)
    kw = dict(rpm=RPM, duration=1.0, fs=FS)
    plain = bj.simulate(d, **kw)
    slip = bj.simulate(d, params=bj.ModelParameters(slip=bj.Slip.random(0.015, seed=3)), **kw)
    again = bj.simulate(d, params=bj.ModelParameters(slip=bj.Slip.random(0.015, seed=3)), **kw)
    np.testing.assert_array_equal(np.asarray(slip.signal), np.asarray(again.signal))
    f, s_plain = envelope_spectrum(plain.signal, FS)
    _, s_slip = envelope_spectrum(slip.signal, FS)
    k = 8  # a high harmonic: slip spreads it over several bins
    _, a_plain, _ = line(f, s_plain, k * float(FREQ.bpfo), search=2.0)
    _, a_slip, _ = line(f, s_slip, k * float(FREQ.bpfo), search=10.0)
    assert a_slip < 0.5 * a_plain


def test_outputs_have_sensor_rate_and_units():
    sim = bj.simulate(bj.OuterRaceDefect(0.356e-3, 3e-6), rpm=RPM, duration=0.1, fs=48_000.0)
    assert sim.signal.shape == (4800,)
    assert sim.inner_displacement.shape == (4800, 2)
    np.testing.assert_array_equal(np.asarray(sim.signal), np.asarray(sim.accel_y))
    assert float(sim.rpm) == pytest.approx(RPM)
    assert bool(sim.finite)
    # Housing sags by W / k2 under the load (m).
    assert float(jnp.mean(sim.outer_displacement[:, 1])) == pytest.approx(
        -1000.0 / 1.51e7, rel=0.02
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(rpm=0.0), "rpm"),
        (dict(rpm=-5.0), "rpm"),
        (dict(fs=0.0), "fs"),
        (dict(duration=-1.0), "duration"),
        (dict(duration=float("nan")), "duration"),
        (dict(fs=5e6), "fs"),
        (dict(step_deg=0.0), "step_deg"),
        (dict(duration=1e-9), "at least 49 are needed"),
    ],
)
def test_bad_arguments(kwargs, match):
    base = dict(rpm=RPM, duration=0.01, fs=FS)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        bj.simulate(bj.OuterRaceDefect(0.356e-3, 3e-6), **base)


def test_defect_wider_than_ball_spacing():
    with pytest.raises(ValueError, match="ball spacing"):
        bj.simulate(bj.OuterRaceDefect(20e-3, 3e-6), rpm=RPM, duration=0.01)


def test_non_finite_state_is_reported():
    # A contact a million times too stiff for the step blows up the explicit integrator.
    params = bj.ModelParameters(hertz=1e16)
    kw = dict(rpm=RPM, duration=0.05, fs=2000.0, params=params, step_deg=1.0)
    sim = bj.simulate(None, throw=False, **kw)
    assert not bool(sim.finite)
    with pytest.raises(bj.SimulationError, match="smaller step_deg"):
        bj.simulate(None, **kw)

    # Under the caller's jit the same check travels inside the computation.
    def traced(load):
        run = dict(kw, params=bj.ModelParameters(hertz=1e16, load=load))
        return bj.simulate(None, **run).signal

    with pytest.raises(Exception, match="smaller step_deg"):
        jax.block_until_ready(jax.jit(traced)(1000.0))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(inner_mass=-5.5), "inner_mass must be a positive"),
        (dict(clearance=-1e-3), "clearance must be a non-negative"),
        (dict(shaft_stiffness=float("nan")), "shaft_stiffness"),
    ],
)
def test_unphysical_parameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bj.ModelParameters(**kwargs)
    with pytest.raises(ValueError, match="frequency_hz"):
        bj.Resonator(frequency_hz=-1.0)


def test_unphysical_load_and_depth_are_refused():
    run = dict(rpm=RPM, duration=0.01, fs=FS)
    with pytest.raises(ValueError, match="load must be at most .* N for the 6205"):
        bj.simulate(bj.OuterRaceDefect(0.356e-3, 3e-6), params=bj.ModelParameters(load=1e8), **run)
    with pytest.raises(ValueError, match="defect depth must be at most the ball radius"):
        bj.simulate(bj.OuterRaceDefect(0.356e-3, 1.0), **run)


@pytest.mark.parametrize("width", [-3e-4, 0.0, 50e-3, float("nan")])
def test_defect_checks_hold_under_jit(width):
    """A traced width cannot be checked while tracing: the same rule is checked at run time."""
    run = jax.jit(lambda w: bj.simulate(bj.OuterRaceDefect(w, 3e-6), rpm=RPM, duration=0.01).signal)
    with pytest.raises(Exception, match="defect width must be"):
        jax.block_until_ready(run(width))


@pytest.mark.parametrize("rpm", [-1750.0, 0.0])
def test_speed_checks_hold_under_jit(rpm):
    run = jax.jit(
        lambda r: bj.simulate(bj.OuterRaceDefect(3e-4, 3e-6), rpm=r, step_rpm=RPM, duration=0.01)
    )
    with pytest.raises(Exception, match="rpm must be a positive"):
        jax.block_until_ready(run(rpm).signal)


def test_valid_values_pass_the_run_time_checks():
    run = jax.jit(lambda w: bj.simulate(bj.OuterRaceDefect(w, 3e-6), rpm=RPM, duration=0.01).signal)
    eager = bj.simulate(bj.OuterRaceDefect(3e-4, 3e-6), rpm=RPM, duration=0.01).signal
    np.testing.assert_allclose(np.asarray(run(3e-4)), np.asarray(eager), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.int32, jnp.complex64])
def test_unsupported_dtypes_are_refused(dtype):
    with pytest.raises(ValueError, match="dtype must be jnp.float32 or jnp.float64"):
        bj.simulate(bj.OuterRaceDefect(3e-4, 3e-6), rpm=RPM, duration=0.01, dtype=dtype)


def test_a_step_coarser_than_measured_warns():
    with pytest.warns(UserWarning, match="coarser than 0.22 deg"):
        bj.simulate(bj.OuterRaceDefect(3e-4, 3e-6), rpm=RPM, duration=0.05, fs=1000.0, step_deg=10)


def test_runs_too_long_or_too_large_are_refused_before_they_start():
    defect = bj.OuterRaceDefect(3e-4, 3e-6)
    with pytest.raises(ValueError, match="solver steps per configuration, above max_steps"):
        bj.simulate(defect, rpm=RPM, duration=0.5, step_deg=1e-6)
    with pytest.raises(ValueError, match="solver steps per configuration"):
        bj.simulate(defect, rpm=1e7, duration=1.0)
    with pytest.raises(ValueError, match="GiB"):
        bj.simulate(defect, rpm=RPM, duration=1e7, max_steps=None)


@pytest.mark.parametrize(
    "overrides, words",
    [
        ({"duration": 1e308}, "no finite number of solver steps"),
        ({"fs": 1e-320}, "no finite number of solver steps"),
        ({"rpm": 5e-324}, "no finite number of solver steps"),
        ({"step_deg": 5e-324}, "no finite number of solver steps"),
        ({"rpm": 1e308}, "solver steps per configuration, above max_steps"),
    ],
)
def test_numbers_beyond_float64_are_refused_by_name(overrides, words):
    # Not an OverflowError or ZeroDivisionError from the step arithmetic: a ValueError naming why.
    args = {"rpm": 1750.0, "duration": 0.05, "fs": 12_000.0} | overrides
    with pytest.raises(ValueError, match=words):
        bj.simulate(bj.OuterRaceDefect(3e-4, 3e-6), **args)
