"""Hertzian ball contact: the load-deflection constant of Eq. (6) and a smooth contact law.

Deflections in metres, forces in newtons, the Hertz constant in N/m^1.5.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array
from jax.ad_checkpoint import checkpoint_name
from jax.typing import ArrayLike

from ._kernels import _float_operands, _softplus_parts, smooth_max0
from .geometry import BearingGeometry

__all__ = [
    "hertz_constant",
    "hertz_force",
    "race_contact_constants",
    "smooth_max0",
    "three_halves_power",
]


def _contact_constant(sum_curvature, rx, ry, reduced_modulus) -> Array:
    """Eq. (6) for one ball-race contact, with Hamrock-Brewe approximations for delta*.

    `sum_curvature` is the curvature sum (1/m), `rx`/`ry` the effective radii in the rolling
    and transverse directions (m) and `reduced_modulus` E / (1 - nu^2) (Pa).
    """
    # Hamrock & Brewe (1983): ellipticity and complete elliptic integrals from the radius ratio.
    ratio = ry / rx
    kappa = 1.0339 * ratio**0.636
    e_int = 1.0003 + 0.5968 / ratio
    f_int = 1.5277 + 0.6023 * jnp.log(ratio)
    # Harris' dimensionless deflection delta* = (2 F / pi) (pi / (2 kappa^2 E))^(1/3).
    delta_star = 2.0 * f_int / math.pi * (math.pi / (2.0 * kappa**2 * e_int)) ** (1.0 / 3.0)
    return (
        2.0 * math.sqrt(2.0) * reduced_modulus * delta_star**-1.5 / (3.0 * jnp.sqrt(sum_curvature))
    )


def race_contact_constants(geometry: BearingGeometry) -> tuple[Array, Array]:
    """Hertz constants (N/m^1.5) of one ball against the inner and against the outer race."""
    d = geometry.ball_diameter
    gamma = geometry.diameter_ratio
    reduced = geometry.young_modulus / (1.0 - geometry.poisson_ratio**2)
    out = []
    for conformity, sign in ((geometry.inner_conformity, 1.0), (geometry.outer_conformity, -1.0)):
        # Curvatures (1/m): ball 2/d in both planes; race convex (inner) or concave (outer)
        # along the rolling direction, concave groove across it.
        race_rolling = sign * 2.0 / d * gamma / (1.0 - sign * gamma)
        race_groove = -1.0 / (conformity * d)
        inv_rx = 2.0 / d + race_rolling
        inv_ry = 2.0 / d + race_groove
        out.append(_contact_constant(inv_rx + inv_ry, 1.0 / inv_rx, 1.0 / inv_ry, reduced))
    return out[0], out[1]


def hertz_constant(geometry: BearingGeometry) -> Array:
    """Combined load-deflection constant K of one ball between both races (N/m^1.5).

    The two contacts act in series: delta = delta_i + delta_o with F = K_j delta_j^1.5, so
    K = (K_i^(-2/3) + K_o^(-2/3))^(-3/2). 9.41e9 for the 6205 (docs/model.md).
    """
    k_inner, k_outer = race_contact_constants(geometry)
    return (k_inner ** (-2.0 / 3.0) + k_outer ** (-2.0 / 3.0)) ** -1.5


@jax.custom_jvp
def three_halves_power(x: ArrayLike) -> Array:
    """x^1.5 for x >= 0, computed as x sqrt(x), with derivative 1.5 sqrt(x).

    The custom JVP keeps the derivative finite (zero) at x = 0, where the product rule on
    x * sqrt(x) would give 0 * inf = NaN; this is where a ball leaves contact and the
    softplus underflows to exactly zero.
    """
    x = jnp.asarray(x)
    # sqrt(x^3) rather than x * sqrt(x) (the same to an ulp; x^3 underflows to 0 only where
    # x < 1e-102, a force below 1e-140 N): ending in the sqrt, which XLA will not recompute,
    # makes XLA:CPU keep the force in memory instead of recomputing the whole softplus in
    # each of its consumers (the two force components): about 2x fewer operations per step.
    return jnp.sqrt(x * x * x)


@three_halves_power.defjvp
def _three_halves_power_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    root = jnp.sqrt(x)
    return x * root, 1.5 * root * dx


CONTACT_STIFFNESS = "bearing_jax_contact_stiffness"
"""The `jax.checkpoint` name of the contact stiffness dF/d(deflection) (N/m) in `hertz_force`'s
derivative: the one quantity of the contact that reverse mode needs from the forward sweep."""


@jax.custom_jvp
def hertz_force(deflection: ArrayLike, stiffness: ArrayLike, length: ArrayLike) -> Array:
    """Compression-only Hertz force K * max(delta, 0)^1.5 (N), smoothed over `length` (m)."""
    return stiffness * three_halves_power(smooth_max0(deflection, length))


@hertz_force.defjvp
def _hertz_force_jvp(primals, tangents):
    # One rule for the whole force, so that its derivative by the deflection is a single
    # array, the contact stiffness K 1.5 sqrt(s) sigmoid(u) (s the softplus, u = x / length),
    # which a checkpoint policy can keep (solver.RK4's `save_contact_stiffness`) instead of
    # recomputing the softplus. Everything is derived from root = sqrt(s): XLA:CPU keeps a
    # square root in memory, whereas it copies the softplus polynomials into every consumer
    # (the force and the stored stiffness), which made the forward sweep of reverse mode
    # about 1.1x slower when the force read s directly.
    deflection, stiffness, length = primals
    d_deflection, d_stiffness, d_length = tangents
    x, length = _float_operands(deflection, length)
    u = x * (1.0 / length)
    soft, w = _softplus_parts(u)
    slope = jnp.where(u >= 0.0, 1.0, w) / (1.0 + w)  # d softplus / du, from the same exp
    root = jnp.sqrt(length * soft)
    power = root * root * root
    d_power = 1.5 * root
    contact_stiffness = checkpoint_name(stiffness * d_power * slope, CONTACT_STIFFNESS)
    tangent = (
        contact_stiffness * d_deflection
        + power * d_stiffness
        + stiffness * d_power * (soft - u * slope) * d_length
    )
    return stiffness * power, tangent
