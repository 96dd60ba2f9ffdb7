"""The transfer path from the housing to the sensor: a modal filter outside the ODE, fitted with
the defect (`bearing_jax.identify.transfer_path`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.identify import Bounds, FitModel, IdentifyOptions, identify
from bearing_jax.identify import transfer_path as tp
from bearing_jax.identify.loss import LossWeights
from bearing_jax.identify.problem import Evaluator, simulate_features
from bearing_jax.identify.transfer_path import PathBox, TransferPath, TransferPathFit, apply_path

FS, RPM = 12_000.0, 1750.0


def _path(freqs, dampings, gains):
    return TransferPath(jnp.asarray(freqs), jnp.asarray(dampings), jnp.asarray(gains))


def test_one_mode_is_the_in_ode_resonator_on_a_light_mass():
    # The path is the resonator's equation of motion with the housing's motion given: for a
    # resonator light against the housing (no reaction on it) the two channels agree to the
    # solver's accuracy. Both start from rest at t = 0.
    defect = bj.OuterRaceDefect(width=0.5e-3, depth=5e-6)
    resonator = bj.Resonator(frequency_hz=3000.0, damping_ratio=0.05, mass=1e-3)
    run = dict(rpm=RPM, duration=0.1, fs=FS, settle=0.0)
    inside = bj.simulate(defect, params=bj.ModelParameters(resonator=resonator), **run).signal
    housing = bj.simulate(defect, **run).signal
    outside = apply_path(housing, FS, _path([3000.0], [0.05], [1.0]))
    err = np.linalg.norm(np.asarray(outside - inside)) / np.linalg.norm(np.asarray(inside))
    assert err < 5e-3


def test_path_response_and_filter():
    path = _path([2000.0, 4000.0], [0.02, 0.1], [1.0, 0.5])
    h = np.asarray(path.response(np.array([0.0, 2000.0])))
    # Static: every mode moves with its base; at the first resonance it rises by ~1 / (2 z).
    assert h[0] == pytest.approx(1.5)
    assert abs(h[1]) == pytest.approx(1 / (2 * 0.02), rel=0.05)
    # Causal up to band-limiting: the samples are read as a band-limited signal (the
    # simulator's output is anti-aliased), so a lone sample's response leaks before it as a
    # sinc does, a tiny share of its energy.
    x = jnp.zeros(512).at[100].set(1.0)
    y = np.asarray(apply_path(x, FS, path))
    assert np.sum(y[:100] ** 2) < 1e-2 * np.sum(y**2)
    # Linear: the response of a sum is the sum of the responses.
    x2 = jnp.zeros(512).at[300].set(-2.0)
    both = np.asarray(apply_path(x + x2, FS, path))
    np.testing.assert_allclose(both, y + np.asarray(apply_path(x2, FS, path)), atol=1e-12)


def test_unconstrained_round_trip_and_box():
    start = _path([3000.0, 1200.0], [0.05, 0.02], [1.0, 3.0])
    box = PathBox.around(start, FS)
    v = tp.path_to_unconstrained(start, box)
    assert v.shape == (TransferPathFit(2).n_params,) == (5,)
    back = tp.path_from_unconstrained(v, box)
    np.testing.assert_allclose(back.frequencies_hz, start.frequencies_hz, rtol=1e-9)
    np.testing.assert_allclose(back.damping_ratios, start.damping_ratios, rtol=1e-9)
    np.testing.assert_allclose(back.gains, start.gains, rtol=1e-9)
    # Any u stays inside the box: below Nyquist, positive damping.
    far = tp.path_from_unconstrained(jnp.full(5, 50.0), box)
    assert np.all(np.asarray(far.frequencies_hz) <= 0.49 * FS)
    with pytest.raises(ValueError, match="start"):
        TransferPathFit(1, fixed=True)
    with pytest.raises(ValueError, match="modes"):
        TransferPathFit(2, start=_path([3000.0], [0.05], [1.0]))


def test_start_reads_the_modes_from_the_recordings_psd():
    # White noise through two known modes: the start finds their frequencies and dampings.
    rng = np.random.default_rng(0)
    x = rng.standard_normal(int(4 * FS))
    truth = _path([1500.0, 3800.0], [0.02, 0.03], [1.0, 1.0])
    y = np.asarray(apply_path(jnp.asarray(x), FS, truth))
    start = tp.path_start(y, FS, 2, band_lo_hz=400.0)
    order = np.argsort(np.asarray(start.frequencies_hz))
    np.testing.assert_allclose(np.asarray(start.frequencies_hz)[order], [1500, 3800], rtol=0.02)
    z = np.asarray(start.damping_ratios)[order]
    assert np.all((z > 0.5 * np.array([0.02, 0.03])) & (z < 2 * np.array([0.02, 0.03])))
    assert tp.path_start(np.asarray(x), FS, 3, band_lo_hz=400.0).n_modes == 3


@pytest.mark.parametrize("mode_hz", [4200.0, 2200.0])
def test_path_start_of_a_noisy_model_recording_is_its_mode(mode_hz):
    # A model recording (0.5 mm outer race, 20 dB) through one mode. Its PSD over the model
    # housing's, read over the whole band, peaks where the housing's deep spectral nulls are
    # filled by the recording's noise; read where the housing has power, at the mode. The
    # evaluator keeps the reading whose loss is lower: the mode's.
    path = _path([mode_hz], [0.04], [1.0])
    housing = bj.simulate(bj.OuterRaceDefect(0.5e-3, 3e-6), rpm=RPM, duration=0.25, fs=FS)
    y = np.asarray(bj.add_sensor_noise(apply_path(housing.signal, FS, path), snr_db=20.0, seed=1))
    options = IdentifyOptions(transfer_path=TransferPathFit(1), n_starts=1, sim_duration=0.1)
    bounds = bj.identify.Bounds.for_bearing("6205", "outer")
    evaluator = Evaluator.create(
        y, FS, RPM, "outer", "6205", None, bounds, bj.identify.LossWeights(), options, None
    )
    start = evaluator.path_start()
    assert float(start.frequencies_hz[0]) == pytest.approx(mode_hz, rel=0.03)


def test_direct_path_can_be_flat_and_fits_every_gain():
    # A direct term with modes of the least gain: the sensor reads the housing as it is, to
    # within a tenth even at a lightly damped mode's resonance.
    box = PathBox.around(
        TransferPath(jnp.asarray([1500.0, 3800.0]), jnp.asarray([0.02, 0.03]),
                     jnp.asarray([0.1, 0.2]), 1.0),
        FS,
    )  # fmt: skip
    assert box.direct and TransferPathFit(2, direct=True).n_params == 6
    v = jnp.asarray([0.0, 0.0, -8.0, -8.0, -8.0, -8.0])  # near the least damping and gains
    flat = tp.path_from_unconstrained(v, box)
    h = np.abs(np.asarray(flat.response(np.linspace(0.0, 0.45 * FS, 400))))
    assert np.all(np.abs(h - 1.0) < 0.12)
    assert flat.describe().startswith("direct; ")
    start = tp.path_to_unconstrained(flat, box)
    np.testing.assert_allclose(
        tp.path_from_unconstrained(start, box).gains, flat.gains, rtol=1e-6
    )  # fmt: skip
    # The start reads each mode's gain against the direct term: white noise through the
    # direct path and one mode of gain 0.5 at 2 % damping (a peak of 25 above the floor).
    rng = np.random.default_rng(1)
    truth = TransferPath(jnp.asarray([2500.0]), jnp.asarray([0.02]), jnp.asarray([0.5]), 1.0)
    y = np.asarray(apply_path(jnp.asarray(rng.standard_normal(int(4 * FS))), FS, truth))
    read = tp.path_start(y, FS, 1, band_lo_hz=400.0, direct=True)
    assert float(read.direct) == 1.0
    assert float(read.frequencies_hz[0]) == pytest.approx(2500.0, rel=0.02)
    assert float(read.gains[0]) == pytest.approx(0.5, rel=0.5)
    with pytest.raises(ValueError, match="direct"):
        TransferPathFit(1, start=truth)


@pytest.fixture(scope="module")
def resonant_recording():
    """0.3 s at 12 kHz of an outer-race defect seen through a 4.2 kHz resonator the fit is
    not told (a light one: the path is then exactly a mode)."""
    resonator = bj.Resonator(frequency_hz=4200.0, damping_ratio=0.04, mass=0.01)
    defect = bj.OuterRaceDefect(width=0.6e-3, depth=4e-6)
    params = bj.ModelParameters(resonator=resonator)
    return np.asarray(bj.simulate(defect, rpm=RPM, duration=0.3, fs=FS, params=params).signal)


@pytest.mark.parametrize("direct", [False, True], ids=["modes", "direct"])
def test_jacobian_of_every_parameter_matches_finite_differences(resonant_recording, direct):
    # Width, d_r and the speed through the solver, the path's frequencies, dampings and
    # gains (the second alone, or with a direct term every one) through the filter: every
    # column against central differences.
    fit = TransferPathFit(2, direct=direct)
    options = IdentifyOptions(transfer_path=fit, sim_duration=0.05, settle=0.02, step_deg=0.02)
    bounds = bj.identify.Bounds.for_bearing("6205", "outer", rpm_tolerance=0.01)
    evaluator = Evaluator.create(
        resonant_recording, FS, RPM, "outer", "6205", None, bounds,
        bj.identify.LossWeights(), options, None,
    )  # fmt: skip
    u = jnp.asarray(
        evaluator.with_path(
            bj.identify.parameters.to_unconstrained(0.6e-3, 4e-6, bounds, RPM * 1.002, RPM)
        )[0]
    )
    assert u.shape == (3 + fit.n_params,)
    assert fit.n_params == (6 if direct else 5)
    sim = simulate_features(u, evaluator.problem)
    h = 1e-4
    rows = jnp.concatenate([u + h * jnp.eye(u.size), u - h * jnp.eye(u.size)])
    feats = jax.vmap(evaluator.problem.simulated_features)(rows)
    for name in ("bands", "raw_lines", "envelope_lines"):
        f = np.asarray(getattr(feats, name))
        fd = (f[: u.size] - f[u.size :]).T / (2 * h)
        jac = np.asarray(getattr(sim.jacobian, name))
        scale = np.abs(np.asarray(getattr(sim.features, name)))[:, None] + 1e-12
        # Relative to each feature's size, on the features that carry the fit.
        big = scale[:, 0] > 1e-3 * scale.max()
        rel_jac, rel_fd = (jac / scale)[big], (fd / scale)[big]
        others = [0, 1, *range(3, u.size)]
        np.testing.assert_allclose(rel_jac[:, others], rel_fd[:, others], atol=2e-3)
        # The speed's column: the raw lines are read in bins near k times the fault
        # frequency, which moves with the speed, so it agrees to a few per cent only.
        np.testing.assert_allclose(rel_jac[:, 2], rel_fd[:, 2], atol=5e-2)


def test_rig_model_fits_its_transfer_path_and_carries_no_resonance():
    rig = FitModel.rig()
    assert rig.params is None and rig.resonator is None
    assert rig.path == TransferPathFit(1) and rig.options().transfer_path == TransferPathFit(1)
    assert "1-mode transfer path fitted" in rig.description()


def test_identify_fits_a_resonance_it_is_not_told(resonant_recording, tmp_path):
    # The fit starts the path at the recording's PSD peak and keeps it on the 4.2 kHz mode
    # while it fits the defect; the result and the CLI's JSON carry the fitted path.
    settings = dict(
        n_starts=2, max_iterations=3, interval_scan=0, width_grid=None, sim_duration=0.1
    )
    fit = identify(
        resonant_recording, FS, RPM, fault="outer",
        options=IdentifyOptions(transfer_path=TransferPathFit(1), **settings),
    )  # fmt: skip
    assert float(fit.path.frequencies_hz[0]) == pytest.approx(4200.0, rel=0.03)
    assert fit.history[-1] <= fit.history[0]
    assert "transfer_path" in fit.as_dict()
    # The figure shows every fitted feature group beside the recording's, with its part of the
    # loss, and the path.
    from bearing_jax.plot.identify import plot_identification

    fig = plot_identification(fit, tmp_path / "fit.png")
    titles = [ax.get_title() for ax in fig.axes]
    assert any(t.startswith("Raw-spectrum lines (loss ") for t in titles)
    assert any(t.startswith("Spectrum shape (loss ") and "kHz" in t for t in titles)
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_a_misfit_behind_one_reading_of_the_paths_start_is_fitted_behind_the_other():
    # A 1.13 mm inner-race spall behind a 3.67 kHz resonator the fit is not told, at 3 dB
    # (identify/coverage.py's 12 kHz case 17): the loss at the default defect start prefers
    # the path read over the housing's strong band, and the fit behind it ends in another
    # valley (+158 %, loss 29); behind the whole band's reading the width comes out within 10 %.
    # The width grid is off, as it was where this was measured: its starts are not the point.
    width, depth, rpm = 1.1309858e-3, 48.97e-6, 1707.1210
    resonator = bj.Resonator(frequency_hz=3672.843, damping_ratio=0.045342)
    defect = bj.InnerRaceDefect(width, depth, profile="ball")
    params = bj.ModelParameters(resonator=resonator)
    x = bj.simulate(defect, rpm=rpm, duration=0.5, fs=FS, params=params).signal
    x = np.asarray(bj.add_sensor_noise(x, snr_db=3.0, seed=1696939117))
    options = IdentifyOptions(
        sim_duration=5 * 60.0 / rpm,
        profile="ball",
        interval_scan=4,
        width_grid=None,
        transfer_path=TransferPathFit(1),
    )
    bounds = Bounds.for_bearing("6205", "inner")
    evaluator = Evaluator.create(
        x, FS, rpm, "inner", "6205", bj.ModelParameters(), bounds, LossWeights(), options, None
    )
    assert len(evaluator.other_path_starts) == 1
    fit = identify(x, FS, rpm, fault="inner", options=options)
    assert fit.refined_starts >= 1
    assert fit.width == pytest.approx(width, rel=0.1)
