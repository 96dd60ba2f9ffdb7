"""`IdentifyOptions`: the settings of `identify` (start, budget, window, profile, method)."""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np

from ..antialias import DEFAULT_OVERSAMPLE
from ..defects import OuterRaceDefect, defect_type
from ..geometry import BearingGeometry, bearing
from ..simulate import solver_step
from .features import sideband_resolving_turns
from .methods import AbstractFitMethod, LevenbergMarquardt, fit_method
from .transfer_path import TransferPathFit
from .uncertainty import BootstrapStd, LaplaceStd, ProfileStd

# Default feature windows (s); the inner race's is rounded to whole shaft turns.
OUTER_WINDOW_S = 0.2
INNER_WINDOW_S = 0.5
# The fit's solver step: the finer of FIT_STEP_DEG of shaft rotation and FIT_STEP_S, shrunk to
# a whole number of RK4 steps per internal sample (`simulate.solver_step`): 3 at 12 kHz up to
# 1920 rpm (0.073 deg at 1750 rpm, against the paper's 0.01 deg: 22), 1 at 48 kHz up to
# 2560 rpm. Measured against the paper's step (benchmarks/fit_speed.py: both races, 0.15 mm
# flat defects and 2-3 mm ball-profile spalls, 1200 and 1750 rpm, 12 and 48 kHz, the 6205 and
# 6203), at the step this rule gives in each case the fitted features stay within 3e-5
# (relative, rms per group: a loss change of at most (3e-5 / loss.MODEL_TOLERANCE)^2 = 2e-6),
# the width's Jacobian column within 2e-3 and d_r's within 2e-4 (where d_r moves the features:
# not for the ball-profile spalls). Two steps per 12 kHz internal sample (0.11 deg, 10 us at
# 1750 rpm) are off by 1.7e-3 on an inner-race defect (a loss change of 0.02), one step by up
# to 5e-3.
FIT_STEP_DEG = 0.08
FIT_STEP_S = 7e-6


class WidthGrid(eqx.Module):
    """The loss read across a grid of defect widths, for the further starts of a fit that ends
    above the misfit level (`fit.width_grid`, `fit.refine`).

    The loss is read across the whole search box, from its narrowest start to its widest, at
    widths `step` apart in log width or the interval scan's step apart where that is wider (a
    valley is about 1.5 of those steps wide; `fit.grid_widths`), each at two depths (the ball
    partly into the pit, and at its full drop: measured on `identify/ladder.py`'s 0.82 mm
    outer-race spall at 900 rpm, d_r 40 um against a reach of 21 um, the grid's best lies at
    1.34 mm, loss 1033, at the first depth and at 0.827 mm, loss 83, at the second, and the
    fit from it ends at 0.832 mm, loss 67, against 3.44 mm, loss 636), then around each of its
    `minima` lowest local minima at the interval scan's finer steps, `span` coarse steps
    either side. It reaches below the spalls too: on the same study's 0.54 mm inner-race spall
    at 900 rpm no start of the recording's own lands in its narrow valley (loss 18 at the
    truth); the grid read from 0.8 mm up has its best at 4.3 mm (loss 141), read across the
    box at 0.547 mm (loss 18), and the fit from there ends at 0.548 mm. The grid's `fits` best
    starts are fitted after `IdentifyOptions.refine_starts` of the recording's own, besides
    them (`fit.refine`).

    Attributes:
        step: the coarse grid's spacing in log width where that is wider than the interval
            scan's step (0.025: 2.5 %; a spall's valley in width spans 3-20 % where noise or
            the band the features read is narrow, measured in docs/identification.md).
        minima: the coarse grid's lowest local minima scanned finely.
        span: the fine scan's half-range, in coarse steps.
        fits: the grid's best-ranked starts fitted (outside the finished fits'
            neighbourhoods, as `refine`'s others).
    """

    step: float = eqx.field(static=True, default=0.025)
    minima: int = eqx.field(static=True, default=3)
    span: float = eqx.field(static=True, default=2.0)
    fits: int = eqx.field(static=True, default=1)


class IdentifyOptions(eqx.Module):
    """Settings of `identify` (all static).

    Attributes:
        start: (width m, depth m) of the default start.
        n_starts: initial guesses evaluated (vmapped); the default start is one of them.
            With 1 the fit starts from `start` alone: no spread and no interval scan.
        max_iterations: iteration budget.
        sim_duration: simulated seconds per loss evaluation (after `settle`), which is also
            the window the recording's features are averaged over; None: 0.2 s for an outer-
            race fault (periodic at BPFO) and, for an inner-race one, the whole number of
            shaft turns at the nominal speed closest to 0.5 s, or more where the bearing's
            sidebands need them (`features.sideband_resolving_turns`: 38 for the 6203, 1.3 s
            at 1750 rpm). The inner race's impacts move through the load zone once per shaft
            turn, so a window's features depend on the shaft phase it starts at unless it
            spans whole turns (the Hann window's squared weights then have no component at
            the turn's harmonics).
        settle: seconds simulated and dropped before each evaluation.
        step_deg: solver step (degrees of shaft rotation) of the fit's evaluations; None:
            the finer of `FIT_STEP_DEG` and `FIT_STEP_S` (`fit_substeps`), coarser than
            `simulate`'s 0.01 deg (the paper's) where the features do not tell the two apart
            (docs/identification.md). Any step may be asked for.
        profile: the defect profile fitted: "flat" (the paper's) or "ball" (d_r capped at
            the drop a ball can reach into a pit narrower than itself, `defects.ball_drop`).
        coherent_raw_lines: read the raw-spectrum lines that one window does not measure
            to 30 % from the recording's whole length (True: far above sensor noise), or average
            every line over the windows like the other features (False: for a recording whose
            speed wanders); see `recording_features`.
        interval_prior: where the recording resolves an entry-exit interval
            (`interval.entry_exit_interval`), add the model-free width it implies to the loss
            as one residual, (width - w_interval) / sigma with sigma = 10 % of it and the
            read-out's resolution; with a `transfer_path`, read with the phase of its start
            (or of its fixed path) taken out (`entry_exit_interval(path_response=...)`). Off
            by default: for a recording of this model the spectral
            features are far more precise; on real records they are confounded by the
            transfer path, and the interval is not.
        interval_scan: the most extra starts scanned across the widths around each of the
            highest peaks of a long defect's entry-exit autocorrelation (see `fit`); 0: none
            (nor with `n_starts` 1).
        width_grid: the loss read across a grid of spall widths (`WidthGrid`) for the
            further starts, where the box reaches millimetres and the fit from the best
            start ends above the misfit level (nor with `n_starts` 1 or `refine_starts` 0);
            None: none.
        refine_starts: the most further starts fitted where the fit from the best-ranked start
            ends above the misfit level (`result.MISFIT_LOSS`; in `identify_many`'s fits alone
            also above `result.SET_OUTLIER_RATIO` times the median of the set's others): the
            next-best ranked starts whose width lies outside every finished fit's neighbourhood
            (`fit.refine`), until one ends below that level; a further fit is kept where
            its loss is lower by more than the kept fit's 2-std rise (as `ProfileStd` reads
            it). Before them, in `identify`, one more from the best-ranked start behind the
            fitted path's other start, where the recording's spectrum read two
            (`fit.other_path_start`). 0: none. A fit that ends below it runs no further start.
        transfer_path: the transfer path from the housing to the sensor fitted with the
            defect (`transfer_path.TransferPathFit`: a few modes, started from the
            recording's PSD peaks); None: the simulated channel is compared as it is.
        method: the fit method, `LevenbergMarquardt()` (the default) or `Adam()`, or its
            name "lm" or "adam" (see `methods`).
        std: how the reported std is estimated: `LaplaceStd()` (the default: the curvature
            at the optimum), `BootstrapStd()` (a parametric bootstrap of noise draws at the
            estimate, never below the Laplace std) or `ProfileStd()` (the loss along width and
            d_r out to the box's edges: inf where it stays within its 2-std rise up to an
            edge, never below the Laplace std); see `uncertainty`.
        rtol: convergence: relative loss decrease per iteration.
        step_tol: convergence: step size in the unconstrained parameters.
    """

    start: tuple[float, float] = (0.3e-3, 3e-6)
    n_starts: int = 5
    max_iterations: int = 25
    sim_duration: float | None = None
    settle: float = 0.05
    step_deg: float | None = None
    profile: str = "flat"
    coherent_raw_lines: bool = True
    interval_prior: bool = False
    interval_scan: int = 32
    width_grid: WidthGrid | None = WidthGrid()
    refine_starts: int = 2
    transfer_path: TransferPathFit | None = None
    method: AbstractFitMethod = eqx.field(default=LevenbergMarquardt(), converter=fit_method)
    std: LaplaceStd | BootstrapStd | ProfileStd = LaplaceStd()
    rtol: float = 1e-4
    step_tol: float = 1e-3

    def substeps(self, rpm: float, fs: float) -> int:
        """RK4 steps per internal sample of the fit's evaluations at speed `rpm` (rev/min, the
        fastest searched) and sample rate `fs` (Hz)."""
        if self.step_deg is not None:
            return solver_step(rpm, fs, self.step_deg, DEFAULT_OVERSAMPLE)[0]
        return fit_substeps(rpm, fs)

    def window_seconds(
        self, fault: str, rpm: float, geometry: BearingGeometry | str = "6205"
    ) -> float:
        """Seconds simulated per evaluation (and the recording's feature window) for a
        recording at nominal speed `rpm` (rev/min) of bearing `geometry`: for an inner-race
        fault, at least the turns that resolve its sidebands (`sideband_resolving_turns`)."""
        if self.sim_duration is not None:
            return float(self.sim_duration)
        if defect_type(fault) is OuterRaceDefect:
            return OUTER_WINDOW_S
        turn = 60.0 / rpm
        turns = max(round(INNER_WINDOW_S / turn), 1, sideband_resolving_turns(bearing(geometry)))
        return turns * turn

    def shared_window_samples(
        self, fault: str, rpms, fs: float, geometry: BearingGeometry | str = "6205"
    ) -> int:
        """One window (samples at `fs`, Hz) for recordings of one rig at nominal speeds `rpms`
        (rev/min), so that their fits share one compiled simulation and evaluation (the
        window's length is their shape): `window_seconds`' own where the speeds agree on it
        (always for an outer-race fault or a given `sim_duration`); otherwise, for an inner
        race, the length between the shortest and the longest of their own windows that
        comes closest to whole shaft turns at every speed (the smallest largest distance,
        in turns; ties to the shorter), and at least the turns that resolve the sidebands
        (`sideband_resolving_turns`) at the slowest speed.

        Why a fraction of a turn may be given up: in whole turns the Hann window's squared
        weights have no component at the shaft rate's harmonics (the features do not depend
        on the shaft phase a window starts at) and a line's +-fr sidebands fall on its
        spectrum's zeros. A fraction q of a turn off, in m turns, both are of order
        sin(pi q) / m^3 or smaller: at q = 0.3, m = 15, the squared weights' component at fr is
        1.3e-6 of their mean and a sideband leaks 7e-5 of its amplitude into the line it
        flanks, far below a feature's noise error. Measured at the truth of noise-free 0.6 s
        inner-race recordings at 12 kHz (the 6205, 1726.1 and 1795.1 rpm: 14.22 and 14.78
        turns in their shared 5930 samples), the loss is 5.2e-4 and 1.17e-3, against 6.7e-4
        and 1.13e-3 in their own 14 and 15 turns. The 12 speeds of 1720-1797 rpm of
        `identify/same_rig.py --part scale` are at most 0.32 turn from whole in theirs. The
        sideband criterion holds in fractional turns too: the window's length sets its main
        lobe, not the count of turns.
        """
        rpms = [float(r) for r in rpms]
        own = sorted({round(self.window_seconds(fault, r, geometry) * fs) for r in rpms})
        if len(own) == 1:
            return int(own[0])
        resolving = sideband_resolving_turns(bearing(geometry)) * 60.0 / min(rpms) * fs
        lo = max(own[0], math.ceil(resolving - 1e-9))
        lengths = np.arange(lo, max(own[-1], lo) + 1)
        turns = lengths[:, None] * np.asarray(rpms)[None, :] / (60.0 * fs)
        off = np.max(np.abs(turns - np.round(turns)), axis=1)
        return int(lengths[int(np.argmin(off))])


def fit_substeps(rpm: float, fs: float) -> int:
    """RK4 steps per internal sample of the fit's default step at `rpm` (rev/min) and `fs`
    (Hz): the fewest for a step at most `FIT_STEP_DEG` and at most `FIT_STEP_S`."""
    by_angle = solver_step(rpm, fs, FIT_STEP_DEG, DEFAULT_OVERSAMPLE)[0]
    by_time = math.ceil(1.0 / (DEFAULT_OVERSAMPLE * fs * FIT_STEP_S) - 1e-9)
    return max(by_angle, by_time, 1)
