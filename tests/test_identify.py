"""Defect-size identification: features, loss, parameterisation, fit, CLI."""

import dataclasses
import functools
import importlib
import json
import math
import threading

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.antialias import DEFAULT_OVERSAMPLE
from bearing_jax.cli import main
from bearing_jax.identify import (
    FIT_MODELS,
    Adam,
    Bounds,
    FeatureSpec,
    FitModel,
    Identification,
    IdentifyOptions,
    LevenbergMarquardt,
    LossWeights,
    choose_fit_model,
    expected_features,
    features,
    identify,
    linearised_estimate,
    residuals,
)
from bearing_jax.identify import fit as fit_module
from bearing_jax.identify import problem as problem_module
from bearing_jax.identify.features import (
    line_frequency_scale,
    recording_features,
    segment_starts,
)
from bearing_jax.identify.fit import needs_refining
from bearing_jax.identify.loss import FLOOR, MODEL_TOLERANCE
from bearing_jax.identify.options import FIT_STEP_DEG
from bearing_jax.identify.parameters import to_physical, to_unconstrained
from bearing_jax.identify.result import MISFIT_LOSS
from bearing_jax.identify.uncertainty import BootstrapStd, LaplaceStd, ProfileStd, laplace_std
from bearing_jax.simulate import solver_step

FS, RPM = 12_000.0, 1750.0
G = bj.bearing("6205")
SPEC = FeatureSpec(fault="outer")
TRUE_WIDTH, TRUE_DEPTH = 0.42e-3, 2.2e-6
# The JSON of `bearing-jax identify`: exactly these keys, which scripts read.
IDENTIFY_KEYS = (
    "width_mm",
    "depth_um",
    "width_std_mm",
    "depth_std_um",
    "std_method",
    "rpm",
    "loss",
    "converged",
    "iterations",
    "refined_starts",
    "seconds",
)


@pytest.fixture(scope="module")
def recording():
    sim = bj.simulate(bj.OuterRaceDefect(TRUE_WIDTH, TRUE_DEPTH), rpm=RPM, duration=1.0, fs=FS)
    return np.asarray(sim.signal)


@pytest.fixture(scope="module")
def model_features():
    sim = bj.simulate(
        bj.OuterRaceDefect(TRUE_WIDTH, TRUE_DEPTH), rpm=RPM, duration=0.2, fs=FS, settle=0.05
    )
    return features(sim.signal, FS, RPM, G, SPEC)


def test_features_are_powers_so_the_loss_ignores_the_gain(recording, model_features):
    base = features(recording, FS, RPM, G, SPEC)
    scaled = features(7.0 * recording, FS, RPM, G, SPEC)
    for a, b in zip(base.fitted(), scaled.fitted(), strict=True):
        np.testing.assert_allclose(np.asarray(b), 49.0 * np.asarray(a), rtol=1e-9)
    r1 = residuals(base, model_features, LossWeights())
    r2 = residuals(scaled, model_features, LossWeights())
    assert float(r2.loss) == pytest.approx(float(r1.loss), rel=1e-6)
    assert float(r2.gain) == pytest.approx(49.0 * float(r1.gain), rel=1e-6)
    # The short noise-free simulation matches the long recording at the truth, gain ~ 1.
    assert float(r1.gain) == pytest.approx(1.0, rel=0.02)
    assert float(r1.loss) < 1.0


def test_segment_starts_cover_the_recording():
    starts = segment_starts(1000, 300)
    np.testing.assert_array_equal(starts, [0, 150, 300, 450, 600, 700])
    with pytest.raises(ValueError):
        segment_starts(100, 300)


def test_recording_read_through_the_model_window_matches_at_the_truth(recording, model_features):
    # The 1 s recording read in 0.2 s windows (as the fit simulates) matches the model at the
    # truth far better than its whole-length spectrum, whose resolution differs; and a wrong
    # d_r still costs clearly more.
    window = int(0.2 * FS)
    averaged = recording_features(recording, FS, RPM, G, SPEC, window)
    whole = features(recording, FS, RPM, G, SPEC)
    at_truth = float(residuals(averaged, model_features, LossWeights()).loss)
    assert at_truth < 1e-3
    assert at_truth < 0.01 * float(residuals(whole, model_features, LossWeights()).loss)
    sim = bj.simulate(
        bj.OuterRaceDefect(TRUE_WIDTH, 1.2 * TRUE_DEPTH), rpm=RPM, duration=0.2, fs=FS, settle=0.05
    )
    deeper = residuals(averaged, features(sim.signal, FS, RPM, G, SPEC), LossWeights())
    assert float(deeper.loss) > 100 * at_truth


def test_warnings_flag_a_misfit_a_loose_depth_and_an_estimate_on_the_edge():
    def result(depth_std, at_bound=(False, False), loss=1.0):
        return Identification(
            width=3e-4, depth=2e-6, width_std=1e-6, depth_std=depth_std, rpm=1750.0,
            loss=loss, history=np.ones(2), converged=True, iterations=3, seconds=1.0,
            gain=1.0, noise=0.0, envelope_gain=1.0, recorded=None, simulated=None,
            at_bound=at_bound,
        )  # fmt: skip

    assert result(0.2e-6).warnings() == []
    (loose,) = result(0.8e-6).warnings()
    assert "+-40 %" in loose and "longer recording" in loose
    (edge,) = result(0.8e-6, (False, True)).warnings()
    assert "edge" in edge
    (undetermined,) = result(math.inf).warnings()
    assert "not determined" in undetermined
    # A misfit (a real rig's loss) is said first, and no longer blamed on the noise.
    warnings = result(0.8e-6, loss=1700.0).warnings()
    assert "does not reproduce" in warnings[0]
    assert not any("longer recording" in w for w in warnings)


def test_laplace_std_reports_an_undetermined_parameter_as_inf():
    rng = np.random.default_rng(1)
    J = np.column_stack([rng.normal(size=50), np.zeros(50)])  # d_r has no effect
    r = 0.1 * rng.normal(size=50)
    width_std, depth_std = laplace_std(J, r, np.zeros(2), Bounds())
    assert np.isfinite(width_std) and width_std > 0 and depth_std == np.inf
    # Determined: both finite, and the width's matches the plain inverse.
    J[:, 1] = rng.normal(size=50)
    width_std, depth_std = laplace_std(J, r, np.zeros(2), Bounds())
    s2 = max(float(r @ r) / 48, 1 / 50)
    lo, hi = Bounds().width
    dp = np.sqrt(lo * hi) * np.log(hi / lo) * 0.25  # at u = 0: sigmoid 1/2
    expected = np.sqrt(np.linalg.inv(J.T @ J)[0, 0] * s2) * dp
    assert width_std == pytest.approx(expected, rel=1e-9) and np.isfinite(depth_std)


def test_fit_methods_by_name_and_levenberg_marquardt_damping():
    assert IdentifyOptions().method == LevenbergMarquardt()
    assert IdentifyOptions(method="adam").method == Adam()
    assert IdentifyOptions(method=Adam(learning_rate=0.05)).method.learning_rate == 0.05
    with pytest.raises(ValueError, match="method"):
        IdentifyOptions(method="newton")
    # A rejected trial raises the damping (a shorter, more gradient-like step), a kept one
    # lowers it to a floor; past `max_damping` the fit gives up.
    lm = LevenbergMarquardt(initial_damping=1e-2, increase=4.0, decrease=3.0, max_damping=1.0)
    assert lm.rejected(lm.init()) == (pytest.approx(4e-2), False)
    assert lm.rejected(0.5)[1] is True
    assert lm.accepted(lm.min_damping) == lm.min_damping
    assert lm.keeps(1.0, 2.0) and not lm.keeps(2.0, 2.0) and Adam().keeps(2.0, 1.0)
    # Undamped, the LM direction is the Gauss-Newton step.
    J, r = np.array([[2.0, 0.0], [0.0, 4.0], [1.0, 1.0]]), np.array([1.0, 2.0, 3.0])
    step = LevenbergMarquardt(regularisation=0.0).direction(J, r, 0.0)
    np.testing.assert_allclose(step, np.linalg.lstsq(J, r, rcond=None)[0], rtol=1e-12)
    # Damped, every parameter's step shrinks, one the residuals barely see too (a sigmoid at
    # its box's edge): its step would otherwise take the whole trust radius at any damping.
    J = np.array([[1.0, 1e-7], [0.5, 2e-7], [0.0, 1e-7]])
    lm = LevenbergMarquardt()
    for damping in (1e2, 1e4, 1e6):
        step = lm.direction(J, r, damping)
        bound = 10.0 / damping * np.max(np.abs(J.T @ r)) / np.max(J.T @ J)
        assert np.all(np.abs(step) < bound)


def test_fit_models_the_cli_names():
    # The rig model: ball profile, a fitted one-mode transfer path (no rig's resonance), the
    # interval prior; the CWRU model: the same with the CWRU drive end's 3.5 kHz resonator in
    # place of the path; the simulator model: the paper's flat defect and nothing else.
    rig, cwru, simulator = FIT_MODELS["rig"], FIT_MODELS["cwru"], FIT_MODELS["simulator"]
    assert (rig.profile, rig.interval_prior) == ("ball", True)
    assert rig.params is None and rig.path.n_modes == 1 and not rig.path.fixed
    assert (cwru.profile, cwru.interval_prior, cwru.path) == ("ball", True, None)
    assert float(cwru.resonator.frequency_hz) == 3500.0
    assert simulator == FitModel() and simulator.resonator is None and simulator.path is None
    options = rig.options(n_starts=2, max_iterations=4)
    assert (options.profile, options.interval_prior, options.n_starts) == ("ball", True, 2)
    assert rig.options(profile="flat").profile == "flat"
    assert choose_fit_model("auto", catalog_record=True) == ("cwru", cwru)
    assert choose_fit_model("auto", catalog_record=False) == ("simulator", simulator)
    assert choose_fit_model("rig", catalog_record=False) == ("rig", rig)
    with pytest.raises(ValueError, match="model"):
        choose_fit_model("paper", catalog_record=False)
    assert rig.description() == (
        "ball profile, 1-mode transfer path fitted, entry-exit interval prior"
    )
    assert cwru.description() == (
        "ball profile, 3.5 kHz housing resonator, entry-exit interval prior"
    )


def test_a_fit_model_given_whole_sets_what_it_fits_and_fills_what_is_not_given():
    # `identify(model=...)`: the model's parameters, search box and loss weights where none
    # are given, and the options' profile, interval prior and path from the model (the
    # options keep the budget); what is given explicitly stays.
    jittery = dataclasses.replace(FIT_MODELS["cwru"], jitter=True, raw_coherence=True)
    options = IdentifyOptions(n_starts=2, max_iterations=4, profile="flat")
    params, bounds, weights, settled = jittery.settle("6205", "inner", None, None, None, options)
    assert params is jittery.params
    assert bounds == jittery.bounds("6205", "inner") and bounds.jitter is not None
    assert weights == LossWeights(raw_coherence="fitted")
    assert settled == jittery.options(n_starts=2, max_iterations=4)
    assert not settled.coherent_raw_lines and settled.profile == "ball"
    mine = Bounds.for_bearing("6205", "inner", rpm_tolerance=0.01)
    assert jittery.settle("6205", "inner", None, mine, LossWeights(), None)[1:3] == (
        mine, LossWeights(),
    )  # fmt: skip
    rig = FIT_MODELS["rig"].settle("6203", "outer", None, None, None, None)
    assert rig[3] == FIT_MODELS["rig"].options() and rig[1] == Bounds.for_bearing("6203", "outer")


def test_identify_with_a_fit_model_is_identify_with_its_parts(recording):
    # Through one Gauss-Newton step (`linearised_estimate`: identify's settings, one
    # evaluation), the simulator model given whole equals its parts given one by one.
    at = dict(fault="outer", width=3e-4, depth=2e-6)
    options = IdentifyOptions(n_starts=1)
    whole = linearised_estimate(recording, FS, RPM, model=FitModel.simulator(), **at)
    parts = linearised_estimate(recording, FS, RPM, options=options, **at)
    assert float(whole.width) == float(parts.width) and float(whole.depth) == float(parts.depth)


def test_linearised_estimate_takes_identify_settings_only(recording):
    with pytest.raises(TypeError, match="starts"):
        linearised_estimate(recording, FS, RPM, fault="outer", width=3e-4, depth=2e-6, starts=3)


def test_closed_form_noise_level(recording, model_features):
    sigma = 2.0  # m/s^2 of white sensor noise
    noisy = recording + np.random.default_rng(0).normal(0.0, sigma, recording.size)
    r = residuals(features(noisy, FS, RPM, G, SPEC), model_features, LossWeights())
    assert float(r.noise) == pytest.approx(2 * sigma**2 / FS, rel=0.1)  # one-sided PSD
    assert float(r.gain) == pytest.approx(1.0, rel=0.1)


def test_errors_at_the_prediction_remove_the_self_weighting_bias(model_features):
    """Band powers that scatter (Gamma, 30 % relative error) about 3 times the model's: with
    each error taken at its recorded value the fitted gain comes out low (a band that noise
    pushed down weighs more); taken at the prediction (`expected_features`, as `identify`
    takes them) it is unbiased."""
    weights = LossWeights(raw_lines=0.0, envelope_lines=0.0)
    relative, gain = 0.3, 3.0

    @jax.jit
    def gains(bands):
        rec = eqx.tree_at(
            lambda f: (f.bands, f.bands_sigma), model_features, (bands, relative * bands)
        )
        first = residuals(rec, model_features, weights)
        reference = expected_features(rec, model_features, first.gain, first.noise)
        return first.gain, residuals(rec, model_features, weights, reference).gain

    rng = np.random.default_rng(0)
    shape, model = 1.0 / relative**2, np.asarray(model_features.bands)
    draws = [
        gains(jnp.asarray(gain * model * rng.gamma(shape, 1.0 / shape, model.shape)))
        for _ in range(400)
    ]
    at_recorded, at_prediction = np.mean(np.asarray(draws), axis=0) / gain
    assert at_recorded < 0.9  # measured 0.84
    assert abs(at_prediction - 1.0) < 0.02  # measured 0.997 +- 0.004


def test_fit_step_reads_the_features_of_the_papers_step(model_features):
    # The fit's solver step takes 3 RK4 steps per internal sample at 12 kHz and 1750 rpm
    # (the paper's 0.01 deg takes 22), and its features are the paper step's to a small
    # fraction of the error the loss divides each residual by (2 % of the feature, floored
    # at 1e-3 of the group's mean).
    n_sub = IdentifyOptions().substeps(RPM, FS)
    assert n_sub == 3 and IdentifyOptions(step_deg=0.01).substeps(RPM, FS) == 22
    step = 6.0 * RPM / (DEFAULT_OVERSAMPLE * FS * n_sub)
    assert solver_step(RPM, FS, step, DEFAULT_OVERSAMPLE)[0] == n_sub
    defect = bj.OuterRaceDefect(TRUE_WIDTH, TRUE_DEPTH)
    sim = bj.simulate(defect, rpm=RPM, duration=0.2, fs=FS, settle=0.05, step_deg=step)
    coarse = features(sim.signal, FS, RPM, G, SPEC)
    for fit, paper in zip(coarse.fitted(), model_features.fitted(), strict=True):
        fit, paper = np.asarray(fit), np.asarray(paper)
        error = np.hypot(MODEL_TOLERANCE * paper, FLOOR * np.mean(np.abs(paper)))
        assert np.max(np.abs(fit - paper) / error) < 0.01


def test_wrong_width_costs_more(recording, model_features):
    rec = features(recording, FS, RPM, G, SPEC)
    sim = bj.simulate(
        bj.OuterRaceDefect(0.3e-3, TRUE_DEPTH), rpm=RPM, duration=0.2, fs=FS, settle=0.05
    )
    wrong = residuals(rec, features(sim.signal, FS, RPM, G, SPEC), LossWeights())
    right = residuals(rec, model_features, LossWeights())
    assert float(wrong.loss) > 10 * float(right.loss)


def test_features_are_differentiable_through_the_solver():
    def f(width):
        sim = bj.simulate(bj.OuterRaceDefect(width, 3e-6), rpm=RPM, duration=0.05, fs=FS)
        return jnp.sum(features(sim.signal, FS, RPM, G, SPEC).bands)

    g = jax.jacfwd(f)(0.356e-3)
    assert np.isfinite(float(g)) and float(g) != 0.0


def test_bounded_parameterisation_round_trip():
    b = Bounds(rpm_tolerance=0.01)
    u = to_unconstrained(0.356e-3, 3e-6, b, rpm=1760.0, nominal_rpm=1750.0)
    p = to_physical(u, b, 1750.0)
    assert float(p.width) == pytest.approx(0.356e-3, rel=1e-9)
    assert float(p.depth) == pytest.approx(3e-6, rel=1e-9)
    assert float(p.rpm) == pytest.approx(1760.0, rel=1e-9)
    far = to_physical(jnp.array([50.0, -50.0, 50.0]), b, 1750.0)
    assert b.width[0] <= float(far.width) <= b.width[1]
    assert b.depth[0] <= float(far.depth) <= b.depth[1]
    assert float(far.rpm) <= 1750.0 * 1.01 + 1e-9
    with pytest.raises(ValueError, match="bounds"):
        Bounds(width=(1e-3, 1e-4))


def test_identify_recovers_width_and_depth_from_the_default_start(recording):
    reports = []
    result = identify(
        recording, FS, RPM, fault="outer", options=IdentifyOptions(n_starts=3),
        progress=lambda *report: reports.append(report),
    )  # fmt: skip
    assert result.converged
    assert abs(result.width / TRUE_WIDTH - 1) < 0.05
    assert abs(result.depth / TRUE_DEPTH - 1) < 0.10
    assert result.history[-1] <= result.history[0]
    assert 0 < result.width_std < 0.1 * result.width
    assert set(result.as_dict()) == set(IDENTIFY_KEYS)
    # A fit that ends below the misfit level runs from one start only.
    assert result.refined_starts == 0 and result.as_dict()["refined_starts"] == 0
    assert [i for i, _ in reports].count(0) == 1


def test_a_fit_whose_best_ranked_start_is_in_another_valley_is_refined(recording, monkeypatch):
    # The starts ranked worst first: the best-ranked is then the one at 2.5 mm, whose fit ends
    # in another valley, above the misfit level; the next-ranked start outside its
    # neighbourhood (0.29 mm) ends at the truth, and the fit keeps it.
    ranked = fit_module._start_losses
    monkeypatch.setattr(fit_module, "_start_losses", lambda ev, starts: -ranked(ev, starts))
    quick = dict(n_starts=3, interval_scan=0, width_grid=None, max_iterations=8)
    stuck = identify(
        recording, FS, RPM, fault="outer", options=IdentifyOptions(**quick, refine_starts=0)
    )
    assert stuck.loss > MISFIT_LOSS and abs(stuck.width / TRUE_WIDTH - 1) > 0.5
    assert stuck.refined_starts == 0
    reports = []
    fit = identify(
        recording, FS, RPM, fault="outer", options=IdentifyOptions(**quick),
        progress=lambda *report: reports.append(report),
    )  # fmt: skip
    assert fit.refined_starts == 1 and [i for i, _ in reports].count(0) == 2
    assert fit.loss < MISFIT_LOSS and abs(fit.width / TRUE_WIDTH - 1) < 0.02
    assert fit.as_dict()["refined_starts"] == 1


def test_refine_fits_the_width_grids_best_besides_the_recordings_own_starts(monkeypatch):
    # Three of the recording's own starts and three of the width grid, which rank better: the
    # first fit started from the own best (0.3 mm); the further fits take refine_starts (2) of
    # the own in rank order, then the grid's best; without the grid, the own alone.
    from types import SimpleNamespace

    b = Bounds.for_bearing("6205", "outer")
    evaluator = SimpleNamespace(problem=SimpleNamespace(bounds=b, rpm=RPM))

    def rows(widths_mm):
        return np.stack([fit_module.unconstrained(w * 1e-3, 3e-6, b, RPM) for w in widths_mm])

    own, own_losses = rows([0.3, 0.6, 2.0]), np.array([50.0, 60.0, 70.0])
    grid = (rows([5.0, 3.0, 8.0]), np.array([20.0, 10.0, 30.0]))
    read = []
    monkeypatch.setattr(fit_module, "width_grid", lambda ev, options: read.append(1) or grid)
    fitted = []

    def stays(ev, u, options, progress):  # every fit ends where it starts, a misfit
        fitted.append(round(fit_module._width(ev, u) * 1e3, 3))
        return u, SimpleNamespace(residuals=np.ones(8)), [2 * MISFIT_LOSS], True

    monkeypatch.setattr(fit_module, "_minimise", stays)
    first = stays(evaluator, own[0], None, None)
    for options, expected in (
        (IdentifyOptions(refine_starts=2), [0.6, 2.0, 3.0]),
        (IdentifyOptions(refine_starts=2, width_grid=None), [0.6, 2.0]),
    ):
        fitted.clear()
        _, refined = fit_module.refine(evaluator, own, own_losses, first, options)
        assert refined == len(expected) and fitted == expected
    # A fit that ends below the misfit level reads no grid and fits no further start.
    read.clear()
    done = (own[0], SimpleNamespace(residuals=np.ones(8)), [0.5 * MISFIT_LOSS], True)
    assert fit_module.refine(evaluator, own, own_losses, done, IdentifyOptions())[1] == 0
    assert not read


def test_only_a_fit_far_above_the_misfit_level_and_its_sets_median_is_refined():
    # Alone, a fit above the misfit level may sit in another valley; in a set (the median of
    # its fits alone), only where it ends far above the rest: a rig the model reproduces to a
    # common misfit (every loss above MISFIT_LOSS, as on CWRU records) refines none of them.
    assert not needs_refining(0.5) and needs_refining(2 * MISFIT_LOSS)
    alone = [20.5, 27.4, 34.5, 36.0, 38.5, 38.9, 42.0, 44.9, 46.5, 277.5, 278.4, 440.7]
    median = float(np.median(alone))
    assert [k for k, loss in enumerate(alone) if needs_refining(loss, median)] == [9, 10, 11]
    cwru = [1500.0, 1765.0, 2200.0, 3000.0]
    assert not any(needs_refining(loss, float(np.median(cwru))) for loss in cwru)
    assert needs_refining(math.inf, 3.0) and not needs_refining(math.nan)


def test_bootstrap_std_of_a_fit_is_never_below_its_laplace_std(recording):
    # The bootstrap reads noise redraws of the fitted model at the recording's own noise level,
    # each by one Gauss-Newton step: a spread that includes the noise's bias, floored at the
    # curvature's std; the result says which std it reports.
    noisy = np.asarray(bj.add_sensor_noise(recording, snr_db=10.0, seed=5))
    options = IdentifyOptions(n_starts=1, max_iterations=2, std=BootstrapStd(draws=3, seed=1))
    fit = identify(noisy, FS, RPM, fault="outer", options=options)
    assert fit.std_method == "bootstrap" and fit.as_dict()["std_method"] == "bootstrap"
    assert np.all(np.isfinite(fit.laplace_std)) and np.all(np.asarray(fit.laplace_std) > 0)
    assert fit.width_std >= fit.laplace_std[0] and fit.depth_std >= fit.laplace_std[1]
    assert np.isfinite(fit.width_std) and np.isfinite(fit.depth_std)


def test_identify_compiles_once_for_recordings_of_one_shape(recording, monkeypatch):
    # A recording of the same length at another speed (same solver sub-step count) reuses the
    # compiled evaluation: the simulator is not traced again. The first fit traces it twice,
    # in the threads that compile its programs while the recording is read: once for the
    # Jacobian program, once for the forward program that ranks the starts (no batched
    # program of their own).
    traces, original = [], problem_module.simulate

    def counted(*args, **kwargs):
        traces.append(threading.current_thread().name)
        return original(*args, **kwargs)

    monkeypatch.setattr(problem_module, "simulate", counted)
    jax.clear_caches()
    other = bj.simulate(bj.OuterRaceDefect(0.3e-3, 3e-6), rpm=1740.0, duration=1.0, fs=FS)
    quick = IdentifyOptions(n_starts=3, max_iterations=2, interval_scan=0, width_grid=None)
    first = identify(recording, FS, RPM, fault="outer", options=quick)
    n_first = len(traces)
    assert n_first == 2
    assert all(name.startswith("bearing-jax-compile") for name in traces)
    second = identify(np.asarray(other.signal), FS, 1740.0, fault="outer", options=quick)
    assert len(traces) == n_first and second.iterations >= 1
    # Reused, the compiled evaluation gives the first recording's fit back to the last bit.
    again = identify(recording, FS, RPM, fault="outer", options=quick)
    assert len(traces) == n_first
    assert (again.width, again.depth, again.loss) == (first.width, first.depth, first.loss)


def test_fit_programs_run_at_top_level_and_inside_a_callers_jit():
    # The fit's programs carry compile options of their own, which JAX takes for a whole
    # program only: inside a caller's jit, grad or vmap they are part of the caller's program.
    program = problem_module.fit_jit(lambda x, scale: jnp.sin(x) * scale)
    x = jnp.linspace(0.0, 1.0, 5)
    alone = program(x, 2.0)
    nested = jax.jit(lambda y: program(y, 2.0))(x)
    grad = jax.grad(lambda y: jnp.sum(program(y, 2.0)))(x)
    assert np.array_equal(alone, nested)
    np.testing.assert_allclose(grad, 2.0 * np.cos(np.asarray(x)), rtol=1e-12)
    assert np.array_equal(program.lower(x, 2.0).compile()(x, 2.0), alone)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fault="ball"), "fault"),
        (dict(fault="outer", rpm=-1.0), "rpm"),
    ],
)
def test_identify_bad_arguments(recording, kwargs, match):
    kw = dict(rpm=RPM)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=match):
        identify(recording, FS, kw.pop("rpm"), **kw)


def test_identify_refuses_short_or_broken_recordings(recording):
    with pytest.raises(ValueError, match="periods"):
        identify(recording[:1000], FS, RPM, fault="outer")  # 0.08 s: 8.7 BPFO periods
    bad = recording.copy()
    bad[10] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        identify(bad, FS, RPM, fault="outer")


def test_cli_identify_bad_input_exits_2(tmp_path, capsys, recording):
    short = tmp_path / "short.npz"
    np.savez(short, signal=recording[:1000], fs=FS, rpm=RPM)
    assert main(["identify", str(short), "--fault", "outer", "--force", "--json"]) == 2
    err = capsys.readouterr().err
    assert "periods" in err and "Traceback" not in err
    assert main(["identify", str(short), "--fault", "ball"]) == 2


def test_cli_identify_std_method_reaches_the_fit(tmp_path, capsys, recording, monkeypatch):
    import bearing_jax.identify as identify_package

    path = tmp_path / "outer.npz"
    np.savez(path, signal=recording, fs=FS, rpm=RPM)
    asked = []

    def capture(*args, options, **kwargs):
        asked.append(options.std)
        raise ValueError("captured")

    monkeypatch.setattr(identify_package, "identify", capture)
    methods = (("laplace", LaplaceStd()), ("bootstrap", BootstrapStd()), ("profile", ProfileStd()))
    for name, expected in methods:
        argv = ["identify", str(path), "--fault", "outer", "--force", "--std", name]
        assert main(argv) == 2 and "captured" in capsys.readouterr().err
        assert asked[-1] == expected
    assert main(["identify", str(path), "--fault", "outer", "--std", "sandwich"]) == 2
    assert "--std" in capsys.readouterr().err


def test_cli_identify_warns_where_the_diagnosis_is_uncertain_about_another_fault(
    tmp_path, capsys, recording, monkeypatch
):
    # An "uncertain" diagnosis is no reason to refuse, but where its candidates leave out the
    # fault asked for, the user is told before the fit.
    import types

    import bearing_jax.identify as identify_package

    diagnose_module = importlib.import_module("bearing_jax.diagnose")

    path = tmp_path / "outer.npz"
    np.savez(path, signal=recording, fs=FS, rpm=RPM)

    def uncertain(candidates):
        found = types.SimpleNamespace(
            fault=diagnose_module.UNCERTAIN, candidates=candidates, confidence=0.57, rpm=RPM
        )
        return lambda *args, **kwargs: found

    def capture(*args, **kwargs):
        raise ValueError("captured")

    monkeypatch.setattr(identify_package, "identify", capture)
    argv = ["identify", str(path), "--fault", "outer", "-q"]
    monkeypatch.setattr(diagnose_module, "diagnose", uncertain(("inner",)))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "uncertain and points to inner, not outer" in err and "captured" in err
    monkeypatch.setattr(diagnose_module, "diagnose", uncertain(("outer", "inner")))
    assert main(argv) == 2
    assert "uncertain" not in capsys.readouterr().err


def test_cli_identify_follows_the_cwru_catalog(tmp_path, capsys, recording):
    # Before any fitting: a record the catalog lists as a ball fault, a healthy bearing or the
    # other race is refused.
    import scipy.io

    def record(number: int) -> str:
        path = tmp_path / f"{number}.mat"
        scipy.io.savemat(
            path, {f"X{number:03d}_DE_time": recording[:, None], f"X{number:03d}RPM": RPM}
        )
        return str(path)

    for number, fault, said in (
        (118, "inner", "a ball fault"),
        (97, "outer", "a healthy"),
        (130, "inner", "an outer-race fault"),
    ):
        assert main(["identify", record(number), "--fault", fault]) == 2
        err = capsys.readouterr().err
        assert said in err and "--force" in err and "Traceback" not in err
    # Record 3001 (an inner-race fault of the NTN bearing, whose internal geometry CWRU does
    # not publish): the note says the 6205's is assumed, before the catalog's refusal.
    assert main(["identify", record(3001), "--fault", "outer"]) == 2
    err = capsys.readouterr().err
    assert "NTN" in err and "6205" in err and "an inner-race fault" in err


def test_cli_identify_warns_of_an_outer_race_defect_outside_the_load_zone(capsys):
    # The model's bearing carries gravity only, so a ball touches no defect at 3 or 12 o'clock
    # (measured, 0.178 mm at 1750 rpm: signal rms 0.017 there, the healthy bearing's, against
    # 0.41 at 6 o'clock): a CWRU @3 or @12 record is fitted as a 6 o'clock defect, with a warning.
    import argparse

    from bearing_jax.cli.identify import _check_catalog

    x = {}
    for angle in (1.5 * np.pi, 0.0, 0.5 * np.pi):
        defect = bj.OuterRaceDefect(width=0.178e-3, depth=1e-6, angle=angle, profile="ball")
        x[angle] = float(np.std(bj.simulate(defect, rpm=RPM, duration=0.2, fs=FS).signal))
    healthy = float(np.std(bj.simulate(None, rpm=RPM, duration=0.2, fs=FS).signal))
    assert x[1.5 * np.pi] > 10 * healthy
    assert x[0.0] == pytest.approx(healthy, rel=0.05)
    assert x[0.5 * np.pi] == pytest.approx(healthy, rel=0.05)

    args = argparse.Namespace(file="144.mat", fault="outer", force=False)
    _check_catalog(args, {"fault": "outer", "location": "3"})
    assert "3 o'clock" in capsys.readouterr().err
    _check_catalog(args, {"fault": "outer", "location": "6"})
    assert capsys.readouterr().err == ""


def test_cli_identify_fits_a_recording(tmp_path, capsys, recording):
    path = tmp_path / "outer.npz"
    np.savez(path, signal=recording, fs=FS, rpm=RPM)
    png = tmp_path / "fit.png"
    argv = [
        "identify",
        str(path),
        "--fault",
        "outer",
        "--starts",
        "3",
        "--json",
        "--plot",
        str(png),
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # stdout is exactly one JSON value
    assert set(out) == set(IDENTIFY_KEYS) | {"geometry"}
    assert out["converged"] is True
    assert abs(out["width_mm"] / (TRUE_WIDTH * 1e3) - 1) < 0.05
    assert abs(out["depth_um"] / (TRUE_DEPTH * 1e6) - 1) < 0.10
    assert "iteration" in captured.err and "warning" not in captured.err
    assert png.stat().st_size > 10_000


def test_cli_identify_sizes_real_cwru_inner_race_records_in_order(cwru_dir, capsys):
    # A CWRU catalog record is fitted with the CWRU model (ball profile, 3.5 kHz resonator,
    # entry-exit interval prior). The fit converges, and says that the model misses the rig's
    # spectra (a loss in the thousands); the width of 209 (0.021" = 0.533 mm), whose interval
    # 12 kHz resolves, lands near the nominal size; 105 (0.007" = 0.178 mm, unresolved at
    # 12 kHz, so the rig's transfer path decides the width) comes out too wide, but below 209.
    widths = {}
    for record in (105, 209):
        code = main(["identify", str(cwru_dir / f"{record}.mat"), "--fault", "inner", "--json"])
        out, err = capsys.readouterr()
        fit = json.loads(out)
        assert code == 0 and fit["converged"] is True and "cwru model" in err
        assert fit["loss"] > 10 and "does not reproduce" in err
        assert np.isfinite(fit["width_std_mm"]) and fit["width_std_mm"] > 0
        widths[record] = fit["width_mm"]
    assert abs(widths[209] / 0.5334 - 1) < 0.3
    assert 0.1778 < widths[105] < widths[209]


# A noise-free 48 kHz inner-race recording (fs, rpm, width, depth), shared by the window tests
# so that they share its compiled programs too.
INNER_48K = (48_000.0, 1708.83, 0.3847e-3, 5.356e-6)


@functools.cache
def _inner_48k_recording() -> np.ndarray:
    fs, rpm, width, depth = INNER_48K
    defect = bj.InnerRaceDefect(width, depth)
    return np.asarray(bj.simulate(defect, rpm=rpm, duration=4.0, fs=fs).signal)


def test_inner_race_window_matches_at_the_truth_in_whole_or_fractional_turns():
    # The inner race's impacts are modulated once per shaft turn, so a window's features could
    # depend on the shaft phase it starts at unless it spans whole turns. With every raw line
    # read within two bins of the located fault frequency (a wider search takes in the +-fr
    # sidebands), this noise-free 48 kHz recording matches the model at the truth in 0.5 s
    # windows (14.24 turns) as in the default 14 turns (the fit at the default window is
    # `test_inner_race_raw_lines_read_as_the_model_window_reads_them`'s).
    fs, rpm, width, depth = INNER_48K
    x = _inner_48k_recording()
    at_truth = dict(start=(width, depth), n_starts=1, max_iterations=0)
    turns = IdentifyOptions().window_seconds("inner", rpm) * rpm / 60.0
    assert turns == pytest.approx(14.0, rel=1e-12)
    fractional = identify(
        x, fs, rpm, fault="inner", options=IdentifyOptions(sim_duration=0.5, **at_truth)
    )
    assert fractional.loss < 0.02


def test_inner_race_window_resolves_the_sidebands_of_a_6203():
    # The 6203's BPFI is 4.947 fr, so each harmonic's -5 fr sideband of the next lies 0.053 fr
    # (1.6 Hz) from it: a 15-turn window blends them at a phase the recording's windows do
    # not share (measured loss at the truth 4.3 from 2 s); 38 turns resolve them.
    rpm, width, depth = 1797.0, 0.40e-3, 3e-6
    x = bj.simulate(
        bj.InnerRaceDefect(width, depth), rpm=rpm, duration=2.0, fs=FS, bearing="6203"
    ).signal
    turns = IdentifyOptions().window_seconds("inner", rpm, "6203") * rpm / 60.0
    assert turns == pytest.approx(38.0, rel=1e-12)
    assert IdentifyOptions().window_seconds("inner", rpm) * rpm / 60.0 == pytest.approx(15.0)
    at_truth = dict(start=(width, depth), n_starts=1, max_iterations=0)
    kw = dict(fault="inner", bearing="6203")
    resolved = identify(np.asarray(x), FS, rpm, options=IdentifyOptions(**at_truth), **kw)
    blended = IdentifyOptions(sim_duration=15 * 60.0 / rpm, **at_truth)
    assert resolved.loss < 0.05
    assert identify(np.asarray(x), FS, rpm, options=blended, **kw).loss > 1.0


def test_inner_race_raw_lines_read_as_the_model_window_reads_them(monkeypatch):
    # 2 BPFI lies 2.2 Hz from 3 BPFO (the healthy bearing's varying compliance), inside the
    # main lobe of the 15-turn window, which reads the two lines' sum at a relative phase the
    # recording's windows do not share with the model's (above the model at the truth of this
    # noise-free 48 kHz recording). That harmonic is left out; every other raw line, read from
    # the windows or from the whole recording, matches the model's within 1.5 %.
    fs, rpm, width, depth = INNER_48K
    x = _inner_48k_recording()
    options = IdentifyOptions(start=(width, depth), n_starts=1, max_iterations=0)
    n_window = int(round(options.window_seconds("inner", rpm) * fs))
    spec = FeatureSpec.for_recording("inner", fs, rpm, G, window_s=n_window / fs)
    assert spec.blended_raw_lines == (2,)
    fit = identify(x, fs, rpm, fault="inner", options=options)
    assert fit.loss < 0.02  # whole turns match at the truth, as fractional ones do
    model = fit.gain * np.asarray(fit.simulated.raw_lines)

    def worst(raw_lines):
        return float(np.max(np.abs(np.asarray(raw_lines)[:24] / model[:24] - 1.0)))

    assert model.size == spec.n_raw_lines - 1
    assert worst(fit.recorded.raw_lines) < 0.015
    per_window = recording_features(jnp.asarray(x), fs, rpm, G, spec, n_window, False)
    assert worst(per_window.raw_lines) < 0.015
    features_module = importlib.import_module("bearing_jax.identify.features")
    monkeypatch.setattr(features_module, "CLEAR_LINE_ERROR", 0.0)  # every line whole
    assert worst(recording_features(jnp.asarray(x), fs, rpm, G, spec, n_window).raw_lines) < 0.015
    monkeypatch.undo()

    kept = identify(
        x,
        fs,
        rpm,
        fault="inner",
        options=options,
        spec=FeatureSpec.for_recording("inner", fs, rpm, G),
    )
    line_2 = kept.recorded.raw_lines[1] / (kept.gain * kept.simulated.raw_lines[1])
    assert line_2 > 1.03  # 5.5 % above the model at this phase (measured), 1.5 % the others


def test_which_raw_lines_count_as_clear_does_not_depend_on_the_recording_length():
    # A raw line keeps the windows' average where one window measures it to
    # CLEAR_LINE_ERROR. Judged by the standard error of the windows' mean instead, which
    # shrinks with the length, 16 s of this recording handed 36 of its 48 lines to the
    # per-window read against 23 from its first 4 s (measured), so a longer recording was
    # read differently (and its weak lines with the per-window floor correction's bias).
    fs, rpm = 12_000.0, 1750.0
    # The fit's step: the rule reads the recording, at any step the simulator takes.
    defect = bj.OuterRaceDefect(0.3e-3, 2.0e-6)
    x = bj.simulate(defect, rpm=rpm, duration=8.0, fs=fs, step_deg=FIT_STEP_DEG).signal
    x = np.asarray(bj.add_sensor_noise(x, snr_db=10.0, seed=3))
    spec = FeatureSpec.for_recording("outer", fs, rpm, G)
    n_window = int(round(IdentifyOptions().window_seconds("outer", rpm) * fs))

    def clear_lines(seconds):
        part = jnp.asarray(x[: int(seconds * fs)])
        rule = recording_features(part, fs, rpm, G, spec, n_window)
        windows = recording_features(part, fs, rpm, G, spec, n_window, coherent_raw_lines=False)
        return np.asarray(rule.raw_lines) == np.asarray(windows.raw_lines)

    short, long = clear_lines(2.0), clear_lines(8.0)
    assert 5 <= short.sum() <= short.size - 5  # both reads in use
    assert abs(int(long.sum()) - int(short.sum())) <= 2
    assert np.sum(short != long) <= 4


def test_raw_lines_are_read_at_the_recordings_own_fault_frequency():
    # A speed 0.07 % above the nominal one puts the 48th BPFO harmonic of a 12 kHz recording
    # 3.5 Hz (14 bins of 4 s) from where the nominal speed puts it, and each raw line is read
    # within two bins: `line_frequency_scale` finds the recording's lines as one comb, so they
    # read as they do at the true speed, with or without noise; noise alone moves nothing.
    fs, rpm, error = 12_000.0, 1750.0, 7e-4
    sim = bj.simulate(
        bj.OuterRaceDefect(0.3e-3, 2.0e-6), rpm=rpm * (1 + error), duration=4.0, fs=fs
    )
    x = np.asarray(sim.signal)
    spec = FeatureSpec.for_recording("outer", fs, rpm, G)
    f0 = bj.OuterRaceDefect.fault_frequency(G, rpm)
    grid_step = 0.5 * (fs / x.size) / (0.45 * fs)
    for y in (x, np.asarray(bj.add_sensor_noise(x, snr_db=3.0, seed=5))):
        assert abs(float(line_frequency_scale(y, fs, f0, spec)) - (1 + error)) <= grid_step
    noise = np.random.default_rng(0).normal(size=x.size)
    assert float(line_frequency_scale(noise, fs, f0, spec)) == 1.0

    n_window = int(round(IdentifyOptions().window_seconds("outer", rpm) * fs))
    at_nominal = recording_features(jnp.asarray(x), fs, rpm, G, spec, n_window)
    at_true = recording_features(jnp.asarray(x), fs, rpm * (1 + error), G, spec, n_window)
    np.testing.assert_allclose(at_nominal.raw_lines, at_true.raw_lines, rtol=0.02)
    # Read at the nominal speed, the whole recording's upper harmonics miss their lines.
    top = slice(spec.n_raw_lines // 2, None)
    nominal = features(jnp.asarray(x), fs, rpm, G, spec).raw_lines[top]
    true = features(jnp.asarray(x), fs, rpm * (1 + error), G, spec).raw_lines[top]
    assert np.median(np.asarray(nominal) / np.asarray(true)) < 0.5


def test_linearised_estimate_stays_at_the_truth_and_pulls_the_width_back(recording):
    # One undamped Gauss-Newton step: from the truth of a noise-free recording of the model
    # it stays there (measured: width +0.00 %, d_r -0.1 %); from 10 % too wide and 20 % too
    # shallow it brings the width back within 1 % (measured -0.2 %) and d_r closer (-15.5 %,
    # with the errors taken at the wrong start's prediction; -11 % at the recorded values).
    at_truth = linearised_estimate(
        recording, FS, RPM, fault="outer", width=TRUE_WIDTH, depth=TRUE_DEPTH
    )
    assert float(at_truth.width) == pytest.approx(TRUE_WIDTH, rel=1e-3)
    assert float(at_truth.depth) == pytest.approx(TRUE_DEPTH, rel=1e-2)
    off = linearised_estimate(
        recording, FS, RPM, fault="outer", width=1.1 * TRUE_WIDTH, depth=0.8 * TRUE_DEPTH
    )
    assert float(off.width) == pytest.approx(TRUE_WIDTH, rel=1e-2)
    assert abs(float(off.depth) / TRUE_DEPTH - 1.0) < 0.18


def test_default_search_box_reaches_the_ball_spacing_and_the_balls_reach():
    for fault, defect in (("outer", bj.OuterRaceDefect), ("inner", bj.InnerRaceDefect)):
        b = Bounds.for_bearing("6205", fault)
        spacing = G.ball_spacing * float(defect(1e-3, 0.0).race_radius(G))
        assert 0.9 * spacing < b.width[1] < spacing
        assert b.depth[1] == pytest.approx(float(bj.max_drop(b.width[1], G.ball_diameter)))
        assert b.width[0] == Bounds().width[0] and b.rpm_tolerance == 0.0
    assert Bounds.for_bearing("6205", "outer", rpm_tolerance=0.01).n_params == 3
    # An explicit box is the box: the defaults' class values are unchanged.
    assert Bounds().width == (0.05e-3, 1.2e-3)


def test_starts_scan_widths_around_a_spalls_entry_exit_interval():
    from bearing_jax.identify.fit import SCAN_PEAKS, _interval_scan

    b = Bounds.for_bearing("6205", "outer")
    spall = bj.simulate(
        bj.OuterRaceDefect(2e-3, 20e-6, profile="ball"), rpm=RPM, duration=0.4, fs=FS
    )
    scan = _interval_scan(np.asarray(spall.signal), FS, RPM, G, b, IdentifyOptions())
    widths = np.array([float(to_physical(jnp.asarray(u), b, RPM).width) for u in scan])
    assert 1 < len(widths) <= SCAN_PEAKS * IdentifyOptions().interval_scan
    # One start lies in the loss valley around the true width (a few per cent wide).
    assert np.min(np.abs(widths / 2e-3 - 1)) < 0.03
    # A box below the scan's range, interval_scan=0 or a single start: no scan.
    assert (
        len(_interval_scan(np.asarray(spall.signal), FS, RPM, G, Bounds(), IdentifyOptions())) == 0
    )
    for none in (IdentifyOptions(interval_scan=0), IdentifyOptions(n_starts=1)):
        assert len(_interval_scan(np.asarray(spall.signal), FS, RPM, G, b, none)) == 0


def test_width_grid_reads_each_width_partly_into_the_pit_and_at_the_balls_full_drop():
    # A stand-in loss whose valley (1.5 mm) shows only where the ball drops fully into the
    # pit (a spall deeper than the ball reaches); partly in, the loss is lowest far off (4 mm).
    from types import SimpleNamespace

    from bearing_jax.defects import max_drop
    from bearing_jax.identify import fit as fit_module

    b = Bounds.for_bearing("6205", "outer")

    def loss(u):
        p = to_physical(jnp.asarray(u), b, RPM)
        w, d = float(p.width), float(p.depth)
        if d >= 0.9 * float(max_drop(w, G.ball_diameter)):
            return 100.0 * math.log(w / 1.5e-3) ** 2
        return 40.0 + 10.0 * math.log(w / 4e-3) ** 2

    problem = SimpleNamespace(bounds=b, rpm=RPM, geometry=G, fs=FS)
    evaluator = SimpleNamespace(
        problem=problem,
        path_u0=np.zeros(0),
        with_path=lambda rows: np.asarray(rows),
        start_losses=lambda rows: np.asarray([loss(u) for u in rows]),
    )
    rows, losses = fit_module.width_grid(evaluator, IdentifyOptions())
    best = to_physical(jnp.asarray(rows[np.argmin(losses)]), b, RPM)
    # At 12 kHz the grid near 1.5 mm is the scan's step apart (0.11 mm): within half of it.
    assert abs(float(best.width) - 1.5e-3) <= 0.5 * fit_module._scan_step(G, RPM, FS)
    assert float(best.depth) >= 0.9 * float(max_drop(best.width, G.ball_diameter))
    # Every coarse width is read at both depths: the partial drop's rows are there too.
    partly = [loss(u) >= 40.0 for u in rows]
    assert 0 < sum(partly) < len(rows) and min(losses[np.asarray(partly)]) >= 40.0


def test_width_grid_finds_a_spall_whose_autocorrelation_has_no_peak_near_its_width():
    # A 1 mm ball-profile outer-race spall at 1800 rpm: its events ring at the structure's low
    # modes, so the whitened autocorrelation peaks only far from its width (measured: 3.8-11.8
    # mm) and the interval scan's starts miss its valley: the fit from the best start ends in
    # another valley (4.79 mm, loss 992). The loss across the width grid finds it, and a
    # further start from the grid ends at the truth (measured 1.0000 mm, loss 1e-4).
    from bearing_jax.identify.fit import SCAN_MIN_WIDTH, _interval_scan, width_grid
    from bearing_jax.identify.interval import interval_candidates
    from bearing_jax.identify.loss import LossWeights
    from bearing_jax.identify.problem import Evaluator

    width, rpm = 1e-3, 1800.0
    x = bj.simulate(bj.OuterRaceDefect(width, 20e-6, profile="ball"), rpm=rpm, duration=0.4, fs=FS)
    x = np.asarray(x.signal)
    b = Bounds.for_bearing("6205", "outer")
    options = IdentifyOptions(profile="ball", sim_duration=0.1)
    peaks = interval_candidates(
        x, FS, rpm, bearing=G, min_width=SCAN_MIN_WIDTH, max_width=b.width[1], count=4
    )
    scanned = [float(to_physical(jnp.asarray(u), b, rpm).width) for u in
               _interval_scan(x, FS, rpm, G, b, options)]  # fmt: skip
    assert np.all(np.abs(np.asarray(peaks) / width - 1) > 0.5)
    assert np.all(np.abs(np.asarray(scanned) / width - 1) > 0.5)
    evaluator = Evaluator.create(x, FS, rpm, "outer", "6205", None, b, LossWeights(), options, None)
    rows, losses = width_grid(evaluator, options)
    assert rows.shape[1] == b.n_params and len(rows) == len(losses)
    best = float(to_physical(jnp.asarray(rows[np.argmin(losses)]), b, rpm).width)
    assert abs(best / width - 1) < 0.15
    fit = identify(x, FS, rpm, fault="outer", options=options)
    assert abs(fit.width / width - 1) < 0.01 and fit.loss < MISFIT_LOSS
    assert fit.refined_starts >= 1
    without = identify(
        x, FS, rpm, fault="outer", options=dataclasses.replace(options, width_grid=None)
    )
    assert abs(without.width / width - 1) > 0.5
    # None or a single start: no grid. A box of small defects has one too, within the box.
    for none in (dataclasses.replace(options, width_grid=None), IdentifyOptions(n_starts=1)):
        assert len(width_grid(evaluator, none)[0]) == 0
    small = Bounds(width=(0.05e-3, SCAN_MIN_WIDTH))
    small = Evaluator.create(x, FS, rpm, "outer", "6205", None, small, LossWeights(), options, None)
    widths = [float(to_physical(jnp.asarray(u), small.problem.bounds, rpm).width)
              for u in width_grid(small, options)[0]]  # fmt: skip
    assert len(widths) > 0 and 0.05e-3 < min(widths) and max(widths) < SCAN_MIN_WIDTH


def test_width_grid_losses_in_batches_equal_one_run_per_row():
    # The grid's batched program (vmapped, split over the devices, compiled in the background
    # while the first fit runs) reads the losses the ranking's one run per row reads; the last
    # batch is padded.
    from bearing_jax.identify.fit import GRID_BATCH_ROWS, _grid_losses, _scan_rows
    from bearing_jax.identify.loss import LossWeights
    from bearing_jax.identify.problem import Evaluator

    sim = bj.simulate(bj.OuterRaceDefect(0.4e-3, 5e-6), rpm=RPM, duration=0.3, fs=FS)
    b = Bounds.for_bearing("6205", "outer")
    options = IdentifyOptions(sim_duration=0.05)
    x = np.asarray(sim.signal)
    evaluator = Evaluator.create(x, FS, RPM, "outer", "6205", None, b, LossWeights(), options, None)
    evaluator = evaluator.with_batch_program(GRID_BATCH_ROWS)
    widths = np.geomspace(0.1e-3, 2e-3, GRID_BATCH_ROWS + 3)
    rows = evaluator.with_path(_scan_rows(widths, G, b, RPM))
    batched = _grid_losses(evaluator, rows, options)
    assert np.all(np.isfinite(batched))
    np.testing.assert_allclose(batched, evaluator.losses(rows), rtol=1e-9)


def test_grid_widths_step_in_log_width_or_by_the_scan_step_whichever_is_wider():
    from bearing_jax.identify.fit import grid_widths

    log_step, scan_step = 0.025, 0.1e-3
    widths = grid_widths(0.05e-3, 10e-3, log_step, scan_step)
    gaps = np.diff(widths)
    expected = np.maximum(widths[:-1] * math.expm1(log_step), scan_step)
    np.testing.assert_allclose(gaps, expected, rtol=1e-12)
    # Below 4 mm the scan's step rules (0.1 mm / (e^0.025 - 1) = 3.95 mm), above it the log step.
    assert np.allclose(gaps[widths[:-1] < 3.9e-3], scan_step)
    assert widths[0] == 0.05e-3 and widths[-1] <= 10e-3 < widths[-1] + gaps[-1] * 1.03


@pytest.mark.slow
def test_identify_sizes_a_millimetre_spall_with_the_default_box_and_starts():
    # A 2 mm outer-race spall: beyond the box of a 0.05-1.2 mm search, and its loss is a valley
    # a few per cent wide in width, which only the starts scanned around its interval reach.
    width = 2e-3
    sim = bj.simulate(
        bj.OuterRaceDefect(width, 20e-6, profile="ball"), rpm=RPM, duration=1.0, fs=FS
    )
    fit = identify(
        np.asarray(sim.signal), FS, RPM, fault="outer", options=IdentifyOptions(profile="ball")
    )
    assert abs(fit.width / width - 1) < 0.05
