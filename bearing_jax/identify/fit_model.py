"""`FitModel`: the model `identify` fits a recording with, and its three presets.

`FitModel.simulator()` is the paper's model, flat defect and no transfer path: the model
`bearing-jax simulate` makes recordings with, right for those. `FitModel.rig()` is for a real
test rig: the ball profile (an EDM pit is far deeper than a ball can sink into it, so the
ball sees its effective drop, `defects.ball_drop`), a transfer path from the housing to the
sensor fitted with the defect (`transfer_path`: one mode, started from the recording's own PSD
peak, so no rig's resonance is built in), and the model-free entry-exit interval, read behind
the path's start, as one residual where the sample rate resolves it
(`IdentifyOptions.interval_prior`) (docs/identification.md).
`FitModel.cwru()` is the rig model of one laboratory, the CWRU drive end: its fault resonance
as a housing resonator inside the ODE, which sizes the CWRU records better than the fitted path
does (measured, docs/identification.md); `bearing-jax identify` fits a CWRU catalog record with
it. Any of them may fit the impacts' timing jitter too (`FitModel(jitter=True)`: the slip of a
real bearing, `features.jittered`), in the box `bounds()` gives.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx

from ..geometry import BearingGeometry
from ..model import ModelParameters, Resonator
from .loss import LossWeights
from .options import IdentifyOptions
from .parameters import Bounds
from .transfer_path import TransferPathFit

# The rig model's transfer path: one mode (the dominant structural resonance in the band the
# features read; more modes are `TransferPathFit(n_modes=...)`).
RIG_PATH_MODES = 1
# The CWRU drive end's fault resonance (Hz): 3-4 kHz in analyses of its records
# (docs/model.md). A constant of that one rig, used only by its own preset, `FitModel.cwru()`.
CWRU_RESONANCE_HZ = 3500.0


class FitModel(eqx.Module):
    """What `identify` fits a recording with: the defect profile, the model's parameters (a
    housing resonator inside the ODE or none), the transfer path fitted outside it, and whether
    the entry-exit interval enters the loss.

    `identify(..., model=...)` and `identify_many(..., model=...)` take it whole (`settle`:
    its parameters, search box, loss weights and the options it sets); or pass its parts,
    `params=model.params`, `bounds=model.bounds(...)`, `weights=model.weights()` and
    `options=model.options(...)`.

    Attributes:
        profile: "flat" (the paper's defect) or "ball" (d_r capped at the ball's reach).
        params: the simulator's parameters; None: `ModelParameters()` (no resonator).
        interval_prior: see `IdentifyOptions.interval_prior`.
        path: see `IdentifyOptions.transfer_path`.
        jitter: fit the impacts' rms timing jitter with the defect (`Bounds.jitter`); its
            options then average every raw line over the windows
            (`IdentifyOptions.coherent_raw_lines` False), which the jitter's closed form
            describes, where a slipping recording's whole length smears them further.
        raw_coherence: fit the share of the impacts' power that the raw lines hold (impacts
            whose sizes scatter from pass to pass; `LossWeights.raw_coherence`), in closed
            form with the gain: pass `weights=model.weights()` to `identify`.
    """

    profile: str = "flat"
    params: ModelParameters | None = None
    interval_prior: bool = False
    path: TransferPathFit | None = None
    jitter: bool = False
    raw_coherence: bool = False

    @classmethod
    def simulator(cls) -> FitModel:
        """The paper's flat defect, no resonator: the model's own recordings."""
        return cls()

    @classmethod
    def rig(cls, path: TransferPathFit | None = None) -> FitModel:
        """A real rig: the ball profile, a fitted transfer path (default: one mode from the
        recording's spectrum) and the interval prior."""
        path = TransferPathFit(RIG_PATH_MODES) if path is None else path
        return cls("ball", None, True, path)

    @classmethod
    def cwru(cls) -> FitModel:
        """The CWRU drive end: the ball profile, a housing resonator inside the ODE at
        `CWRU_RESONANCE_HZ` and the interval prior; the variant `identify/cwru_sizes.py`
        measures best on the CWRU records (a fitted path, `rig()`, sizes them worse there:
        docs/identification.md)."""
        resonator = Resonator(frequency_hz=CWRU_RESONANCE_HZ)
        return cls("ball", ModelParameters(resonator=resonator), True)

    @property
    def resonator(self) -> Resonator | None:
        return None if self.params is None else self.params.resonator

    def bounds(
        self, geometry: BearingGeometry | str, fault: str, *, rpm_tolerance: float = 0.0
    ) -> Bounds:
        """The search box `identify(bounds=...)` takes for this model (`Bounds.for_bearing`,
        with the jitter's box where the model fits it)."""
        return Bounds.for_bearing(geometry, fault, rpm_tolerance=rpm_tolerance, jitter=self.jitter)

    def weights(self, **settings) -> LossWeights:
        """`LossWeights(**settings)` with this model's raw-line coherence (`settings` override)."""
        own = {"raw_coherence": "fitted" if self.raw_coherence else "full"}
        return LossWeights(**{**own, **settings})

    def options(self, **settings) -> IdentifyOptions:
        """`IdentifyOptions(**settings)` with this model's profile, interval prior and transfer
        path, and the raw lines' read the jitter needs (any of them in `settings` overrides the
        model's)."""
        return IdentifyOptions(**{**self.own_options(), **settings})

    def own_options(self) -> dict:
        """The `IdentifyOptions` fields this model sets: profile, interval prior, transfer
        path, and the raw lines' read the jitter needs."""
        return {
            "profile": self.profile,
            "interval_prior": self.interval_prior,
            "transfer_path": self.path,
            **({"coherent_raw_lines": False} if self.jitter else {}),
        }

    def settle(
        self,
        geometry: BearingGeometry | str,
        fault: str,
        params: ModelParameters | None,
        bounds: Bounds | None,
        weights: LossWeights | None,
        options: IdentifyOptions | None,
    ) -> tuple[ModelParameters | None, Bounds, LossWeights, IdentifyOptions]:
        """The fit's (params, bounds, weights, options) with this model: the model's where
        None is given, and `options` with the fields the model sets (`own_options`) replaced
        by the model's (the model says what is fitted; the options how: starts, budget,
        window, std)."""
        params = self.params if params is None else params
        bounds = self.bounds(geometry, fault) if bounds is None else bounds
        weights = self.weights() if weights is None else weights
        options = IdentifyOptions() if options is None else options
        return params, bounds, weights, dataclasses.replace(options, **self.own_options())

    def description(self) -> str:
        """In words, e.g. "ball profile, 1-mode transfer path fitted, entry-exit interval
        prior"."""
        parts = ["the paper's flat defect" if self.profile == "flat" else f"{self.profile} profile"]
        resonator = self.resonator
        if resonator is not None:
            parts.append(f"{float(resonator.frequency_hz) / 1e3:g} kHz housing resonator")
        if self.path is not None:
            kind = "fixed" if self.path.fixed else "fitted"
            parts.append(f"{self.path.n_modes}-mode transfer path {kind}")
        if resonator is None and self.path is None:
            parts.append("no transfer path")
        if self.interval_prior:
            parts.append("entry-exit interval prior")
        if self.jitter:
            parts.append("impact timing jitter fitted")
        if self.raw_coherence:
            parts.append("raw lines' coherence fitted")
        return ", ".join(parts)


FIT_MODELS = {"simulator": FitModel.simulator(), "rig": FitModel.rig(), "cwru": FitModel.cwru()}
"""The preset models by the names the CLI's `--model` takes."""


def choose_fit_model(name: str, *, catalog_record: bool) -> tuple[str, FitModel]:
    """The preset `name`, or for "auto" the CWRU model for a CWRU catalog record and the
    simulator model otherwise; returns the name chosen and the model."""
    if name == "auto":
        name = "cwru" if catalog_record else "simulator"
    if name not in FIT_MODELS:
        raise ValueError(f"model must be auto or one of {', '.join(FIT_MODELS)}, got {name!r}")
    return name, FIT_MODELS[name]
