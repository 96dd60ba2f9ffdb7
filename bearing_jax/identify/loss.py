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


class LossWeights(eqx.Module):
    """Weights of the three feature groups in the loss."""

    bands: float = eqx.field(static=True, default=1.0)
    raw_lines: float = eqx.field(static=True, default=1.0)
    envelope_lines: float = eqx.field(static=True, default=1.0)


class Residuals(eqx.Module):
    """Weighted relative residuals and the closed-form gain and noise level."""

    residuals: Array
    gain: Array
    noise: Array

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
    rec, sim = jnp.concatenate(rec), jnp.concatenate(sim)
    noise_sig, scale = jnp.concatenate(noise_sig), jnp.concatenate(scale)

    # Weighted least squares for (a, b): minimise |scale * (rec - a sim - b noise)|^2.
    ws, wn, wr = scale * sim, scale * noise_sig, scale * rec
    m = jnp.array([[ws @ ws, ws @ wn], [ws @ wn, wn @ wn]])
    rhs = jnp.array([ws @ wr, wn @ wr])
    det = m[0, 0] * m[1, 1] - m[0, 1] ** 2
    safe = jnp.where(jnp.abs(det) > 1e-30 * m[0, 0] * m[1, 1], det, 1.0)
    a2 = (m[1, 1] * rhs[0] - m[0, 1] * rhs[1]) / safe
    b2 = (m[0, 0] * rhs[1] - m[0, 1] * rhs[0]) / safe
    a1 = rhs[0] / jnp.where(m[0, 0] > 0, m[0, 0], 1.0)
    two = (b2 >= 0) & (jnp.abs(det) > 1e-30 * m[0, 0] * m[1, 1])
    gain = jnp.where(two, a2, a1)
    noise = jnp.where(two, b2, 0.0)
    res = wr - gain * ws - noise * wn
    return Residuals(residuals=res, gain=gain, noise=noise)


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
