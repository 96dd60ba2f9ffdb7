"""A transfer-path-free loss between recorded and simulated features.

Every feature is a power, so the recording is modelled as `a * simulated + b * noise`, with
`a` > 0 the unknown gain of the transfer path (squared) and `b` >= 0 the level of white
sensor noise (u^2/Hz; it enters the PSD bands only: the line features are heights above the
local floor). Both are solved in closed form (weighted linear least squares, re-solved with
b = 0 when the noise level would come out negative), so the loss depends only on the
*shape* of the simulated features, never on the sensor's scale or units.

Each residual is divided by its expected error: the standard error of that feature (from
the recording's noise, `Features.*_sigma`) combined with a relative model tolerance (2 %)
and a floor of 0.1 % of its group's mean, so a feature buried in sensor noise stops pulling
the fit. Each group (bands, raw lines, envelope lines) carries a weight shared equally by
its entries.

The envelope lines may take a gain of their own (`LossWeights(envelope_gain="own")`), so that
only their pattern enters the loss; measured on CWRU records it lowers the loss but frees a small
defect's width (docs/identification.md), so one shared gain is the default.

The raw lines may carry a fitted coherence c in (0, 1] (`LossWeights(raw_coherence="fitted")`):
their gain is the shared one times c, the share of the impacts' power that is periodic where the
impacts' sizes scatter from one to the next; solved in closed form with the gain. Opt-in.

`group_split` reads a fit's loss per group and each feature's recorded over predicted value.

The noise errors (a band's, which grows with the band; a line's, which grows with the line's
height) are taken at a `reference`: by default the recorded values themselves, but then a
feature that noise pushed down is weighted up, and one pushed up is weighted down, which
biases the fit (measured: 4 s inner-race recordings, 3-20 dB, d_r +5.0 % on average over 72
noise draws). `identify` passes the model's prediction at its current estimate instead
(`expected_features`: iteratively reweighted least squares, whose estimating equation has
zero mean at the truth; the same draws: +0.7 %). The reference is data, never
differentiated: differentiating errors that depend on the parameters would bias the fit
toward larger predictions. The model tolerance stays at the recorded value: taken at the
prediction, on real records, which the model misses by factors, it would weight a feature up
the more the model misses it.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from .features import Features

FLOOR = 1e-3
MODEL_TOLERANCE = 0.02
ENVELOPE_GAINS = ("shared", "own")
RAW_COHERENCES = ("full", "fitted")


class LossWeights(eqx.Module):
    """Weights of the three feature groups in the loss, whether the envelope lines take a
    gain of their own, and whether the raw lines carry a fitted share of the impacts' power.

    With `envelope_gain="own"` the envelope lines are fitted with their own closed-form gain
    (no noise term: they are heights above the local floor), so only their pattern over the
    harmonics and sidebands enters the loss, not their level against the spectrum's. The
    spectrum's features (bands, raw lines) keep one shared gain. A squared envelope's lines
    are powers like the spectrum's, so a linear path scales them alike; their level against
    the spectrum's is what a model missing the recording's spectral shape cannot reproduce
    (measured on CWRU records: docs/identification.md, "Loss").

    With `raw_coherence="fitted"` the raw lines are fitted at the gain times a coherence
    c in (0, 1], solved in closed form with the gain: the share of the impacts' power that is
    periodic. Impacts whose sizes scatter from one to the next (the balls' loads, the
    lubricant film and debris vary from pass to pass) of mean m and mean square m^2 + s^2
    put m^2 of it into the raw lines, while the bands (power means) and the squared
    envelope's lines (its periodic mean, E[A^2]) keep all of it: c = m^2 / (m^2 + s^2), the
    same at every harmonic (a timing jitter's loss of coherence grows with frequency instead,
    `features.jittered`). c = 1 (`"full"`, the default) is the simulator's identical impacts.
    """

    bands: float = eqx.field(static=True, default=1.0)
    raw_lines: float = eqx.field(static=True, default=1.0)
    envelope_lines: float = eqx.field(static=True, default=1.0)
    envelope_gain: str = eqx.field(static=True, default="shared")
    raw_coherence: str = eqx.field(static=True, default="full")

    def __check_init__(self):
        if self.envelope_gain not in ENVELOPE_GAINS:
            raise ValueError(
                f"envelope_gain must be one of {', '.join(ENVELOPE_GAINS)}, got"
                f" {self.envelope_gain!r}"
            )
        if self.raw_coherence not in RAW_COHERENCES:
            raise ValueError(
                f"raw_coherence must be one of {', '.join(RAW_COHERENCES)}, got"
                f" {self.raw_coherence!r}"
            )


class Residuals(eqx.Module):
    """Weighted relative residuals and the closed-form gain and noise level; `envelope_gain`
    is the envelope lines' gain (`gain` unless `LossWeights.envelope_gain` is "own"),
    `raw_gain` the raw lines' (`gain` times the fitted coherence where
    `LossWeights.raw_coherence` is "fitted", else `gain`)."""

    residuals: Array
    gain: Array
    noise: Array
    envelope_gain: Array
    raw_gain: Array

    @property
    def loss(self) -> Array:
        return jnp.sum(self.residuals**2)

    @property
    def raw_coherence(self) -> Array:
        """The raw lines' coherence c = raw_gain / gain (1 unless fitted)."""
        return self.raw_gain / jnp.where(self.gain > 0, self.gain, 1.0)


def residuals(
    recorded: Features,
    simulated: Features,
    weights: LossWeights,
    reference: Features | None = None,
) -> Residuals:
    """Residuals of `recorded` against the best gain-and-noise fit of `simulated`, with the
    expected errors taken at `reference` (default: `recorded`; see `expected_features`)."""
    reference = recorded if reference is None else jax.lax.stop_gradient(reference)
    groups = zip(recorded.fitted(), simulated.fitted(), strict=True)
    group_w = (weights.bands, weights.raw_lines, weights.envelope_lines)
    wr, ws, wn = [], [], []
    for i, ((r, s), sigma, w) in enumerate(zip(groups, reference.sigmas(), group_w, strict=True)):
        floor = FLOOR * jnp.mean(jnp.abs(r))
        # The tolerance at the recorded value, not the reference's (module docstring): taken
        # at the prediction, CWRU record 234's start loss was 1.5e6, and 2 of 12 CWRU fits
        # did not converge.
        error = jnp.sqrt(sigma**2 + (MODEL_TOLERANCE * r) ** 2 + floor**2)
        scale = jnp.sqrt(w / r.shape[0]) / error
        wr.append(scale * r)
        ws.append(scale * s)
        wn.append(scale if i == 0 else jnp.zeros_like(r))
    own_env = weights.envelope_gain == "own"
    # The groups fitted with the shared gain and noise level: the bands, the raw lines, the
    # envelope lines unless they take their own gain.
    shared = (0, 1) if own_env else (0, 1, 2)

    def solve(idx):
        return _gain_and_noise(*(jnp.concatenate([v[i] for i in idx]) for v in (ws, wn, wr)))

    gain, noise = solve(shared)
    raw_gain = gain
    if weights.raw_coherence == "fitted":
        # The raw lines at their own gain, capped at the shared one (c <= 1): where the free
        # solution exceeds it, the constrained optimum lies on c = 1, the shared fit.
        rest_gain, rest_noise = solve(tuple(i for i in shared if i != 1))
        own_raw = _gain(ws[1], wr[1])
        below = own_raw <= rest_gain
        gain = jnp.where(below, rest_gain, gain)
        noise = jnp.where(below, rest_noise, noise)
        raw_gain = jnp.where(below, own_raw, gain)
    env_gain = _gain(ws[2], wr[2]) if own_env else gain
    gains = (gain, raw_gain, env_gain)
    res = [wr[i] - gains[i] * ws[i] - (noise * wn[i] if i == 0 else 0.0) for i in range(3)]
    return Residuals(
        residuals=jnp.concatenate(res),
        gain=gain,
        noise=noise,
        envelope_gain=env_gain,
        raw_gain=raw_gain,
    )


def _gain(ws: Array, wr: Array) -> Array:
    """The least-squares a of |wr - a ws|^2."""
    m = ws @ ws
    return (ws @ wr) / jnp.where(m > 0, m, 1.0)


def _gain_and_noise(ws: Array, wn: Array, wr: Array) -> tuple[Array, Array]:
    """Weighted least squares for (a, b): minimise |wr - a ws - b wn|^2, re-solved with b = 0
    where b would come out negative."""
    m = jnp.array([[ws @ ws, ws @ wn], [ws @ wn, wn @ wn]])
    rhs = jnp.array([ws @ wr, wn @ wr])
    det = m[0, 0] * m[1, 1] - m[0, 1] ** 2
    safe = jnp.where(jnp.abs(det) > 1e-30 * m[0, 0] * m[1, 1], det, 1.0)
    a2 = (m[1, 1] * rhs[0] - m[0, 1] * rhs[1]) / safe
    b2 = (m[0, 0] * rhs[1] - m[0, 1] * rhs[0]) / safe
    two = (b2 >= 0) & (jnp.abs(det) > 1e-30 * m[0, 0] * m[1, 1])
    return jnp.where(two, a2, _gain(ws, wr)), jnp.where(two, b2, 0.0)


def expected_features(
    recorded: Features,
    simulated: Features,
    gain: ArrayLike,
    noise: ArrayLike,
    raw_gain: ArrayLike | None = None,
) -> Features:
    """The recorded features as the model predicts them (`gain * simulated`, plus `noise` in
    the bands, the raw lines at `raw_gain` where given: the `Residuals.gain`, `.noise` and
    `.raw_gain` of a fit), with the standard errors a recording would have there.

    A band's relative error (set by its bin count, or its scatter over windows) is kept; a
    raw line's noise floor is recovered from its recorded height and error (error = h floor
    + floor^2 / 2, power = h^2 / 2) and put under the predicted height; an envelope line's
    error is its floor, which does not grow with the line, and is kept.
    """
    bands = gain * simulated.bands + noise
    raw_gain = gain if raw_gain is None else raw_gain
    raw = jnp.maximum(raw_gain * simulated.raw_lines, 0.0)
    envelope = gain * simulated.envelope_lines
    relative = recorded.bands_sigma / jnp.where(recorded.bands > 0, recorded.bands, 1.0)
    height = jnp.sqrt(2.0 * jnp.maximum(recorded.raw_lines, 0.0))
    # The positive root of floor^2 / 2 + h floor = error (written to stay exact when h >> floor).
    root = height + jnp.sqrt(height**2 + 2.0 * recorded.raw_lines_sigma)
    floor = 2.0 * recorded.raw_lines_sigma / jnp.maximum(root, jnp.finfo(root.dtype).tiny)
    raw_sigma = jnp.sqrt(2.0 * raw) * floor + 0.5 * floor**2
    return eqx.tree_at(
        lambda f: (f.bands, f.raw_lines, f.envelope_lines, f.bands_sigma, f.raw_lines_sigma),
        recorded,
        (bands, raw, envelope, relative * bands, raw_sigma),
    )


GROUPS = ("bands", "raw_lines", "envelope_lines")
"""The fitted feature groups, in the order of `Features.fitted` and of the residuals."""


class GroupSplit(eqx.Module):
    """Where a fit's misfit sits: per feature group (`GROUPS`), its part of the loss and each
    entry's recorded value over the fitted model's prediction (`gain * simulated`, plus the
    noise level in the bands; the envelope and raw lines at their own gains), and the raw
    lines' coherence (`Residuals.raw_coherence`)."""

    losses: dict[str, float]
    ratios: dict[str, np.ndarray]
    raw_coherence: float = 1.0

    @property
    def shares(self) -> dict[str, float]:
        """Each group's fraction of the three groups' loss."""
        total = sum(self.losses.values())
        return {g: v / total if total > 0 else float("nan") for g, v in self.losses.items()}


def group_split(
    recorded: Features,
    simulated: Features,
    weights: LossWeights | None = None,
    reference: Features | None = None,
) -> GroupSplit:
    """The loss of `recorded` against `simulated` split into its feature groups, with the
    errors at the prediction (`expected_features`, as `identify` takes them at its estimate),
    or at `reference` where given. Host-side numbers (not differentiated): a read-out of a
    fit, e.g. `group_split(fit.recorded, fit.simulated)`."""
    weights = LossWeights() if weights is None else weights
    if reference is None:
        first = residuals(recorded, simulated, weights)
        reference = expected_features(recorded, simulated, first.gain, first.noise, first.raw_gain)
    res = residuals(recorded, simulated, weights, reference)
    sizes = [int(g.shape[0]) for g in recorded.fitted()]
    parts = np.split(np.asarray(res.residuals), np.cumsum(sizes)[:-1])
    gains = (res.gain, res.raw_gain, res.envelope_gain)
    offsets = (res.noise, 0.0, 0.0)
    ratios = {}
    for name, r, s, a, b in zip(
        GROUPS, recorded.fitted(), simulated.fitted(), gains, offsets, strict=True
    ):
        predicted = float(a) * np.asarray(s) + float(b)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios[name] = np.asarray(r) / predicted
    losses = {g: float(np.sum(p**2)) for g, p in zip(GROUPS, parts, strict=True)}
    return GroupSplit(losses=losses, ratios=ratios, raw_coherence=float(res.raw_coherence))
