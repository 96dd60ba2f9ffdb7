"""The entry-exit interval, a model-free width (bearing_jax.identify.interval)."""

import math

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.data import load_recording
from bearing_jax.identify.interval import entry_exit_interval, rolling_speed
from bearing_jax.identify.transfer_path import TransferPath, apply_path

G = bj.bearing("6205")


def test_rolling_speed_is_the_same_on_both_races():
    rpm = 1797.0
    omega = 2 * math.pi * rpm / 60
    d, big_d = G.ball_diameter, G.pitch_diameter
    cage = 0.5 * omega * (1 - d / big_d)
    outer = cage * (big_d + d) / 2  # the contact point over the fixed outer race
    inner = (omega - cage) * (big_d - d) / 2  # ... over the inner race, turning with the shaft
    assert rolling_speed(G, rpm) == pytest.approx(outer, rel=1e-12)
    assert rolling_speed(G, rpm) == pytest.approx(inner, rel=1e-12)
    assert rolling_speed(G, rpm) == pytest.approx(1.76, abs=0.01)  # 0.178 mm crossed in 101 us


def test_interval_reads_the_paper_model_width_at_48khz():
    # The paper's flat defect makes an entry and an exit event w / v apart (Figs. 13-14).
    fs, rpm = 48_000.0, 1796.0
    widths = (0.18e-3, 0.36e-3, 0.53e-3)
    read = []
    for w in widths:
        sim = bj.simulate(bj.OuterRaceDefect(w, 20e-6), rpm=rpm, duration=0.5, fs=fs)
        iv = entry_exit_interval(np.asarray(sim.signal), fs, rpm)
        assert iv.resolved
        read.append(iv.width_m)
    np.testing.assert_allclose(read, widths, rtol=0.2)
    assert read[0] < read[1] < read[2]


def _entry_exit_pairs(fs, rpm, width, seed=0):
    """Band-limited entry (half height) and exit impulses `width` apart at the contact
    point's rolling speed, about 158 pairs a second with 1 % timing jitter, 1 s."""
    rng = np.random.default_rng(seed)
    n, lag = int(fs), width / rolling_speed(G, rpm) * fs
    k, x, t = np.arange(n), np.zeros(n), 10.0
    while t < n - 20:
        for at, height in ((t, 0.5), (t + lag, 1.0)):
            x += height * np.sinc(k - at) * np.exp(-(((k - at) / 8) ** 2))
        t += fs / 158.0 * (1 + 0.01 * rng.standard_normal())
    return x


def _noisy(x, seed):
    return x + 0.05 * np.std(x) * np.random.default_rng(seed).standard_normal(x.size)


@pytest.mark.parametrize(
    "fs, width, zeta",
    [(48_000.0, 0.5e-3, 0.02), (48_000.0, 0.3e-3, 0.02), (12_000.0, 0.3e-3, 0.05)],
)
def test_interval_behind_a_known_path_is_the_interval_without_it(fs, width, zeta):
    # A lightly damped mode between the events and the sensor: the whitening flattens its
    # magnitude but keeps its phase, so the plain read misses the interval (48 kHz) or
    # reads the ringing as one (12 kHz, where the pair is unresolved); with the path's
    # phase taken out, the read is the read of the impulses themselves.
    rpm = 1750.0
    x = _entry_exit_pairs(fs, rpm, width)
    path = TransferPath(np.asarray([3200.0]), np.asarray([zeta]), np.asarray([1.0]))
    sensor = _noisy(np.asarray(apply_path(x, fs, path)), seed=1)
    direct = entry_exit_interval(_noisy(x, seed=1), fs, rpm)
    plain = entry_exit_interval(sensor, fs, rpm)
    behind = entry_exit_interval(sensor, fs, rpm, path_response=path.response)
    assert behind.resolved == direct.resolved
    assert not (plain.resolved and abs(plain.width_m / width - 1) < 0.1)
    if direct.resolved:
        assert behind.width_m == pytest.approx(width, rel=0.05)
        assert behind.width_m == pytest.approx(direct.width_m, rel=0.02)


def test_interval_refuses_bad_input():
    with pytest.raises(ValueError):
        entry_exit_interval(np.full(4800, np.nan), 48_000.0, 1796.0)


@pytest.mark.parametrize(
    "record, nominal_mm",
    [(135, 0.178), (209, 0.533), (234, 0.533), (97, None), (130, None), (105, None)],
)
def test_interval_on_cwru_records(cwru_dir, record, nominal_mm):
    # The 0.007" pit at 48 kHz and the 0.021" pits at 12 kHz are read within 30 % of the
    # nominal EDM diameter; the healthy record and the 0.007" pits at 12 kHz (1.2 samples)
    # are unresolved. The whitened band was chosen on these records (interval.py says so).
    rec = load_recording(cwru_dir / f"{record}.mat", channel="DE")
    iv = entry_exit_interval(rec.signal, rec.fs, rec.rpm)
    if nominal_mm is None:
        assert not iv.resolved and math.isnan(iv.width_m)
    else:
        assert iv.resolved
        assert abs(iv.width_m * 1e3 / nominal_mm - 1) < 0.3
