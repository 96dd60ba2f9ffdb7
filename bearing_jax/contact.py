"""Hertzian ball contact: the load-deflection constant of Eq. (6) and a smooth contact law.

Deflections in metres, forces in newtons, the Hertz constant in N/m^1.5.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from .geometry import BearingGeometry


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
    K = (K_i^(-2/3) + K_o^(-2/3))^(-3/2). About 9.4e9 for the 6205 (physics.md).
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


# Softplus without libm calls. XLA:CPU evaluates exp and log1p element by element through
# library routines (~10 ns per ball and evaluation, half of an RK4 step's time); the same
# function written as polynomials in plain arithmetic vectorises. Coefficients are Taylor's,
# truncated where the next term is below the dtype's rounding; Estrin's scheme keeps the
# dependency chains short. Agreement with jax.nn.softplus: within 3 ulp in float64 (tested).
# ln 2 split in two, so that k * hi is exact for every k the exponent range allows: fdlibm's
# split for float64, Cephes' for float32.
_LN2_SPLIT = {
    jnp.dtype(jnp.float64): (6.93147180369123816490e-01, 1.90821492927058770002e-10),
    jnp.dtype(jnp.float32): (0.693359375, -2.12194440e-4),
}


def _estrin(x: Array, coefficients: list[float]) -> Array:
    """sum_k c_k x^k by Estrin's scheme (pairs, then pairs of pairs)."""
    terms = [coefficients[k] + coefficients[k + 1] * x for k in range(0, len(coefficients) - 1, 2)]
    if len(coefficients) % 2:
        terms.append(jnp.full_like(x, coefficients[-1]))
    power = x * x
    while len(terms) > 1:
        paired = [terms[k] + terms[k + 1] * power for k in range(0, len(terms) - 1, 2)]
        if len(terms) % 2:
            paired.append(terms[-1])
        terms, power = paired, power * power
    return terms[0]


def _exp_neg(a: Array) -> Array:
    """exp(-a) for a >= 0: 2^-k exp(r), |r| <= ln2 / 2; a is capped where exp(-a) would
    leave the normal range (the result is then the smallest such value, not 0)."""
    f64 = a.dtype == jnp.float64
    a = jnp.minimum(a, 708.0 if f64 else 87.0)
    k = jnp.round(a * (1.0 / math.log(2.0)))
    hi, lo = _LN2_SPLIT[a.dtype]
    r = (k * hi - a) + k * lo
    degree = 13 if f64 else 7
    p = _estrin(r, [1.0 / math.factorial(n) for n in range(degree + 1)])
    int_type, bias, shift = (jnp.int64, 1023, 52) if f64 else (jnp.int32, 127, 23)
    bits = jax.lax.shift_left(bias - k.astype(int_type), jnp.asarray(shift, int_type))
    return p * jax.lax.bitcast_convert_type(bits, a.dtype)


def _log1p_unit(w: Array) -> Array:
    """log1p(w) for 0 <= w <= 1, as 2 atanh(s), s = w / (2 + w) <= 1/3: a series in s^2."""
    # A division-free degree-20 polynomial in w was tried in session 2 and measured slower
    # everywhere (this series -> that polynomial):
    # forward 0.091 -> 0.121 s, jax.grad 0.42 -> 0.68 s, jax.jacfwd 0.30 -> 0.52 s for a 0.2 s
    # simulation, simulate_batch of 64 219 -> 342 ns per step and configuration.
    s = w / (2.0 + w)
    n_terms = 18 if w.dtype == jnp.float64 else 8
    return 2.0 * s * _estrin(s * s, [1.0 / (2 * k + 1) for k in range(n_terms)])


@jax.custom_jvp
def logistic(x: ArrayLike) -> Array:
    """The logistic sigmoid 1 / (1 + e^-x), as `jax.nn.sigmoid` but without libm calls
    (vectorises on CPU; within a few ulp of it). Float32 or float64."""
    x = _float_operands(x, 1.0)[0]
    e = _exp_neg(jnp.abs(x))
    return jnp.where(x >= 0.0, 1.0, e) / (1.0 + e)


@logistic.defjvp
def _logistic_jvp(primals, tangents):
    x = _float_operands(primals[0], 1.0)[0]
    e = _exp_neg(jnp.abs(x))
    inv = 1.0 / (1.0 + e)
    return jnp.where(x >= 0.0, 1.0, e) * inv, e * inv * inv * tangents[0]


def _softplus_parts(u: Array) -> tuple[Array, Array]:
    """softplus(u) = log(1 + e^u), and w = exp(-|u|)."""
    w = _exp_neg(jnp.abs(u))
    return jnp.maximum(u, 0.0) + _log1p_unit(w), w


@jax.custom_jvp
def smooth_max0(x: ArrayLike, length: ArrayLike) -> Array:
    """Softplus-regularised max(x, 0): `length * log(1 + exp(x / length))` (same units as x).

    `length` (m) is the smoothing length scale; the largest error, at x = 0, is
    `length * log(2)`, and the function tends to the hard max as `length` -> 0. Float32 or
    float64 (other float types compute in float32).
    """
    x, length = _float_operands(x, length)
    # x * (1 / length): one division per length, not per element (the same to an ulp).
    return length * _softplus_parts(x * (1.0 / length))[0]


@smooth_max0.defjvp
def _smooth_max0_jvp(primals, tangents):
    x, length = _float_operands(*primals)
    dx, dlength = tangents
    u = x * (1.0 / length)
    soft, w = _softplus_parts(u)
    # d softplus / du is the logistic function, 1 / (1 + e^-u), from the same w.
    slope = jnp.where(u >= 0.0, 1.0, w) / (1.0 + w)
    tangent = slope * dx + (soft - u * slope) * dlength
    return length * soft, tangent


def _float_operands(x, length) -> tuple[Array, Array]:
    dtype = jnp.result_type(x, length, float)
    if dtype not in (jnp.float32, jnp.float64):
        dtype = jnp.float32
    return jnp.asarray(x, dtype), jnp.asarray(length, dtype)


def hertz_force(deflection: ArrayLike, stiffness: ArrayLike, length: ArrayLike) -> Array:
    """Compression-only Hertz force K * max(delta, 0)^1.5 (N), smoothed over `length` (m)."""
    return stiffness * three_halves_power(smooth_max0(deflection, length))
