"""Hertzian ball contact: the load-deflection constant of Eq. (6) and a smooth contact law.

Deflections in metres, forces in newtons, the Hertz constant in N/m^1.5.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ._kernels import smooth_max0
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


def hertz_force(deflection: ArrayLike, stiffness: ArrayLike, length: ArrayLike) -> Array:
    """Compression-only Hertz force K * max(delta, 0)^1.5 (N), smoothed over `length` (m)."""
    return stiffness * three_halves_power(smooth_max0(deflection, length))
