"""The reported std: the parametric bootstrap's and the loss profile's pieces, and their coverage
where the Laplace std under-covers."""

import math
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bearing_jax.defects import ball_drop
from bearing_jax.identify import Bounds, IdentifyOptions
from bearing_jax.identify.features import band_powers
from bearing_jax.identify.fit import profile_losses
from bearing_jax.identify.parameters import to_unconstrained
from bearing_jax.identify.uncertainty import (
    PROFILE_EDGE,
    PROFILE_SIGMAS,
    ProfileStd,
    bootstrap_std,
    dphysical_du,
    joint_laplace_std,
    largest,
    noise_draws,
    profile_depth_rows,
    profile_reach,
    profile_std,
)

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


class _ToyEvaluator:
    """A loss `loss(ln d_r)` plus a steep parabola in ln(width / 0.3 mm) - `ridge` (ln d_r -
    ln `d0`), behind the interface `profile_losses` reads (a 1 mm ball, which reaches 23 um
    into a 0.3 mm pit: the profile's d_r reaches the box's top)."""

    def __init__(self, loss, ridge=0.0, d0=1e-6):
        self.loss, self.ridge, self.d0 = loss, ridge, d0
        geometry = SimpleNamespace(ball_diameter=1e-3)
        self.problem = SimpleNamespace(bounds=BOUNDS, profile="flat", geometry=geometry)
        self.recorded = None

    def _row(self, u):
        (w_lo, w_hi), (lo, hi) = BOUNDS.width, BOUNDS.depth
        ell_w = math.log(w_lo) + math.log(w_hi / w_lo) / (1.0 + np.exp(-u[0]))
        ell = math.log(lo) + math.log(hi / lo) / (1.0 + np.exp(-u[1]))
        x = ell_w - math.log(0.3e-3) - self.ridge * (ell - math.log(self.d0))
        return self.loss(ell) + 1e4 * x**2

    def start_losses(self, rows):
        return np.asarray([self._row(u) for u in rows])

    def evaluate(self, u, reference):
        return None, None, self._row(u)


def _profile(loss, depth, laplace, threshold, n_starts=5, ridge=0.0, depths=16):
    u = np.asarray(to_unconstrained(0.3e-3, depth, BOUNDS))
    options = IdentifyOptions(n_starts=n_starts, std=ProfileStd(depths=depths))
    return profile_losses(_ToyEvaluator(loss, ridge, depth), u, laplace, threshold, options)


def test_profile_std_of_the_width_is_the_losss_profile_over_d_r():
    # A ridge: the width the loss prefers moves with d_r, L = A (x - c y)^2 + B y^2 in
    # x = ln(width / w0), y = ln(d_r / d0). Held at y = 0 the loss crosses a rise of 1 at
    # x = 1 / sqrt(A); with y at its best for each x it rises by x^2 A B / (B + A c^2).
    d0, big_a, c, big_b = 3e-6, 1e4, 0.01, 1.0
    loss = lambda ell: big_b * (ell - math.log(d0)) ** 2  # noqa: E731
    laplace = (1e-7, 1e-7)
    held, _ = _profile(loss, d0, laplace, 1.0, ridge=c, depths=0)
    assert held == pytest.approx(0.3e-3 * math.expm1(1.0 / math.sqrt(big_a)) / 2.0, rel=1e-3)
    width_std, _ = _profile(loss, d0, laplace, 1.0, ridge=c)
    reach = math.sqrt((big_b + big_a * c**2) / (big_a * big_b))
    assert width_std == pytest.approx(0.3e-3 * math.expm1(reach) / PROFILE_SIGMAS, rel=1e-3)
    # Without a ridge the profile over d_r is the held one.
    assert _profile(loss, d0, laplace, 1.0)[0] == pytest.approx(
        _profile(loss, d0, laplace, 1.0, depths=0)[0], rel=1e-9
    )


def test_the_widths_profile_reads_d_r_up_to_twice_a_balls_reach_or_the_estimates_d_r():
    # Deeper than a ball reaches into the pit, d_r changes nothing (ball profile) or lifts the
    # ball off the race across the pit (flat): the profile's d_r stops at twice the reach,
    # unless the estimate itself lies deeper.
    rows = np.zeros((3, 2))
    reaches = np.array([0.5e-6, 2e-6, 1.0])  # the last: deeper than the box
    fractions, grid = profile_depth_rows(rows, BOUNDS, 9, reaches, 3e-6)
    lo, hi = BOUNDS.depth
    deepest = lo * (hi / lo) ** fractions[:, -1]
    np.testing.assert_allclose(deepest[:2], [3e-6, 4e-6], rtol=1e-9)
    assert deepest[2] == pytest.approx(lo * (hi / lo) ** (1.0 - PROFILE_EDGE))
    assert np.allclose(fractions[:, 0], PROFILE_EDGE) and grid.shape == (3, 9, 2)
    np.testing.assert_allclose(1.0 / (1.0 + np.exp(-grid[:, :, 1])), fractions, rtol=1e-12)


def test_profile_std_is_inf_where_the_loss_stays_within_its_noise_up_to_the_box_edge():
    # d_r past the depth a ball reaches: the loss curves near the estimate (a finite Laplace
    # std) but flattens out below the 2-std rise, so the recording does not bound d_r above.
    d0 = 7e-6
    flat = lambda ell: 0.5 * np.tanh((ell - math.log(d0)) / 0.05) ** 2  # noqa: E731
    width_std, depth_std = _profile(flat, d0, laplace=(1e-6, 0.1e-6), threshold=1.0)
    assert depth_std == math.inf
    # The width's parabola crosses the rise 1 % off: a finite std, half of that reach.
    assert width_std == pytest.approx(0.3e-3 * 0.01 / PROFILE_SIGMAS, rel=0.05)
    parts = {"laplace": (1e-6, 0.1e-6), "profile": (width_std, depth_std)}
    assert largest(parts) == (width_std, math.inf)
    # ... and the same through the compiled evaluation one row at a time (a single start).
    assert _profile(flat, d0, (1e-6, 0.1e-6), 1.0, n_starts=1)[1] == math.inf


def test_profile_std_covers_the_truth_where_the_laplace_std_does_not():
    # A sharp minimum on a shallow slope: the curvature at the estimate says d_r to 1 %, but
    # the loss stays within its 2-std rise out to +-50 % (a truth 30 % off is as good a fit).
    d0, truth, threshold = 3e-6, 3.9e-6, 1.0
    a, w, b = 0.5, 0.01, 0.5 / math.log(1.5) ** 2

    def loss(ell):
        x = ell - math.log(d0)
        return a * np.tanh(x / w) ** 2 + b * x**2

    laplace = d0 * PROFILE_SIGMAS * math.sqrt(threshold / 4.0) / math.sqrt(a / w**2 + b)
    assert abs(truth - d0) > 2 * laplace
    _, depth_std = _profile(loss, d0, (1e-6, laplace), threshold)
    assert abs(truth - d0) <= 2 * depth_std
    # The loss crosses its 2-std rise at d0 * 1.5; read between grid points, the reach errs
    # on the wide side.
    assert d0 * 0.5 / PROFILE_SIGMAS <= depth_std <= 1.4 * d0 * 0.5 / PROFILE_SIGMAS


def test_profile_reach_takes_the_farthest_point_within_the_rise():
    # A second valley as low as the estimate's, farther out, belongs to the interval too.
    offsets = np.array([0.1, 0.2, 0.4, 0.8, 1.6])
    rises = np.array([0.5, 4.0, 0.2, 9.0, 9.0])
    assert profile_reach(offsets, rises, 1.0) == pytest.approx(0.4)  # 0.8 rises 9x: no further
    rises[3] = 1.5  # a quadratic rise crosses 1 at 0.8 / sqrt(1.5)
    assert profile_reach(offsets, rises, 1.0) == pytest.approx(0.8 / math.sqrt(1.5))
    assert profile_reach(offsets, np.zeros(5), 1.0) == math.inf
    assert profile_std(2e-6, 0.1, math.inf) == math.inf
    assert profile_std(2e-6, 0.1, 0.2) == pytest.approx(2e-6 * math.expm1(0.2) / 2.0)


def _joint_jacobian(seed: int = 3, n_rec: int = 3, m: int = 40):
    """A joint Jacobian of `n_rec` recordings: each one's rows touch its own (width, d_r)
    columns and the two shared ones (the path's), the rest zero; residuals of unit scale."""
    rng = np.random.default_rng(seed)
    n = 2 * n_rec + 2
    J = np.zeros((n_rec * m, n))
    for k in range(n_rec):
        J[k * m : (k + 1) * m, 2 * k : 2 * k + 2] = rng.normal(size=(m, 2))
        J[k * m : (k + 1) * m, -2:] = rng.normal(size=(m, 2))
    r = rng.normal(size=n_rec * m)
    groups = [(slice(k * m, (k + 1) * m), [2 * k, 2 * k + 1]) for k in range(n_rec)]
    u = rng.normal(scale=0.5, size=n)
    return J, r, groups, u


def test_joint_laplace_std_is_the_marginal_with_the_shared_columns_uncertainty():
    J, r, groups, u = _joint_jacobian()
    std = joint_laplace_std(J, r, groups, u, BOUNDS)
    dp = dphysical_du
    for k, (rows, cols) in enumerate(groups):
        # Each recording's rows weighted by its own misfit: the full covariance's diagonal.
        m = rows.stop - rows.start
        s2 = np.sum(r[rows] ** 2) / (m - 2 - 2 * m / r.size)
        w = np.ones(r.size)
        for rows_j, _ in groups:
            mj = rows_j.stop - rows_j.start
            w[rows_j] = 1.0 / np.sqrt(np.sum(r[rows_j] ** 2) / (mj - 2 - 2 * mj / r.size))
        cov = np.linalg.inv((J * w[:, None]).T @ (J * w[:, None]))
        expected = np.sqrt(np.diag(cov)[cols]) * dp(u[cols], BOUNDS)[:, 1]
        np.testing.assert_allclose(std[k], expected, rtol=1e-9)
        # Wider than the std with the shared columns held (their uncertainty is in it).
        held = np.linalg.inv((J[rows][:, cols]).T @ J[rows][:, cols] / s2)
        assert np.all(std[k] > np.sqrt(np.diag(held)) * dp(u[cols], BOUNDS)[:, 1])


def test_joint_laplace_std_keeps_each_recordings_std_its_own():
    J, r, groups, u = _joint_jacobian()
    # A d_r the data do not determine (a zero column: beyond the ball's reach) is inf, its
    # width finite; a recording whose Jacobian is not finite leaves the others finite.
    J[groups[0][0], 1] = 0.0
    J[groups[2][0].start + 3, 4] = np.nan
    std = joint_laplace_std(J, r, groups, u, BOUNDS)
    assert math.isfinite(std[0][0]) and std[0][1] == math.inf
    assert all(math.isfinite(s) for s in std[1] + std[2])
    # A recording the model misfits (residuals 10x) gets the wider std, the others hardly move.
    r_misfit = r.copy()
    r_misfit[groups[1][0]] *= 10.0
    again = joint_laplace_std(J, r_misfit, groups, u, BOUNDS)
    assert again[1][0] > 5.0 * std[1][0]
    assert again[2][0] == pytest.approx(std[2][0], rel=0.2)


def test_ball_drop_has_a_finite_width_derivative_in_a_pit_wider_than_the_ball():
    # A ball deep inside a pit wider than itself rests on the floor: the drop's derivative in
    # width is 0 there, not NaN (a NaN there would make a joint fit's every std inf).
    offsets = jnp.linspace(-5e-3, 5e-3, 11)
    radius = 3.97e-3
    d = jax.jacfwd(lambda w: ball_drop(offsets, w, radius, 5e-6))(9.8e-3)
    assert np.all(np.isfinite(np.asarray(d)))
    assert float(ball_drop(jnp.zeros(()), 9.8e-3, radius, 5e-6)) == pytest.approx(radius)
