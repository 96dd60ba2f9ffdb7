"""`Identification`: what `identify` returns, and what a user should know before trusting it."""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np

from .features import Features
from .transfer_path import TransferPath

# Relative std of d_r above which `Identification.warnings` calls it loose.
LOOSE_DEPTH = 0.2
# Loss above which `Identification.warnings` calls the fit a misfit: each feature group
# contributes about 1 when the model reproduces a recording to its errors.
MISFIT_LOSS = 10.0
# In a set of recordings fitted together (`identify_many`), a recording whose loss exceeds this
# many times the median of the others' (`many.others_medians`) is far from the rest: another
# rig, or a fit in another valley of the loss (measured on the 12 recordings of
# `identify/same_rig.py --part scale`: fits alone that found their valley end at 0.5-1.2 times
# the median, 40; three in other valleys at 6.9-11 times it). It triggers both a further
# start (`fit.needs_refining`) and a warning.
SET_OUTLIER_RATIO = 3.0


def set_outlier(loss: float, median: float | None) -> bool:
    """Whether a fit of a set that ended at `loss` lies far from the rest: above the misfit
    level and `SET_OUTLIER_RATIO` times `median`, the others' median loss (False without
    one: a fit of one recording, or a set whose other losses are not finite)."""
    if median is None or not math.isfinite(median):
        return False
    return loss > MISFIT_LOSS and loss > SET_OUTLIER_RATIO * median


class Identification(eqx.Module):
    """Result of `identify`, SI units (m, m, rpm).

    Attributes:
        width, depth: the estimate; width_std, depth_std: their standard deviations, by
            `std_method` ("laplace" or "bootstrap", `IdentifyOptions.std`); inf where the
            recording does not determine the parameter.
        rpm: the speed used (fitted when `Bounds.rpm_tolerance` > 0).
        loss: final loss; history: loss per iteration (first entry: at the start).
        converged: whether the stopping rule was met within the budget.
        iterations: iterations run. seconds: wall time.
        gain, noise: closed-form transfer gain and white-noise level at the optimum.
        envelope_gain: the envelope lines' gain (`gain` unless `LossWeights.envelope_gain`
            is "own"). raw_gain: the raw lines' (`gain` times the fitted coherence where
            `LossWeights.raw_coherence` is "fitted"; None: `gain`).
        recorded, simulated: features of the recording and of the fitted simulation.
        at_bound: (width, depth): whether each estimate sits on its search box's edge
            (within 1 % of the box, in log scale).
        path: the transfer path at the optimum (`IdentifyOptions.transfer_path`), or None.
        laplace_std: (width, depth) Laplace std (m), from the curvature at the optimum alone.
        std_parts: the (width, depth) std (m) of each method computed, by name ("laplace",
            "bootstrap", "profile"); the reported one is the largest.
        jitter: the impacts' rms timing jitter (s) where it is fitted (`Bounds.jitter`), else 0.
        refined_starts: the starts fitted beyond the best-ranked one because its fit ended
            above the misfit level (in `identify_many`'s fits alone, also far above the median
            of the set's others; `IdentifyOptions.refine_starts`); 0 for a fit that ended below it.
        set_median_loss: in `identify_many`'s results, the median of the losses of the other
            recordings fitted with it (None for a fit of one recording).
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
    envelope_gain: float
    recorded: Features
    simulated: Features
    at_bound: tuple[bool, bool] = (False, False)
    path: TransferPath | None = None
    laplace_std: tuple[float, float] = (math.nan, math.nan)
    std_method: str = "laplace"
    std_parts: dict = eqx.field(default_factory=dict)
    jitter: float = 0.0
    raw_gain: float | None = None
    refined_starts: int = 0
    set_median_loss: float | None = None

    @property
    def raw_coherence(self) -> float:
        """The raw lines' coherence, raw_gain / gain (1 unless fitted)."""
        if self.raw_gain is None or self.gain <= 0:
            return 1.0
        return self.raw_gain / self.gain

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
                    f"the {name} is not determined by this recording (the loss does not rise"
                    " above its noise along it, up to the search box's edge: infinite std)"
                )
        median = self.set_median_loss
        if set_outlier(self.loss, median):
            out.append(
                f"this recording fits {self.loss / median:.3g} times worse than the median of"
                " the other recordings fitted with it: it may come from another rig, or its fit"
                " sit in another valley of the loss (fit it alone, or the set without it)"
            )
        if self.loss > MISFIT_LOSS:
            out.append(
                f"the simulation does not reproduce this recording's features (loss"
                f" {self.loss:.3g}; fits of the model's own recordings end near 1 or below):"
                " the estimates and their std describe the best misfit, not the defect (on a"
                " real rig the transfer path and slip shape the spectra)"
            )
            return out
        loose = math.isfinite(self.depth_std) and not self.at_bound[1]
        if loose and self.depth_std > LOOSE_DEPTH * self.depth:
            out.append(
                f"d_r is determined to +-{100 * self.depth_std / self.depth:.0f} % only: it rests"
                " on the weakest raw-spectrum lines, which sensor noise buries; a longer"
                " recording sharpens it"
            )
        return out

    def as_dict(self) -> dict:
        """The CLI's JSON: mm and um, the std's method, rpm, loss, converged, iterations,
        the starts refined, seconds."""
        return {
            "width_mm": self.width * 1e3,
            "depth_um": self.depth * 1e6,
            "width_std_mm": self.width_std * 1e3,
            "depth_std_um": self.depth_std * 1e6,
            "std_method": self.std_method,
            "rpm": self.rpm,
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "refined_starts": self.refined_starts,
            **({} if self.set_median_loss is None else {"set_median_loss": self.set_median_loss}),
            "seconds": self.seconds,
            **({} if self.path is None else {"transfer_path": _path_dict(self.path)}),
            **({"jitter_us": self.jitter * 1e6} if self.jitter > 0 else {}),
            **({"raw_coherence": self.raw_coherence} if self.raw_coherence != 1.0 else {}),
        }


def _path_dict(path: TransferPath) -> dict:
    return {
        "frequencies_hz": [float(v) for v in np.asarray(path.frequencies_hz)],
        "damping_ratios": [float(v) for v in np.asarray(path.damping_ratios)],
        "gains": [float(v) for v in np.asarray(path.gains)],
        "direct": float(path.direct),
    }
