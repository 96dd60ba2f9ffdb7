"""Fitting defect width and extra clearance d_r to a recording, through the simulator.

Method (documented choice): Levenberg-Marquardt on the residuals of `loss.residuals`, with
the Jacobian by forward-mode differentiation through the RK4 solver (two or three
parameters: forward mode costs a few forward runs and no tape). The damped Gauss-Newton
direction goes through an optax chain that clips it to a trust radius in the unconstrained
parameters and scales it by a step schedule; a step that does not lower the loss is
rejected and the damping raised, one that does lowers it. The residuals' noise errors are
taken at the model's prediction and renewed after every accepted step (iteratively
reweighted least squares, `loss.expected_features`): taken at the recorded values, they
biased d_r (measured in loss.py's docstring). Gradient descent proper
(`method="adam"`: optax Adam with a cosine schedule and global-norm clipping on the exact
gradient 2 J^T r) is available for comparison; it needs several times more iterations.

The recording's features are averaged over windows as long as the simulated one
(`features.recording_features`), so model and recording are read alike. An evaluation is
two module-level jitted functions: the simulated features and their forward-mode Jacobian
(the solver run), then the residuals and their Jacobian from those (cheap, so the errors'
reference can be renewed without another run). Both take the fitted vector, the recorded
features and the settings as arguments, so a second recording of the same length, rate and
settings reuses the compiled code (the speed is traced; the solver's
sub-step count, which sets shapes, comes from a speed rounded with `canonical_step_rpm`).

Multi-start: the loss at several initial guesses is evaluated in one vmapped batch of
simulations and the fit starts from the best. Stopping: the relative loss decrease and the
step both fall below tolerances (converged), or the iteration budget runs out (not
converged). Uncertainty: the Laplace / Gauss-Newton covariance s^2 (J^T J)^-1 at the optimum,
with s^2 the residual variance per degree of freedom (at least 1, since residuals are
already scaled by their expected errors), mapped to physical units through the bounded
parameterisation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array

from ..antialias import DEFAULT_OVERSAMPLE
from ..defects import InnerRaceDefect, OuterRaceDefect
from ..geometry import BearingGeometry, bearing
from ..model import ModelParameters
from ..simulate import simulate, solver_step
from .features import (
    FITTED_FAULTS,
    Features,
    FeatureSpec,
    fault_frequency,
    features,
    recording_features,
    sideband_resolving_turns,
)
from .interval import entry_exit_interval
from .loss import LossWeights, Residuals, expected_features, residuals
from .parameters import Bounds, DefectEstimate, to_physical, to_unconstrained

MIN_FAULT_PERIODS = 20
# The model-free interval width's systematic error, as measured: +5 to +17 % on the paper's
# flat model at 48 kHz, +4 to +10 % on the CWRU records it resolves (interval.py).
INTERVAL_RELATIVE_ERROR = 0.1
# Relative Laplace std of d_r above which `Identification.warnings` calls it loose.
LOOSE_DEPTH = 0.2
# Loss above which `Identification.warnings` calls the fit a misfit: each feature group
# contributes ~1 when the model reproduces a recording to its errors (synthetic fits end
# at 1e-5 to 1.8, the CWRU records at 900-2600).
MISFIT_LOSS = 10.0
# Default feature windows (s); the inner race's is rounded to whole shaft turns.
OUTER_WINDOW_S = 0.2
INNER_WINDOW_S = 0.5


class IdentifyOptions(eqx.Module):
    """Settings of `identify` (all static).

    Attributes:
        start: (width m, depth m) of the default start.
        n_starts: initial guesses evaluated (vmapped); the default start is one of them.
        max_iterations: iteration budget.
        sim_duration: simulated seconds per loss evaluation (after `settle`), which is also
            the window the recording's features are averaged over; None: 0.2 s for an outer-
            race fault (periodic at BPFO) and, for an inner-race one, the whole number of
            shaft turns at the nominal speed closest to 0.5 s, or more where the bearing's
            sidebands need them (`features.sideband_resolving_turns`: 38 for the 6203, 1.3 s
            at 1750 rpm). The inner race's impacts move through the load zone once per shaft
            turn, so a window's features depend on the shaft phase it starts at unless it
            spans whole turns (the Hann window's squared weights then have no component at
            the turn's harmonics). Measured, the loss at
            the truth of noise-free 4 s recordings (raw lines coherent): 0.2 s ~0.4, 0.5 s
            ~0.02 at 12 kHz; at 48 kHz, 1708.8 rpm 1.68 with 0.5 s (14.24 turns) and 0.008
            with 14 turns, 1760.4 rpm 7.2 with 0.5 s and 4.2 with 15 turns; at 12 kHz no gain
            (0.018 / 0.051 with 0.5 s, 0.021 / 0.094 with 14 turns). On the 16 inner-race
            synthetic cases the median |d_r error| fell from 8.9 % to 3.6 %
            (`identify/README.md`). Most of the 48 kHz mismatch was the raw lines' whole-
            recording read, since limited to lines the windows do not measure clearly
            (`recording_features`): with that, 1708.8 rpm reads 0.013 with 0.5 s and 0.0034
            with 14 turns; with every raw line read within two bins of the recording's own
            fault frequency (`line_frequency_scale`; the wider search had picked up the
            phase-dependent +-fr sidebands), 0.0054 and 0.0058: the window's length no
            longer matters there. Whole turns are kept: the studies measured them.
        settle: seconds simulated and dropped before each evaluation.
        step_deg: solver step (degrees of shaft rotation).
        profile: the defect profile fitted: "flat" (the paper's) or "ball" (d_r capped at
            the drop a ball can reach, physics.md's effective drop).
        coherent_raw_lines: read the raw-spectrum lines that one window does not measure
            to 30 % from the recording's whole length (True: far above sensor noise), or average
            every line over the windows like the other features (False: for a recording whose
            speed wanders); see `recording_features`.
        interval_prior: where the recording resolves an entry-exit interval
            (`interval.entry_exit_interval`), add the model-free width it implies to the loss
            as one residual, (width - w_interval) / sigma with sigma = 10 % of it and the
            read-out's resolution. Off by default: for a recording of this model the spectral
            features are far more precise; on real records they are confounded by the
            transfer path, and the interval is not.
        method: "lm" (Levenberg-Marquardt through optax) or "adam".
        learning_rate: Adam's peak learning rate; LM's step scale.
        trust_radius: largest step in the unconstrained parameters.
        rtol: convergence: relative loss decrease per iteration.
        step_tol: convergence: step size in the unconstrained parameters.
    """

    start: tuple[float, float] = (0.3e-3, 3e-6)
    n_starts: int = 5
    max_iterations: int = 25
    sim_duration: float | None = None
    settle: float = 0.05
    step_deg: float = 0.01
    profile: str = "flat"
    coherent_raw_lines: bool = True
    interval_prior: bool = False
    method: str = "lm"
    learning_rate: float = 1.0
    trust_radius: float = 1.0
    rtol: float = 1e-4
    step_tol: float = 1e-3

    def window_seconds(
        self, fault: str, rpm: float, geometry: BearingGeometry | str = "6205"
    ) -> float:
        """Seconds simulated per evaluation (and the recording's feature window) for a
        recording at nominal speed `rpm` (rev/min) of bearing `geometry`: for an inner-race
        fault, at least the turns that resolve its sidebands (`sideband_resolving_turns`)."""
        if self.sim_duration is not None:
            return float(self.sim_duration)
        if fault == "outer":
            return OUTER_WINDOW_S
        turn = 60.0 / rpm
        turns = max(round(INNER_WINDOW_S / turn), 1, sideband_resolving_turns(bearing(geometry)))
        return turns * turn


class Identification(eqx.Module):
    """Result of `identify`, SI units (m, m, rpm).

    Attributes:
        width, depth: the estimate; width_std, depth_std: Laplace standard deviations.
        rpm: the speed used (fitted when `Bounds.rpm_tolerance` > 0).
        loss: final loss; history: loss per iteration (first entry: at the start).
        converged: whether the stopping rule was met within the budget.
        iterations: iterations run. seconds: wall time.
        gain, noise: closed-form transfer gain and white-noise level at the optimum.
        recorded, simulated: features of the recording and of the fitted simulation.
        at_bound: (width, depth): whether each estimate sits on its search box's edge
            (within 1 % of the box, in log scale).
    """

    width: float
    depth: float
    width_std: float
    depth_std: float
    rpm: float
    loss: float
    history: np.ndarray
    converged: bool
    iterations: int
    seconds: float
    gain: float
    noise: float
    recorded: Features
    simulated: Features
    at_bound: tuple[bool, bool] = (False, False)

    def warnings(self) -> list[str]:
        """What a user should know before trusting the numbers (empty when nothing)."""
        out = []
        if not self.converged:
            out.append(
                f"the fit did not converge within {self.iterations} iterations: treat the"
                " estimate with care"
            )
        for name, std, edge in (
            ("width", self.width_std, self.at_bound[0]),
            ("d_r", self.depth_std, self.at_bound[1]),
        ):
            if edge:
                out.append(f"the {name} estimate sits on the search box's edge: not a measurement")
            elif not math.isfinite(std):
                out.append(
                    f"the {name} is not determined by this recording (the loss does not curve"
                    " along it: infinite Laplace std)"
                )
        if self.loss > MISFIT_LOSS:
            out.append(
                f"the simulation does not reproduce this recording's features (loss"
                f" {self.loss:.3g}; fits of the model's own recordings end near 1 or below):"
                " the estimates and their std describe the best misfit, not the defect (on real"
                " rigs the transfer path and slip shape the spectra: physics.md)"
            )
            return out
        loose = math.isfinite(self.depth_std) and not self.at_bound[1]
        if loose and self.depth_std > LOOSE_DEPTH * self.depth:
            out.append(
                f"d_r is determined to +-{100 * self.depth_std / self.depth:.0f} % only: it rests"
                " on the weakest raw-spectrum lines, which sensor noise buries; a longer"
                " recording sharpens it (measured on synthetic recordings at 10 and 3 dB: 16 s"
                " instead of 4 s cut the median d_r error from 49 % to 9 % for an outer-race"
                " and from 9 % to 2 % for an inner-race defect)"
            )
        return out

    def as_dict(self) -> dict:
        """The CLI's JSON: mm and um, plus rpm, loss, converged, iterations, seconds."""
        return {
            "width_mm": self.width * 1e3,
            "depth_um": self.depth * 1e6,
            "width_std_mm": self.width_std * 1e3,
            "depth_std_um": self.depth_std * 1e6,
            "rpm": self.rpm,
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "seconds": self.seconds,
        }


def _check_recording(x: np.ndarray, fs: float, rpm: float, geometry, fault: str) -> None:
    if fault not in FITTED_FAULTS:
        raise ValueError(f"fault must be one of {', '.join(FITTED_FAULTS)}, got {fault!r}")
    if not (math.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs!r}")
    if not (math.isfinite(rpm) and rpm > 0):
        raise ValueError(f"rpm must be a positive number, got {rpm!r}")
    if x.ndim != 1:
        raise ValueError(f"the recording must be one channel (1-D), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("the recording holds NaN or infinite samples")
    if np.std(x) == 0:
        raise ValueError("the recording is constant: nothing to fit")
    f0 = float(fault_frequency(geometry, rpm, fault))
    periods = x.size / fs * f0
    if periods < MIN_FAULT_PERIODS:
        raise ValueError(
            f"the recording covers {periods:.1f} periods of the fault frequency ({f0:.1f} Hz);"
            f" at least {MIN_FAULT_PERIODS} are needed ({MIN_FAULT_PERIODS / f0:.2f} s)"
        )


class _Problem(eqx.Module):
    """Everything the simulated features depend on besides the fitted vector u.

    Static settings are Python values (hashed by `eqx.filter_jit`), the nominal speed is an
    array, so one compiled evaluation serves every recording of the same shape and settings.
    """

    fault: str = eqx.field(static=True)
    fs: float = eqx.field(static=True)
    n_samples: int = eqx.field(static=True)
    step_rpm: float = eqx.field(static=True)
    geometry: BearingGeometry
    params: ModelParameters | None
    bounds: Bounds
    weights: LossWeights
    spec: FeatureSpec
    profile: str = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    settle: float = eqx.field(static=True)
    rpm: Array
    # The model-free width and its error (m), or nan: an extra residual when finite.
    interval_width: Array
    interval_sigma: Array

    def residuals(
        self, u: Array, simulated: Features, recorded: Features, reference: Features
    ) -> tuple[Array, Residuals]:
        """The residual vector at u with features `simulated` (the feature residuals, errors
        taken at `reference`, then the interval prior's) and the feature fit."""
        out = residuals(recorded, simulated, self.weights, reference)
        width = to_physical(u, self.bounds, self.rpm).width
        known = jnp.isfinite(self.interval_width)
        prior = jnp.where(
            known, (width - jnp.where(known, self.interval_width, 0.0)) / self.interval_sigma, 0.0
        )
        return jnp.concatenate([out.residuals, prior[None]]), out

    def simulated_features(self, u: Array) -> Features:
        p = to_physical(u, self.bounds, self.rpm)
        defect_cls = OuterRaceDefect if self.fault == "outer" else InnerRaceDefect
        sim = simulate(
            defect_cls(width=p.width, depth=p.depth, profile=self.profile),
            rpm=p.rpm,
            duration=self.n_samples / self.fs,
            fs=self.fs,
            step_deg=self.step_deg,
            bearing_name=self.geometry,
            params=self.params,
            settle=self.settle,
            step_rpm=self.step_rpm,
            throw=False,
        )
        return features(sim.signal[: self.n_samples], self.fs, p.rpm, self.geometry, self.spec)


class _Simulation(eqx.Module):
    """The simulated features at u and their forward-mode Jacobian (trailing axis: u)."""

    features: Features
    jacobian: Features


class _Evaluation(eqx.Module):
    jacobian: Array
    residuals: Array
    gain: Array
    noise: Array
    simulated: Features


@eqx.filter_jit
def _simulate(u: Array, problem: _Problem) -> _Simulation:
    """The expensive part of an evaluation: the solver run, differentiated in forward mode."""

    def twice(v):
        sim = problem.simulated_features(v)
        return sim, sim

    jac, sim = jax.jacfwd(twice, has_aux=True)(u)
    return _Simulation(sim, jac)


@eqx.filter_jit
def _evaluate(
    u: Array, simulation: _Simulation, problem: _Problem, recorded: Features, reference: Features
) -> _Evaluation:
    """Residuals at u and their Jacobian, from a simulation at u: cheap, so the errors'
    reference can change without running the solver again."""
    sim = simulation.features
    r, out = problem.residuals(u, sim, recorded, reference)
    # dr/du = the prior's direct dependence + dr/dfeatures . dfeatures/du.
    direct = jax.jacfwd(lambda v: problem.residuals(v, sim, recorded, reference)[0])(u)
    _, along = jax.linearize(lambda f: problem.residuals(u, f, recorded, reference)[0], sim)
    through = jax.vmap(along, in_axes=-1, out_axes=-1)(simulation.jacobian)
    return _Evaluation(direct + through, r, out.gain, out.noise, sim)


def _reference(recorded: Features, ev: _Evaluation) -> Features:
    """The recorded features as the model predicts them at ev (see `loss.expected_features`)."""
    return expected_features(recorded, ev.simulated, ev.gain, ev.noise)


@eqx.filter_jit
def _start_losses(starts: Array, problem: _Problem, recorded: Features) -> Array:
    """The loss at each row of `starts` (errors at the recorded values): one vmapped batch of
    simulations."""

    def loss(u):
        sim = problem.simulated_features(u)
        return jnp.sum(problem.residuals(u, sim, recorded, recorded)[0] ** 2)

    return jax.vmap(loss)(starts)


_recording_features = eqx.filter_jit(recording_features)


def canonical_step_rpm(rpm: float, fs: float, step_deg: float) -> float:
    """A speed (rpm) giving the same solver sub-step count as `rpm`, rounded to a grid, so
    that nearby speeds share one compiled simulation (the count is what sets shapes)."""
    n_sub, _ = solver_step(rpm, fs, step_deg, DEFAULT_OVERSAMPLE)
    internal = 1.0 / (DEFAULT_OVERSAMPLE * fs)
    # ceil(internal * rpm * 6 / step_deg) = n_sub for any rpm in ((n_sub - 1), n_sub] * c.
    return (n_sub - 0.5) * step_deg / (6.0 * internal)


def identify(
    signal,
    fs: float,
    rpm: float,
    *,
    fault: str,
    bearing_name: BearingGeometry | str = "6205",
    params: ModelParameters | None = None,
    bounds: Bounds = Bounds(),  # noqa: B008 (immutable module)
    weights: LossWeights = LossWeights(),  # noqa: B008
    options: IdentifyOptions = IdentifyOptions(),  # noqa: B008
    spec: FeatureSpec | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Identification:
    """Estimate the width and extra clearance d_r of an outer- or inner-race defect.

    Args:
        signal: the recording (1-D, any units: the loss is free of the transfer path).
        fs: its sample rate (Hz). rpm: the shaft speed (rev/min).
        fault: "outer" or "inner".
        bearing_name, params: the model (defaults: the 6205 and `ModelParameters()`).
        bounds: the search box (and whether the speed is fitted).
        progress: called as progress(iteration, loss) after each iteration (iteration 0:
            the start chosen).
    """
    t_start = time.perf_counter()
    fs, rpm = float(fs), float(rpm)
    problem, recorded = _setup(
        signal, fs, rpm, fault, bearing_name, params, bounds, weights, options, spec
    )

    def evaluate(u, reference, simulation=None) -> tuple[_Simulation, _Evaluation, float]:
        u = jnp.asarray(u)
        if simulation is None:
            simulation = _simulate(u, problem)
        ev = _evaluate(u, simulation, problem, recorded, reference)
        loss = float(jnp.sum(ev.residuals**2))
        return simulation, ev, loss if math.isfinite(loss) else math.inf

    starts = _starts(options, bounds, rpm)
    if starts.shape[0] > 1:
        start_losses = np.asarray(_start_losses(jnp.asarray(starts), problem, recorded))
        u = starts[int(np.argmin(np.where(np.isfinite(start_losses), start_losses, np.inf)))]
    else:
        u = starts[0]
    # Noise errors at the model's prediction (`loss.expected_features`), renewed at every
    # accepted step: iteratively reweighted least squares. The first pass only fits the gain
    # that the prediction needs.
    simulation, ev, _ = evaluate(u, recorded)
    reference = _reference(recorded, ev)
    _, ev, loss = evaluate(u, reference, simulation)
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    if progress is not None:
        progress(0, loss)

    optimiser = _optimiser(options)
    opt_state = optimiser.init(u)
    history = [loss]
    damping = 1e-2
    converged = False
    iterations = 0
    for iterations in range(1, options.max_iterations + 1):
        if options.method == "lm":
            jtj = J.T @ J
            direction = np.linalg.solve(
                jtj + damping * np.diag(np.diag(jtj)) + 1e-12 * np.eye(u.shape[0]), J.T @ r
            )
            updates, new_state = optimiser.update(jnp.asarray(direction), opt_state, u)
        else:
            updates, new_state = optimiser.update(jnp.asarray(2.0 * J.T @ r), opt_state, u)
        trial = np.asarray(optax.apply_updates(jnp.asarray(u), updates))
        trial_simulation, new_ev, new_loss = evaluate(trial, reference)
        step = float(np.linalg.norm(np.asarray(updates)))
        if options.method == "lm" and not (new_loss < loss):
            damping *= 4.0  # reject: a shorter, more gradient-like step next time
            history.append(loss)
            if damping > 1e6:
                converged = step < options.step_tol
                break
        else:
            # Both losses with the same errors; then the errors move to the new prediction.
            decrease = (loss - new_loss) / max(loss, 1e-300)
            u, opt_state = trial, new_state
            reference = _reference(recorded, new_ev)
            _, ev, loss = evaluate(u, reference, trial_simulation)
            J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
            damping = max(damping / 3.0, 1e-6)
            history.append(loss)
            if (
                0 <= decrease < options.rtol
                and step < 10 * options.step_tol
                or (step < options.step_tol)
            ):
                converged = True
        if progress is not None:
            progress(iterations, loss)
        if converged:
            break

    p = to_physical(jnp.asarray(u), bounds, rpm)
    width_std, depth_std = _laplace_std(J, r, u, bounds)
    return Identification(
        width=float(p.width),
        depth=float(p.depth),
        width_std=width_std,
        depth_std=depth_std,
        rpm=float(p.rpm),
        loss=loss,
        history=np.asarray(history),
        converged=bool(converged and np.isfinite(loss)),
        iterations=iterations,
        seconds=time.perf_counter() - t_start,
        gain=float(ev.gain),
        noise=float(ev.noise),
        recorded=recorded,
        simulated=ev.simulated,
        at_bound=_at_bound(u, bounds),
    )


def _setup(signal, fs, rpm, fault, bearing_name, params, bounds, weights, options, spec):
    """The checked recording's fit problem and features (see `identify`'s arguments)."""
    geometry = bearing(bearing_name)
    x = np.asarray(signal, dtype=np.float64)
    _check_recording(x, fs, rpm, geometry, fault)
    n_window = min(int(round(options.window_seconds(fault, rpm, geometry) * fs)), x.size)
    if spec is None:
        spec = FeatureSpec.for_recording(fault, fs, rpm, geometry, window_s=n_window / fs)
    problem = _Problem(
        fault=fault,
        fs=fs,
        n_samples=n_window,
        step_rpm=canonical_step_rpm(rpm * (1.0 + bounds.rpm_tolerance), fs, options.step_deg),
        geometry=geometry,
        params=params,
        bounds=bounds,
        weights=weights,
        spec=spec,
        profile=options.profile,
        step_deg=float(options.step_deg),
        settle=float(options.settle),
        rpm=jnp.asarray(rpm),
        **_interval_prior(x, fs, rpm, geometry, options),
    )
    recorded = _recording_features(
        jnp.asarray(x), fs, jnp.asarray(rpm), geometry, spec, n_window, options.coherent_raw_lines
    )
    return problem, recorded


def linearised_estimate(
    signal,
    fs: float,
    rpm: float,
    *,
    fault: str,
    width: float,
    depth: float,
    bearing_name: BearingGeometry | str = "6205",
    params: ModelParameters | None = None,
    bounds: Bounds = Bounds(),  # noqa: B008 (immutable module)
    weights: LossWeights = LossWeights(),  # noqa: B008
    options: IdentifyOptions = IdentifyOptions(),  # noqa: B008
    spec: FeatureSpec | None = None,
) -> DefectEstimate:
    """The estimate one undamped Gauss-Newton step from (width m, depth m): where `identify`
    would end if the residuals were linear in the (unconstrained) parameters.

    Started at the truth of a synthetic recording, its offset from the truth is the fit's
    error to first order, at the cost of one evaluation instead of a fit (measured, 4 s
    inner-race recordings at 3-20 dB: within 6 points of the fitted d_r error), so many noise
    draws can tell a bias from scatter (`identify/noise_bias.py`). Arguments as `identify`'s
    (the speed is held at `rpm`).
    """
    fs, rpm = float(fs), float(rpm)
    problem, recorded = _setup(
        signal, fs, rpm, fault, bearing_name, params, bounds, weights, options, spec
    )
    u = to_unconstrained(width, depth, bounds, rpm, rpm)
    simulation = _simulate(u, problem)
    # Noise errors at the model's prediction at u, as `identify` takes them.
    reference = _reference(recorded, _evaluate(u, simulation, problem, recorded, recorded))
    ev = _evaluate(u, simulation, problem, recorded, reference)
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    return to_physical(jnp.asarray(np.asarray(u) + step), bounds, rpm)


def _interval_prior(x, fs, rpm, geometry, options) -> dict:
    nan = jnp.asarray(math.nan)
    if not options.interval_prior:
        return {"interval_width": nan, "interval_sigma": jnp.asarray(1.0)}
    iv = entry_exit_interval(x, fs, rpm, bearing_name=geometry)
    if not iv.resolved:
        return {"interval_width": nan, "interval_sigma": jnp.asarray(1.0)}
    sigma = math.hypot(iv.width_std_m, INTERVAL_RELATIVE_ERROR * iv.width_m)
    return {"interval_width": jnp.asarray(iv.width_m), "interval_sigma": jnp.asarray(sigma)}


def _starts(options: IdentifyOptions, bounds: Bounds, rpm: float) -> np.ndarray:
    """The default start plus log-spaced guesses across the box (deterministic)."""
    w0, d0 = options.start
    guesses = [(w0, d0)]
    n_more = max(options.n_starts - 1, 0)
    if n_more:
        rng = np.random.default_rng(0)
        lo = np.log([bounds.width[0], bounds.depth[0]])
        hi = np.log([bounds.width[1], bounds.depth[1]])
        # A Halton-like spread, away from the box edges.
        for k in range(n_more):
            frac = np.array([(k + 0.5) / n_more, ((k * 0.618) % 1.0)]) * 0.8 + 0.1
            frac = np.clip(frac + rng.uniform(-0.02, 0.02, 2), 0.05, 0.95)
            guesses.append(tuple(np.exp(lo + frac * (hi - lo))))
    return np.stack([np.asarray(to_unconstrained(w, d, bounds, rpm, rpm)) for w, d in guesses])


def _optimiser(options: IdentifyOptions) -> optax.GradientTransformation:
    if options.method == "lm":
        # The LM direction, clipped to the trust radius, applied with a unit step.
        return optax.chain(
            optax.clip_by_global_norm(options.trust_radius), optax.scale(-options.learning_rate)
        )
    if options.method == "adam":
        schedule = optax.cosine_decay_schedule(0.1 * options.learning_rate, options.max_iterations)
        return optax.chain(optax.clip_by_global_norm(options.trust_radius), optax.adam(schedule))
    raise ValueError(f"method must be 'lm' or 'adam', got {options.method!r}")


def _at_bound(u: np.ndarray, bounds: Bounds) -> tuple[bool, bool]:
    # u maps to the box through a sigmoid: within 1 % of either edge in log scale.
    s = 1.0 / (1.0 + np.exp(-np.asarray(u[:2], dtype=float)))
    edge = (s < 0.01) | (s > 0.99)
    return bool(edge[0]), bool(edge[1])


def _laplace_std(
    J: np.ndarray, r: np.ndarray, u: np.ndarray, bounds: Bounds
) -> tuple[float, float]:
    """Laplace standard deviations of width and depth (m), from J^T J at the optimum.

    J^T J is inverted on its well-determined eigen-directions only: a parameter that moves the
    loss along a direction with no curvature (d_r beyond the ball's reach, say) is reported
    as inf, while one that lies in the determined directions keeps a finite std.
    """
    m, n = J.shape
    # The residuals are already divided by their expected errors (with the group weights
    # spread over the entries), so sum(r^2) per degree of freedom is the misfit variance;
    # never below 1 / m, the variance of a fit to within the expected errors.
    s2 = max(float(np.sum(r**2)) / max(m - n, 1), 1.0 / m)
    jtj = J.T @ J
    if not np.all(np.isfinite(jtj)):
        return math.inf, math.inf
    eigval, eigvec = np.linalg.eigh(jtj)
    determined = eigval > 1e-10 * max(float(eigval.max()), 1e-300)
    cov = (eigvec[:, determined] / eigval[determined]) @ eigvec[:, determined].T * s2
    # A parameter with a share above 1e-3 in an undetermined direction is undetermined.
    undetermined = np.any(np.abs(eigvec[:, ~determined]) > 1e-3, axis=1)
    out = []
    for i, (lo, hi) in enumerate((bounds.width, bounds.depth)):
        # d physical / d u for p = lo (hi / lo)^sigmoid(u).
        sgm = 1.0 / (1.0 + math.exp(-float(u[i])))
        p = lo * (hi / lo) ** sgm
        dp = p * math.log(hi / lo) * sgm * (1.0 - sgm)
        var = cov[i, i]
        out.append(math.inf if undetermined[i] or var < 0 else math.sqrt(var) * dp)
    return out[0], out[1]
