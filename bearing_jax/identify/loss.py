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
from jax import Array
from jax.typing import ArrayLike

from .features import Features

FLOOR = 1e-3
MODEL_TOLERANCE = 0.02
ENVELOPE_GAINS = ("shared", "own")


class LossWeights(eqx.Module):
    """Weights of the three feature groups in the loss, and whether the envelope lines take a
    gain of their own.

    With `envelope_gain="own"` the envelope lines are fitted with their own closed-form gain
    (no noise term: they are heights above the local floor), so only their pattern over the
    harmonics and sidebands enters the loss, not their level against the spectrum's. The
    spectrum's features (bands, raw lines) keep one shared gain. A squared envelope's lines
    are powers like the spectrum's, so a linear path scales them alike; their level against
    the spectrum's is what a model missing the recording's spectral shape cannot reproduce
    (measured on CWRU records: docs/identification.md, "Loss").
    """

    bands: float = eqx.field(static=True, default=1.0)
    raw_lines: float = eqx.field(static=True, default=1.0)
    envelope_lines: float = eqx.field(static=True, default=1.0)
    envelope_gain: str = eqx.field(static=True, default="shared")

    def __check_init__(self):
        if self.envelope_gain not in ENVELOPE_GAINS:
            raise ValueError(
                f"envelope_gain must be one of {', '.join(ENVELOPE_GAINS)}, got"
                f" {self.envelope_gain!r}"
            )


class Residuals(eqx.Module):
    """Weighted relative residuals and the closed-form gain and noise level; `envelope_gain`
    is the envelope lines' gain (`gain` unless `LossWeights.envelope_gain` is "own")."""

    residuals: Array
    gain: Array
    noise: Array
    envelope_gain: Array

    @property
    def loss(self) -> Array:
        return jnp.sum(self.residuals**2)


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
    rec, sim, noise_sig, scale = [], [], [], []
    for i, ((r, s), sigma, w) in enumerate(zip(groups, reference.sigmas(), group_w, strict=True)):
        rec.append(r)
        sim.append(s)
        noise_sig.append(jnp.ones_like(r) if i == 0 else jnp.zeros_like(r))
        floor = FLOOR * jnp.mean(jnp.abs(r))
        # The tolerance at the recorded value, not the reference's (module docstring): taken
        # at the prediction, CWRU record 234's start loss was 1.5e6, and 2 of 12 CWRU fits
        # did not converge.
        error = jnp.sqrt(sigma**2 + (MODEL_TOLERANCE * r) ** 2 + floor**2)
        scale.append(jnp.sqrt(w / r.shape[0]) / error)
    own = weights.envelope_gain == "own"
    n_shared = sum(g.shape[0] for g in rec[:2]) if own else None
    rec, sim = jnp.concatenate(rec), jnp.concatenate(sim)
    noise_sig, scale = jnp.concatenate(noise_sig), jnp.concatenate(scale)
    if not own:
        gain, noise = _gain_and_noise(scale * sim, scale * noise_sig, scale * rec)
        res = scale * (rec - gain * sim - noise * noise_sig)
        return Residuals(residuals=res, gain=gain, noise=noise, envelope_gain=gain)
    head = slice(0, n_shared)
    gain, noise = _gain_and_noise(*(scale[head] * v[head] for v in (sim, noise_sig, rec)))
    tail = slice(n_shared, None)
    env_gain = _gain(scale[tail] * sim[tail], scale[tail] * rec[tail])
    model = jnp.concatenate([gain * sim[head] + noise * noise_sig[head], env_gain * sim[tail]])
    return Residuals(
        residuals=scale * (rec - model), gain=gain, noise=noise, envelope_gain=env_gain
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
    recorded: Features, simulated: Features, gain: ArrayLike, noise: ArrayLike
) -> Features:
    """The recorded features as the model predicts them (`gain * simulated`, plus `noise` in
    the bands: the `Residuals.gain` and `.noise` of a fit), with the standard errors a
    recording would have there.

    A band's relative error (set by its bin count, or its scatter over windows) is kept; a
    raw line's noise floor is recovered from its recorded height and error (error = h floor
    + floor^2 / 2, power = h^2 / 2) and put under the predicted height; an envelope line's
    error is its floor, which does not grow with the line, and is kept.
    """
    bands = gain * simulated.bands + noise
    raw = jnp.maximum(gain * simulated.raw_lines, 0.0)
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
