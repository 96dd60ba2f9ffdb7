"""The reported std: the parametric bootstrap's pieces and its coverage where the Laplace std
under-covers."""

import math

import numpy as np
import pytest

from bearing_jax.identify import Bounds
from bearing_jax.identify.features import band_powers
from bearing_jax.identify.parameters import to_unconstrained
from bearing_jax.identify.uncertainty import bootstrap_std, noise_draws

BOUNDS = Bounds()


def _landings(widths, depths):
    return np.stack(
        [np.asarray(to_unconstrained(w, d, BOUNDS)) for w, d in zip(widths, depths, strict=True)]
    )


def test_noise_draws_read_the_fitted_noise_level_in_the_features_psd():
    # The loss's noise level is a one-sided PSD (u^2/Hz); its draws must read it back.
    fs, level = 12_000.0, 3e-4
    xs = noise_draws(np.zeros(24_000), 1.0, level, fs, draws=3, seed=5)
    assert xs.shape == (3, 24_000)
    edges = np.geomspace(400.0, 5400.0, 5)
    for x in xs:
        np.testing.assert_allclose(np.asarray(band_powers(x, fs, edges)[0]), level, rtol=0.1)
    # Reproducible, and each draw its own.
    np.testing.assert_array_equal(xs, noise_draws(np.zeros(24_000), 1.0, level, fs, 3, 5))
    assert not np.allclose(xs[0], xs[1])


def test_noise_draws_scale_the_model_by_the_power_gain():
    clean = np.sin(np.linspace(0.0, 50.0, 1000))
    xs = noise_draws(clean, 4.0, 0.0, 12_000.0, draws=2, seed=0)
    np.testing.assert_allclose(xs, 2.0 * np.stack([clean, clean]))


def test_bootstrap_std_is_the_rms_offset_and_never_below_laplace():
    w0, d0 = 0.3e-3, 3e-6
    u = np.asarray(to_unconstrained(w0, d0, BOUNDS))
    # Landings offset by a bias plus scatter: the rms offset carries both.
    dw = np.array([1.0, 3.0, -1.0, 5.0]) * 1e-6
    dd = np.array([2.0, 2.5, 1.5, 2.0]) * 1e-6
    landings = _landings(w0 + dw, d0 + dd)
    width_std, depth_std = bootstrap_std(landings, u, BOUNDS, (1e-7, 1e-7))
    assert width_std == pytest.approx(math.sqrt(np.mean(dw**2)), rel=1e-6)
    assert depth_std == pytest.approx(math.sqrt(np.mean(dd**2)), rel=1e-6)
    # A wider Laplace std is kept (it carries the misfit).
    assert bootstrap_std(landings, u, BOUNDS, (1e-3, 1e-3)) == (1e-3, 1e-3)


def test_bootstrap_std_keeps_an_undetermined_parameter_infinite():
    u = np.asarray(to_unconstrained(0.3e-3, 3e-6, BOUNDS))
    landings = _landings([0.31e-3, 0.29e-3], [3e-6, 3e-6])
    width_std, depth_std = bootstrap_std(landings, u, BOUNDS, (1e-6, math.inf))
    assert math.isfinite(width_std) and depth_std == math.inf
    # A landing that is not finite (a singular step) is no confident number either.
    landings[1, 0] = np.nan
    assert bootstrap_std(landings, u, BOUNDS, (1e-6, 1e-6))[0] == math.inf
