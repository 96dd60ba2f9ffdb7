"""Fitting defect width and extra clearance d_r to a recording, through the simulator.

Method (documented choice): Levenberg-Marquardt on the residuals of `loss.residuals`, with
the Jacobian by forward-mode differentiation through the RK4 solver (two or three
parameters: forward mode costs a few forward runs and no tape). The damped Gauss-Newton
direction goes through an optax chain that clips it to a trust radius in the unconstrained
parameters and scales it; a step that does not lower the loss is rejected and the damping
raised, one that does lowers it (`methods.LevenbergMarquardt`; `methods.Adam` is plain
gradient descent, for comparison). The residuals' noise errors are taken at the model's
prediction and renewed after every accepted step (iteratively reweighted least squares,
`loss.expected_features`): taken at the recorded values, they would weight up whatever noise
pushed down and bias d_r.

The recording's features are averaged over windows as long as the simulated one
(`features.recording_features`), so model and recording are read alike; the evaluation is
jitted once per recording shape (`problem`).

Multi-start: the loss at several initial guesses is evaluated by one forward solver run each
(no tangents: about 0.4 of a Jacobian run, measured), and the fit starts from the best. The guesses
are the default start, a spread
across the search box and, where the box reaches past `SCAN_MIN_WIDTH` (a spall of
millimetres), widths scanned around the highest few peaks of the recording's entry-exit
autocorrelation (`_interval_scan`): a long defect's loss is a narrow valley in width (the
entry and exit events' spectra beat at 1 / interval, so a few per cent off the width the
lines' pattern is another one), which a spread across the box does not find. The loss at a start
far from the optimum does not order the valleys by their minima, so where the fit from the best
start ends above the misfit level (`result.MISFIT_LOSS`; in `identify_many`'s fits alone, also
far above the median of the set's others, `result.SET_OUTLIER_RATIO`), further fits follow: in
`identify` first from the best start behind the transfer path's other start, where the
recording's spectrum read two (`other_path_start`), then from the next-best ranked starts
whose widths lie outside the finished fits' neighbourhoods, at most
`IdentifyOptions.refine_starts` of them, and besides them from the best of a grid of widths
across the box scanned finely around its lowest minima (`width_grid`: the autocorrelation
need not peak near a spall's width), until one ends below that level, and a further fit is
kept where its loss is lower by more than the kept fit's 2-std rise (`refine`); a fit that ends
below the level runs from its best start alone.

Stopping: the relative loss decrease and the step both fall below tolerances (converged),
or the iteration budget runs out (not converged). Uncertainty: the Laplace / Gauss-Newton
covariance s^2 (J^T J)^-1 at the optimum (`uncertainty.laplace_std`), mapped to physical
units through the bounded parameterisation, or with `IdentifyOptions(std=BootstrapStd())` the
larger of it and a parametric bootstrap's (`bootstrap_landings`: noise draws of the model at the
estimate, each read by one Gauss-Newton step), or with `ProfileStd()` the larger of it and the
loss's 2-std interval along each parameter out to the box's edges (`profile_losses`; inf where
the loss stays within it up to an edge).
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._precision import float64_by_default
from ..defects import max_drop
from ..geometry import BearingGeometry
from ..model import ModelParameters
from .features import FeatureSpec
from .fit_model import FitModel
from .interval import BAND_HI_FRACTION, DEFAULT_MAX_WIDTH, interval_candidates, rolling_speed
from .loss import LossWeights
from .options import IdentifyOptions
from .parameters import Bounds, DefectEstimate, to_physical, to_unconstrained
from .problem import Evaluator, _recording_features
from .result import MISFIT_LOSS, Identification, set_outlier
from .uncertainty import (
    PROFILE_SIGMAS,
    ProfileStd,
    at_bound,
    bootstrap_method,
    bootstrap_std,
    dphysical_du,
    laplace_std,
    largest,
    model_recording,
    noise_draws,
    parabola_vertices,
    profile_depth_rows,
    profile_offsets,
    profile_reach,
    profile_std,
    residual_variance,
)

# Extra start k of n sits at (k + 1/2) / n of the box's log width range and at k START_GOLDEN
# mod 1 of its log depth range (a golden-ratio sequence: any number of starts spreads evenly),
START_GOLDEN = 0.618
# scaled into the middle 80 % of the box (from START_OFFSET on), away from the edges, where the
# sigmoid parameterisation is flat,
START_SPAN = 0.8
START_OFFSET = 0.1
# then moved by up to 2 % of the box (seeded) and kept within 5-95 % of it.
START_JITTER = 0.02
START_LIMITS = (0.05, 0.95)
START_SEED = 0
# A relative decrease below `rtol` counts as converged only with a step below this many
# `step_tol` (a slow, long step is still going somewhere).
SLOW_STEP_FACTOR = 10
# The interval scan: around each of the SCAN_PEAKS highest peaks of the entry-exit
# autocorrelation at widths above SCAN_MIN_WIDTH (the widest the default read-out searches;
# below it the spread across the box finds the valley), over SCAN_RANGE times the peak's
# width (a spall's entry-exit peak reads 0.78-0.94 of its width, the ball profile's gradual
# entry and exit shortening it; measured on 12 spalls of 1-4 mm at 600-1800 rpm, where it was
# among the 4 highest in 10), in width steps of the distance the contact point rolls in
# 1 / (SCAN_STEPS_PER_PERIOD f_hi), f_hi the highest frequency the features read (a valley is
# about 1 / (2 f_hi) of interval wide, measured).
SCAN_MIN_WIDTH = DEFAULT_MAX_WIDTH
SCAN_PEAKS = 4
SCAN_RANGE = (0.95, 1.35)
SCAN_STEPS_PER_PERIOD = 3.0
# The width grid's fine scan (`width_grid`): at most this many widths around each minimum.
GRID_FINE_MOST = 32
# The width grid's losses are read in vmapped batches of this many rows, split over the devices
# (a multiple of 1, 2, 4 and 8 devices: no padding there). Against one forward run per row, the
# coarse grid's 178-308 rows at 12-51.2 kHz took 2.6-3.1 times less time on a 2-core CPU with
# one host device per core (`benchmarks/fit_speed.py --part grid`).
GRID_BATCH_ROWS = 8
# The grid's depth rules, in the order `coarse_grid` reads them: the scan's (the ball partly
# into the pit), then the ball's full drop (`_scan_rows(full_drop=...)`).
GRID_FULL_DROPS = (False, True)
# Refining (`refine`): in `identify_many`, a recording's fit alone counts as out of its valley
# only above `result.SET_OUTLIER_RATIO` times the median of the set's other fits alone. A further
# start is fitted only where its width lies outside every finished fit's neighbourhood: the
# widths from the fit's start to its end, widened by REFINE_APART in log width (measured on
# `identify/same_rig.py --part scale`: starts at 1.30, 1.31, 1.39 and 1.49 mm all end at
# 1.416 mm, truth 0.82 mm).
REFINE_APART = 0.1
_TINY = 1e-300


# The host-side arithmetic of a fit, each piece one compiled program (called eagerly, jnp
# compiles one small program per operation the first time it meets each: 83 in one fit,
# a few seconds of a cold one). The numbers are passed as arrays, so that one program serves
# every value.
_to_unconstrained = eqx.filter_jit(to_unconstrained)
_to_physical = eqx.filter_jit(to_physical)
_max_drop = jax.jit(max_drop)


@eqx.filter_jit
def _update(method, max_iterations: int, direction, opt_state, u):
    """The optimiser's step from `direction` at u: (trial, updates, new state)."""
    updates, new_state = method.optimiser(max_iterations).update(direction, opt_state, u)
    return optax.apply_updates(u, updates), updates, new_state


def unconstrained(width, depth, bounds: Bounds, rpm: float) -> np.ndarray:
    """`to_unconstrained(width, depth, bounds, rpm, rpm)` through one compiled program (the
    numbers as float64 arrays, so that Python and NumPy floats share it)."""
    width, depth, rpm = (jnp.asarray(np.float64(v)) for v in (width, depth, rpm))
    return np.asarray(_to_unconstrained(width, depth, bounds, rpm, rpm))


def physical(u, bounds: Bounds, rpm: float) -> DefectEstimate:
    """`to_physical(u, bounds, rpm)` through one compiled program."""
    return _to_physical(jnp.asarray(u), bounds, jnp.asarray(rpm))


@float64_by_default
def identify(
    signal,
    fs: float,
    rpm: float,
    *,
    fault: str,
    bearing: BearingGeometry | str = "6205",
    model: FitModel | None = None,
    params: ModelParameters | None = None,
    bounds: Bounds | None = None,
    weights: LossWeights | None = None,
    options: IdentifyOptions | None = None,
    spec: FeatureSpec | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Identification:
    """Estimate the width and extra clearance d_r of an outer- or inner-race defect.

    Args:
        signal: the recording (1-D, any units: the loss is free of the transfer path).
        fs: its sample rate (Hz). rpm: the shaft speed (rev/min).
        fault: "outer" or "inner".
        bearing: the bearing (default: the 6205).
        model: the model fitted (`FitModel`: `FitModel.rig()` for a real rig); it gives
            `params`, `bounds` and `weights` where they are None and sets the options'
            profile, interval prior and transfer path (`FitModel.settle`). None: the paper's
            model as `params`, `bounds`, `weights` and `options` say.
        params: the simulator's parameters (None: `ModelParameters()`).
        bounds: the search box (and whether the speed is fitted); None:
            `Bounds.for_bearing(bearing, fault)`, from 0.05 mm to just below the ball
            spacing, and up to the depth a ball reaches at that width.
        weights: the feature groups' weights in the loss (None: `LossWeights()`).
        options: see `IdentifyOptions` (None: its defaults).
        spec: the features read (default: `FeatureSpec.for_recording`).
        progress: called as progress(iteration, loss) after each iteration (iteration 0:
            the start chosen; again for each further start fitted, `other_path_start` and
            `refine`).
    """
    t_start = time.perf_counter()
    fs, rpm = float(fs), float(rpm)
    params, bounds, weights, options = fit_settings(
        model, bearing, fault, params, bounds, weights, options
    )
    # The solver's programs compile in the background while the recording is read.
    evaluator = Evaluator.create(
        signal, fs, rpm, fault, bearing, params, bounds, weights, options, spec,
        compile_in_background=True,
    )  # fmt: skip
    starts = _starts(options, bounds, rpm)
    scan = _interval_scan(signal, fs, rpm, evaluator.problem.geometry, bounds, options)
    starts = evaluator.with_path(np.concatenate([starts, scan]) if len(scan) else starts)
    evaluator.wait_compiled()
    if options.refine_starts > 0 and _reads_grid(options):
        # The width grid's program compiles on a free core while the first fit runs.
        evaluator = evaluator.with_batch_program(GRID_BATCH_ROWS)
    losses = _start_losses(evaluator, starts)
    first = _minimise(evaluator, starts[int(np.argmin(losses))], options, progress)
    evaluator, starts, losses, first, switched = other_path_start(
        evaluator, signal, starts, losses, first, options, progress
    )
    (u, ev, history, converged), refined = refine(
        evaluator, starts, losses, first, options, progress
    )
    refined += switched
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    own = np.asarray(u)[: bounds.n_params]
    laplace = laplace_std(J, r, u, bounds)
    parts = {"laplace": laplace}
    if bootstrap_method(options.std) is not None:
        landings = bootstrap_landings([evaluator], [u], [np.size(signal)], options)
        parts["bootstrap"] = bootstrap_std(landings, np.asarray(u), bounds, laplace)
    if isinstance(options.std, ProfileStd):
        threshold = PROFILE_SIGMAS**2 * residual_variance(r, len(u))
        parts["profile"] = profile_losses(evaluator, u, laplace, threshold, options)
    path = evaluator.problem.path(jnp.asarray(u))
    return result(
        evaluator, ev, own, largest(parts), bounds, rpm, history, converged, t_start,
        path=path, laplace=laplace, std_method=options.std.name, std_parts=parts,
        refined_starts=refined,
    )  # fmt: skip


def _reads_grid(options: IdentifyOptions) -> bool:
    """Whether `width_grid` reads a grid under `options` (one is set, and more than one start)."""
    return options.width_grid is not None and options.n_starts > 1


def needs_refining(loss: float, median: float | None = None) -> bool:
    """Whether a fit that ended at `loss` may have missed its recording's valley: above the
    misfit level (`result.MISFIT_LOSS`; a fit within the noise of the model's own recording
    ends near 1) and, where `median` is given (the median final loss of the set's other fits
    alone, `identify_many`), above `result.SET_OUTLIER_RATIO` times it: on a rig the model
    reproduces only to a common misfit, every fit ends above the misfit level, and only the
    recordings far above the rest sit in another valley."""
    if median is None or not math.isfinite(median):
        return loss > MISFIT_LOSS
    return set_outlier(loss, median)


def other_path_start(
    evaluator: Evaluator,
    signal,
    starts: np.ndarray,
    losses: np.ndarray,
    fit: tuple,
    options: IdentifyOptions,
    progress=None,
) -> tuple[Evaluator, np.ndarray, np.ndarray, tuple, int]:
    """Where `fit` (from the best-ranked of `starts`, ranked by their `losses`) ends above
    `needs_refining`'s level and the recording gave the fitted path another start
    (`Evaluator.other_path_starts`: the other reading of its spectrum), the defect's starts are
    ranked again behind that path and fitted from the best; that fit replaces `fit`, with the
    evaluator, starts and losses behind its path, where its loss is lower by more than `fit`'s
    2-std rise (`_significant_drop`). None with `options.refine_starts` 0; otherwise these
    fits come before and besides `refine`'s. Returns the evaluator, starts, losses and fit
    kept, and the number of further fits.

    The path's start is chosen by the loss at the default defect start, which far from the
    defect's valley can prefer the wrong reading (measured on `identify/coverage.py`'s 12 kHz
    case 17, a 1.13 mm inner-race spall behind a 3.7 kHz resonator at 3 dB: the fit behind the
    reading over the housing's strong band ends at +158 % and loss 29, behind the whole band's
    at +5.8 % and loss 5.0)."""
    others = evaluator.other_path_starts if options.refine_starts > 0 else ()
    kept, tried = (evaluator, starts, losses, fit), 0
    rows = np.asarray(starts)[:, : evaluator.problem.bounds.n_params]
    for start in others:
        if not needs_refining(kept[3][2][-1]):
            break
        other = evaluator.with_path_start(start, signal, options)
        other_starts = other.with_path(rows)
        other_losses = _start_losses(other, other_starts)
        other_fit = _minimise(other, other_starts[int(np.argmin(other_losses))], options, progress)
        tried += 1
        if _replaces(other_fit, kept[3]):
            kept = (other, other_starts, other_losses, other_fit)
    return (*kept, tried)


def refine(
    evaluator: Evaluator,
    starts: np.ndarray,
    losses: np.ndarray,
    fit: tuple,
    options: IdentifyOptions,
    progress=None,
    median: float | None = None,
) -> tuple[tuple, int]:
    """The fit kept from `starts` (rows, ranked by their `losses` at the start) and the
    number of further starts fitted: `fit` (`_minimise`'s, from the best-ranked start) where
    it ends below `needs_refining`'s level (`median` as there); else fits from the next-best
    ranked starts follow, at most `options.refine_starts`, and then, besides them, from the
    `WidthGrid.fits` best of the width grid (`width_grid`, read only here), until one ends
    below that level; a further fit replaces the one kept only where its loss is lower by
    more than the kept fit's 2-std rise (`_significant_drop`). The grid's starts are for
    refining only, and come last:
    - A grid start's loss, read at the scans' depth, can rank above the start a small
      defect's fit needs while the fit from it ends higher (`identify/coverage.py`'s 48 kHz
      case 1, a 0.56 mm inner-race defect at 20 dB: from a grid start +398 % at loss 101,
      from the spread -14 % at 2.4), and on a rig the model misfits a spall's valley can lie
      lower than a small defect's by less than the misfit's 2-std rise (CWRU 130: 3063 at
      1.74 mm against 3100 at 0.10 mm, nominal 0.178 mm).
    - By rank alone its hundred starts in many valleys would take every further fit; and a
      fit kept first stays unless a later one ends significantly lower, so fitted first it
      would keep CWRU 108 (nominal 0.178 mm) at 2.10 mm and loss 2533, where the third-ranked
      of its own starts ends at 0.24 mm and 2350.

    A start is skipped
    where its width lies within a finished fit's neighbourhood (from that fit's start to its
    end, widened by `REFINE_APART` in log width: it would end in the same valley), or its
    loss is not finite.

    The ranking is by the loss at each start, which far from the optimum does not order the
    valleys by their minima (on `identify/same_rig.py --part scale` two recordings' best-ranked
    starts, at 1.3 mm, end at 1.42 and 1.35 mm and losses 278 and 441; their fourth- and
    second-ranked, the first outside that neighbourhood, end at 0.82 and 0.67 mm, the truth
    within 2 %, and losses 25)."""
    if options.refine_starts < 1 or not needs_refining(fit[2][-1], median):
        return fit, 0
    order = np.argsort(losses, kind="stable")
    grid, grid_losses = width_grid(evaluator, options)
    grid_fits = 0 if options.width_grid is None else options.width_grid.fits
    # (row, its loss, 0 for the recording's own starts or 1 for the grid's), in fitting order.
    candidates = [(starts[i], losses[i], 0) for i in order[1:]]
    candidates += [(grid[i], grid_losses[i], 1) for i in np.argsort(grid_losses, kind="stable")]
    budget, done = [options.refine_starts, min(grid_fits, len(grid))], [0, 0]
    best = fit
    spans = [_neighbourhood(evaluator, starts[order[0]], fit[0])]
    for row, loss, kind in candidates:
        if done == budget or not needs_refining(best[2][-1], median):
            break
        if done[kind] >= budget[kind] or not np.isfinite(loss):
            continue
        width = _width(evaluator, row)
        if any(lo <= width <= hi for lo, hi in spans):
            continue
        other = _minimise(evaluator, row, options, progress)
        done[kind] += 1
        spans.append(_neighbourhood(evaluator, row, other[0]))
        if _replaces(other, best):
            best = other
    return best, sum(done)


def _replaces(other: tuple, kept: tuple) -> bool:
    """Whether a further fit `other` replaces the fit `kept` (`_minimise`'s tuples): its final
    loss is lower by more than `kept`'s 2-std rise (`_significant_drop`)."""
    return other[2][-1] < kept[2][-1] - _significant_drop(kept)


def _significant_drop(fit: tuple) -> float:
    """The loss drop that `fit`'s own misfit cannot explain: its profile's 2-std rise
    (`PROFILE_SIGMAS`^2 times its residual variance, as `profile_losses` reads it). Between fits
    of a model that does not reproduce the recording, a loss lower by less says nothing about
    which valley holds the defect (CWRU 234: 2.57e3 at 0.48 mm against 2.53e3 at 0.22 mm, truth
    0.53 mm, a drop of 40 against a rise of about 80)."""
    u, ev = fit[0], fit[1]
    return PROFILE_SIGMAS**2 * residual_variance(np.asarray(ev.residuals), np.size(u))


def _width(evaluator: Evaluator, u) -> float:
    """The defect width (m) of the fitted vector u."""
    q = evaluator.problem
    return float(physical(np.asarray(u)[: q.bounds.n_params], q.bounds, float(q.rpm)).width)


def _neighbourhood(evaluator: Evaluator, start, end) -> tuple[float, float]:
    """The widths (m) from a fit's start to its end, widened by `REFINE_APART` in log width."""
    lo, hi = sorted((_width(evaluator, start), _width(evaluator, end)))
    return lo * math.exp(-REFINE_APART), hi * math.exp(REFINE_APART)


def fit_settings(model, bearing, fault, params, bounds, weights, options):
    """`identify`'s (params, bounds, weights, options) from its arguments: through
    `FitModel.settle` where a model is given, else the defaults where None is given."""
    if model is not None:
        return model.settle(bearing, fault, params, bounds, weights, options)
    bounds = Bounds.for_bearing(bearing, fault) if bounds is None else bounds
    weights = LossWeights() if weights is None else weights
    options = IdentifyOptions() if options is None else options
    return params, bounds, weights, options


def result(
    evaluator: Evaluator,
    ev,
    own,
    std,
    bounds,
    rpm,
    history,
    converged,
    t_start,
    *,
    loss=None,
    path=None,
    laplace=None,
    std_method="laplace",
    std_parts=None,
    refined_starts=0,
    set_median_loss=None,
) -> Identification:
    """The `Identification` of one recording's fit: its defect's unconstrained values `own`,
    their (width, depth) std, its evaluation `ev` at the optimum; `loss` its own (default: the
    fit's last); `refined_starts` the further starts its fit ran (`refine`); `set_median_loss`
    the median loss of the recordings fitted with it (`identify_many`)."""
    p = physical(own, bounds, rpm)
    return Identification(
        width=float(p.width),
        depth=float(p.depth),
        width_std=std[0],
        depth_std=std[1],
        rpm=float(p.rpm),
        jitter=float(p.jitter),
        loss=history[-1] if loss is None else loss,
        history=np.asarray(history),
        converged=bool(converged and np.isfinite(history[-1])),
        iterations=len(history) - 1,
        seconds=time.perf_counter() - t_start,
        gain=float(ev.gain),
        noise=float(ev.noise),
        envelope_gain=float(ev.envelope_gain),
        raw_gain=float(ev.raw_gain),
        recorded=evaluator.recorded,
        simulated=ev.simulated,
        at_bound=at_bound(own),
        path=path,
        laplace_std=tuple(std) if laplace is None else tuple(laplace),
        std_method=std_method,
        std_parts={} if std_parts is None else {k: tuple(v) for k, v in std_parts.items()},
        refined_starts=int(refined_starts),
        set_median_loss=None if set_median_loss is None else float(set_median_loss),
    )


def _minimise(evaluator: Evaluator, u: np.ndarray, options: IdentifyOptions, progress):
    """The fit loop from u: the final estimate, its evaluation, the loss history (one entry
    per iteration after the start's) and whether the stopping rule was met."""
    method = options.method
    reference, ev, loss = evaluator.at_prediction(u)
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    if progress is not None:
        progress(0, loss)
    optimiser = method.optimiser(options.max_iterations)
    opt_state = optimiser.init(u)
    state = method.init()
    history = [loss]
    converged = False
    for iteration in range(1, options.max_iterations + 1):
        direction = jnp.asarray(method.direction(J, r, state))
        trial, updates, new_state = _update(
            method, options.max_iterations, direction, opt_state, jnp.asarray(u)
        )
        trial = np.asarray(trial)
        trial_simulation, new_ev, new_loss = evaluator.evaluate(trial, reference)
        step = float(np.linalg.norm(np.asarray(updates)))
        if not method.keeps(new_loss, loss):
            history.append(loss)
            state, give_up = method.rejected(state)
            if give_up:
                converged = step < options.step_tol
                break
        else:
            # Both losses with the same errors; then the errors move to the new prediction.
            decrease = (loss - new_loss) / max(loss, _TINY)
            u, opt_state, state = trial, new_state, method.accepted(state)
            reference, ev, loss = evaluator.reweighted(u, trial_simulation, new_ev)
            J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
            history.append(loss)
            slow = 0 <= decrease < options.rtol and step < SLOW_STEP_FACTOR * options.step_tol
            converged = slow or step < options.step_tol
        if progress is not None:
            progress(iteration, loss)
        if converged:
            break
    return u, ev, history, converged


@float64_by_default
def linearised_estimate(
    signal, fs: float, rpm: float, *, fault: str, width: float, depth: float, **settings
) -> DefectEstimate:
    """The estimate one undamped Gauss-Newton step from (width m, depth m): where `identify`
    would end if the residuals were linear in the (unconstrained) parameters.

    Started at the truth of a synthetic recording, its offset from the truth is the fit's
    error to first order, at the cost of one evaluation instead of a fit, so many noise
    draws can tell a bias from scatter (`identify/noise_bias.py`). `settings` are `identify`'s
    keyword arguments but `progress` (bearing, model, params, bounds, weights, options, spec;
    the same defaults); the speed is held at `rpm`.
    """
    bound = inspect.signature(identify).bind(signal, fs, rpm, fault=fault, **settings)
    bound.apply_defaults()
    args = bound.arguments
    if args.pop("progress") is not None:
        raise TypeError("linearised_estimate takes no progress callback")
    fs, rpm = float(fs), float(rpm)
    parts = ("params", "bounds", "weights", "options")
    settled = fit_settings(args.pop("model"), args["bearing"], fault, *(args[k] for k in parts))
    args.update(zip(parts, settled, strict=True))
    bounds = args["bounds"]
    evaluator = Evaluator.create(**{**args, "fs": fs, "rpm": rpm})
    u = jnp.asarray(evaluator.with_path(to_unconstrained(width, depth, bounds, rpm, rpm))[0])
    _, ev, _ = evaluator.at_prediction(u)
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    return to_physical(jnp.asarray(np.asarray(u) + step), bounds, rpm)


def bootstrap_landings(evaluators, us, lengths, options: IdentifyOptions, assemble=None):
    """Where one Gauss-Newton step from the estimate lands for each of `method.draws` noise
    draws of every recording at once (rows: draws; columns: the fitted vector).

    `evaluators[i]` is recording i's (`problem.Evaluator`) at its fitted vector `us[i]`, its
    recording `lengths[i]` samples long; `assemble` joins the recordings' evaluations into the
    fitted vector's Jacobian, residuals and value (None: one recording's own); the draws are
    `options.std`'s (`BootstrapStd`, or `ProfileStd.bootstrap`).
    """
    method = bootstrap_method(options.std)
    if assemble is None:
        (u_one,) = us

        def assemble(parts):
            return np.asarray(parts[0].jacobian), np.asarray(parts[0].residuals), np.asarray(u_one)

    draws = []
    for e, u, n in zip(evaluators, us, lengths, strict=True):
        q, u = e.problem, jnp.asarray(u)
        # `Evaluator.at_prediction`, from this one solver run.
        simulation = e.simulate(u)
        _, first, _ = e.evaluate(u, e.recorded, simulation)
        _, ev, _ = e.reweighted(u, simulation, first)
        clean = model_recording(u, q, int(n))
        xs = noise_draws(clean, ev.gain, ev.noise, q.fs, method.draws, method.seed)
        setting = (q.fs, q.rpm, q.geometry, q.spec, q.n_samples, options.coherent_raw_lines)
        read = [_recording_features(jnp.asarray(x), *setting) for x in xs]
        draws.append((e, u, simulation, read))
    landings = []
    for k in range(method.draws):
        parts = []
        for e, u, simulation, read in draws:
            drawn = Evaluator(e.problem, read[k], e.path_u0)
            _, first, _ = drawn.evaluate(u, read[k], simulation)
            parts.append(drawn.reweighted(u, simulation, first)[1])
        J, r, u0 = assemble(parts)
        step = np.linalg.lstsq(J, -r, rcond=None)[0] if np.all(np.isfinite(J)) else np.nan * u0
        landings.append(u0 + step)
    return np.asarray(landings)


def profile_losses(evaluator: Evaluator, u, laplace, threshold: float, options) -> tuple:
    """The (width, depth) std (m) from the loss along each of them at u (`ProfileStd`): the
    farther end of the interval where the loss stays within `threshold` of its value at u,
    as `uncertainty.profile_std`; inf where it reaches the box's edge. Along the width each
    point's loss is the lowest over d_r (`ProfileStd.depths`, `_lowest_over_depth`), along
    d_r the width is held; the other parameters are held.

    The losses are forward runs with the errors at the recorded values, in vmapped batches
    of the fit's `n_starts` rows (`_batch_losses`; one by one through the compiled evaluation
    where the fit had one start and d_r is held)."""
    u = np.asarray(u, dtype=float)
    bounds = evaluator.problem.bounds
    method = options.std
    pieces = [profile_offsets(u, i, laplace[i], bounds, method.points) for i in range(2)]
    rows = np.concatenate([u[None, :]] + [rows for _, rows in pieces])
    if options.n_starts > 1 or method.depths:
        losses = _batch_losses(evaluator, rows, options)
    else:
        losses = np.asarray([evaluator.evaluate(row, evaluator.recorded)[2] for row in rows])
    rises = losses[1:] - losses[0]
    p0 = dphysical_du(u, bounds)[:, 0]
    width_points = pieces[0][0].size
    if method.depths and width_points:
        lowest = _lowest_over_depth(evaluator, pieces[0][1], float(p0[1]), method.depths, options)
        rises[:width_points] = np.fmin(rises[:width_points], lowest - losses[0])
    out, at = [], 0
    for i, (offsets, _) in enumerate(pieces):
        mine = rises[at : at + offsets.size]
        at += offsets.size
        below, above = offsets < 0, offsets > 0
        reach = [profile_reach(offsets[side], mine[side], threshold) for side in (below, above)]
        out.append(profile_std(float(p0[i]), *reach))
    return out[0], out[1]


def _lowest_over_depth(evaluator: Evaluator, rows: np.ndarray, depth: float, count: int, options):
    """The lowest loss over d_r at each of `rows` (the width moved): `count` values from the
    box's bottom to twice the depth a ball reaches at the row's width or to the estimate's
    `depth` (m), the deeper (`uncertainty.profile_depth_rows`), then the parabola's vertex
    through the lowest three (`uncertainty.parabola_vertices`), in the fit's batches
    (`_batch_losses`)."""
    q = evaluator.problem
    widths = [float(dphysical_du(row, q.bounds)[0, 0]) for row in rows]
    reaches = np.asarray([float(_max_drop(w, q.geometry.ball_diameter)) for w in widths])
    fractions, grid = profile_depth_rows(rows, q.bounds, count, reaches, depth)
    losses = _batch_losses(evaluator, grid.reshape(-1, grid.shape[-1]), options)
    losses = losses.reshape(fractions.shape)
    lowest = np.min(np.where(np.isfinite(losses), losses, np.inf), axis=1)
    vertices = parabola_vertices(fractions, losses)
    curved = np.flatnonzero(np.isfinite(vertices))
    if curved.size:
        at_vertex = np.asarray(rows, dtype=float)[curved].copy()
        at_vertex[:, 1] = np.log(vertices[curved] / (1.0 - vertices[curved]))
        lowest[curved] = np.fmin(lowest[curved], _batch_losses(evaluator, at_vertex, options))
    return lowest


def _starts(options: IdentifyOptions, bounds: Bounds, rpm: float) -> np.ndarray:
    """The default start plus log-spaced guesses across the box (deterministic)."""
    w0, d0 = options.start
    guesses = [(w0, d0)]
    n_more = max(options.n_starts - 1, 0)
    if n_more:
        rng = np.random.default_rng(START_SEED)
        lo = np.log([bounds.width[0], bounds.depth[0]])
        hi = np.log([bounds.width[1], bounds.depth[1]])
        for k in range(n_more):
            frac = np.array([(k + 0.5) / n_more, ((k * START_GOLDEN) % 1.0)])
            frac = frac * START_SPAN + START_OFFSET
            frac = np.clip(frac + rng.uniform(-START_JITTER, START_JITTER, 2), *START_LIMITS)
            guesses.append(tuple(np.exp(lo + frac * (hi - lo))))
    return np.stack([unconstrained(w, d, bounds, rpm) for w, d in guesses])


def _start_losses(evaluator: Evaluator, starts: np.ndarray) -> np.ndarray:
    """The loss at each start (`Evaluator.losses`: one forward run per start; none for a
    single start, which needs no ranking)."""
    if len(starts) == 1:
        return np.zeros(1)
    return evaluator.losses(starts)


def _batch_losses(
    evaluator: Evaluator, rows: np.ndarray, options: IdentifyOptions, size: int | None = None
):
    """The loss at each row, in vmapped batches of `size` rows (default: `options.n_starts`,
    at most the rows' count; `Evaluator.start_losses`: one compiled shape however many rows,
    split over the devices; the last batch padded with its first row)."""
    size = max(min(options.n_starts, len(rows)), 1) if size is None else size
    losses = []
    for lo in range(0, len(rows), size):
        batch = rows[lo : lo + size]
        padded = np.concatenate([batch, np.repeat(batch[:1], size - len(batch), axis=0)])
        losses.append(evaluator.start_losses(padded)[: len(batch)])
    return np.concatenate(losses)


def _interval_scan(signal, fs, rpm, geometry, bounds: Bounds, options: IdentifyOptions):
    """Starts at widths around the entry-exit autocorrelation's `SCAN_PEAKS` highest peaks
    wider than `SCAN_MIN_WIDTH`, read up to the box's widest width (none where there are none,
    with `options.interval_scan` 0, or with one start asked for): `SCAN_RANGE` of each in
    steps a fraction of the loss valley's width, at most `options.interval_scan` per peak,
    each at the geometric mean of the box's lowest depth and the depth a ball reaches at that
    width (the valley shows at any depth the ball is unloaded at, measured)."""
    none = np.zeros((0, bounds.n_params))
    if options.interval_scan < 1 or options.n_starts < 2 or bounds.width[1] <= SCAN_MIN_WIDTH:
        return none
    x = np.asarray(signal, dtype=np.float64)
    peaks = interval_candidates(
        x,
        fs,
        rpm,
        bearing=geometry,
        min_width=SCAN_MIN_WIDTH,
        max_width=bounds.width[1],
        count=SCAN_PEAKS,
    )
    step = _scan_step(geometry, rpm, fs)
    widths = []
    for peak in peaks:
        lo = max(SCAN_RANGE[0] * peak, bounds.width[0])
        hi = min(SCAN_RANGE[1] * peak, bounds.width[1] * START_LIMITS[1])
        if hi > lo:
            n = int(np.clip(np.ceil((hi - lo) / step) + 1, 1, options.interval_scan))
            widths.extend(np.linspace(lo, hi, n))
    if not widths:
        return none
    return _scan_rows(np.asarray(widths), geometry, bounds, rpm)


def _scan_step(geometry, rpm: float, fs: float) -> float:
    """The scans' width step (m): the distance the contact point rolls in
    1 / (`SCAN_STEPS_PER_PERIOD` f_hi), f_hi the highest frequency the features read."""
    return rolling_speed(geometry, rpm) / (SCAN_STEPS_PER_PERIOD * BAND_HI_FRACTION * fs)


def _scan_rows(
    widths: np.ndarray, geometry, bounds: Bounds, rpm: float, *, full_drop: bool = False
) -> np.ndarray:
    """Unconstrained rows at `widths` (m), each at the geometric mean of the box's lowest
    depth and the depth a ball reaches at that width (the valley shows at any depth the ball
    is unloaded at, measured) or, with `full_drop`, at that depth itself within the starts'
    share of the box (`START_LIMITS`): a pit at least that deep, as a real spall is, unloads
    the ball to its full drop whatever its depth beyond."""
    lo, hi = bounds.depth
    drops = [float(_max_drop(w, geometry.ball_diameter)) for w in widths]
    reach = np.minimum(np.asarray(drops), hi)
    if full_drop:
        depths = np.clip(reach, *(lo * (hi / lo) ** np.asarray(START_LIMITS)))
    else:
        depths = np.sqrt(lo * np.maximum(reach, lo))
    pairs = zip(widths, depths, strict=True)
    return np.stack([unconstrained(w, d, bounds, rpm) for w, d in pairs])


def width_grid(evaluator: Evaluator, options: IdentifyOptions) -> tuple[np.ndarray, np.ndarray]:
    """Rows (the path's start appended) across the widths of the search box and the loss at
    each (`options.width_grid`, a `WidthGrid`; none where it is None or with one start): a
    coarse grid (`coarse_grid`, `grid_widths`) from the box's narrowest start to its widest,
    `step` apart in log width or the interval scan's step (`_scan_step`) apart where that is
    wider, each width at two depths, the interval scan's (`_scan_rows`: the ball partly into
    the pit) and the depth a ball reaches (its `full_drop`: a pit at least that deep, as a real
    spall is), then around each of the coarse grid's `minima` lowest local minima (each
    width's lower loss of the two) the interval scan's steps (at most `GRID_FINE_MOST`) across
    `span` coarse steps either side, at the depth rule that gave that minimum; none where the
    coarse grid is already at the scan's step there.

    Unlike the interval scan it needs no peak of the entry-exit autocorrelation: in a
    recording whose events ring at the structure's low modes (the ball profile's gradual entry,
    sensor noise above them), the whitened autocorrelation has none near a spall's width
    (docs/identification.md)."""
    q, grid = evaluator.problem, options.width_grid
    bounds, rpm = q.bounds, float(q.rpm)
    if not _reads_grid(options):
        return np.zeros((0, bounds.n_params + evaluator.path_u0.size)), np.zeros(0)
    step = _scan_step(q.geometry, rpm, float(q.fs))
    widths, coarse = coarse_grid(evaluator, grid.step)
    coarse_losses = np.stack([_grid_losses(evaluator, rows, options) for rows in coarse])
    finite = np.where(np.isfinite(coarse_losses), coarse_losses, np.inf)
    rule_of, lower = np.argmin(finite, axis=0), np.min(finite, axis=0)
    padded = np.concatenate([[np.inf], lower, [np.inf]])
    local = (padded[1:-1] <= padded[:-2]) & (padded[1:-1] <= padded[2:])
    local &= np.isfinite(lower)
    lowest = np.flatnonzero(local)[np.argsort(lower[local], kind="stable")]
    rows, losses = [*coarse], [*coarse_losses]
    for i in lowest[: grid.minima]:
        spacing = widths[i] * math.expm1(grid.step)
        if spacing <= step:
            continue  # the coarse grid is at the scan's step here
        fine_lo = max(widths[i] * math.exp(-grid.span * grid.step), widths[0])
        fine_hi = min(widths[i] * math.exp(grid.span * grid.step), widths[-1])
        n = int(np.clip(np.ceil((fine_hi - fine_lo) / step) + 1, 2, GRID_FINE_MOST))
        full = GRID_FULL_DROPS[rule_of[i]]
        fine = np.linspace(fine_lo, fine_hi, n)
        rows.append(evaluator.with_path(_scan_rows(fine, q.geometry, bounds, rpm, full_drop=full)))
        losses.append(_grid_losses(evaluator, rows[-1], options))
    return np.concatenate(rows), np.concatenate(losses)


def coarse_grid(evaluator: Evaluator, log_step: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """The width grid's coarse widths (m; `grid_widths` from the box's narrowest start to its
    widest, `log_step` apart in log width or the interval scan's step) and its rows at them
    (the path's start appended), at the scan's depth rule and at the ball's full drop, in turn
    (`_scan_rows`)."""
    q = evaluator.problem
    bounds, rpm = q.bounds, float(q.rpm)
    lo, hi = bounds.width
    step = _scan_step(q.geometry, rpm, float(q.fs))
    widths = grid_widths(lo * (hi / lo) ** START_LIMITS[0], hi * START_LIMITS[1], log_step, step)
    rows = [
        evaluator.with_path(_scan_rows(widths, q.geometry, bounds, rpm, full_drop=full))
        for full in GRID_FULL_DROPS
    ]
    return widths, rows


def _grid_losses(evaluator: Evaluator, rows: np.ndarray, options: IdentifyOptions) -> np.ndarray:
    """The width grid's losses at `rows`, in vmapped batches of `GRID_BATCH_ROWS` split over
    the devices (`_batch_losses`; its program compiled while the first fit runs,
    `Evaluator.with_grid_program`)."""
    return _batch_losses(evaluator, rows, options, size=GRID_BATCH_ROWS)


def grid_widths(lo: float, hi: float, log_step: float, min_step: float) -> np.ndarray:
    """Widths (m) from `lo` to at most `hi`, each the one before times exp(`log_step`) or
    plus `min_step`, whichever is further: a valley of the loss in width is a few per cent
    wide or, where the features' band resolves less, about 1.5 scan steps (`_scan_step`), so
    a grid finer than both reads no valley more (docs/identification.md)."""
    widths = [lo]
    while (wider := widths[-1] + max(widths[-1] * math.expm1(log_step), min_step)) <= hi:
        widths.append(wider)
    return np.asarray(widths)
