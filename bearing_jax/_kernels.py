"""CPU kernels: plain-arithmetic forms of the transcendental functions the hot loop needs.

Why this module exists. XLA:CPU evaluates `sin`, `cos`, `exp` and `log1p` element by element
through scalar library (libm) calls, which do not vectorise: about 10-20 ns per ball and
evaluation, half or more of an RK4 step's time. Written as polynomials in plain arithmetic,
the same functions vectorise and cost a fraction of that (the measured effect on the solver is
in benchmarks/README.md). Each kernel here agrees with its `jax.numpy` counterpart within a
few ulp in float64 (tests/test_contact.py, tests/test_model.py), so the physics modules
(`model`, `contact`, `defects`) call them as if they were `jnp.sin` or `jax.nn.softplus`:

- `sin_cos`: fdlibm's kernels (Cody-Waite reduction, minimax polynomials);
- `smooth_max0` (softplus) and `logistic`: exp as a Taylor polynomial, log1p as fdlibm's
  minimax polynomial after reduction to [sqrt(2)/2, sqrt(2)];
- `floor_remainder`: a remainder from `floor` (`jnp.mod` lowers to a libm `fmod`);
- `single_kernel_call`: compiles one sample's RK4 sub-steps into a single XLA:CPU kernel,
  through XLA:CPU internals (jaxlib 0.10; tests/test_speed.py checks it still works).

Only float32 and float64 are supported (other float types compute in float32).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

try:  # experimental in jax 0.10: without it, the single-kernel loop is simply off
    from jax.experimental.xla_metadata import set_xla_metadata
except ImportError:  # pragma: no cover - other jax versions
    set_xla_metadata = None

SINGLE_KERNEL_AVAILABLE = set_xla_metadata is not None
"""Whether this jax can tag a call for XLA:CPU's single-kernel compilation."""


# XLA:CPU vectorises for 256-bit registers by default; on AVX-512 machines 512 bits (8 float64
# lanes, one per configuration of the batch-minor loop) measured ~1.2x faster per step. A
# preference only: where the CPU has no 512-bit vectors it changes nothing, and elementwise
# results are the same bits. Applied to a batch's own jit alone (`sweep`'s, and `simulate`'s
# batches split over devices): process-wide, it could only be set through XLA_FLAGS.
CPU_VECTOR_WIDTH = 512
"""XLA:CPU's preferred vector width (bits) for batched programs."""


def floor_remainder(x: ArrayLike, period: ArrayLike, inverse: ArrayLike | None = None) -> Array:
    """x modulo `period`, in [0, period), as x - period floor(x / period), or with
    `x * inverse` for the quotient where the caller has 1 / period at hand.

    `jnp.mod` lowers to a libm `fmod` that does not vectorise on CPU; for the angles and small
    whole numbers it is used on, this form is as exact.
    """
    quotient = x / period if inverse is None else x * inverse
    return x - period * jnp.floor(quotient)


# sin and cos in plain arithmetic, which XLA:CPU vectorises (its sin and cos are scalar libm
# calls, ~20 ns per configuration and evaluation, a third of a batched RK4 step). fdlibm's
# kernels: Cody-Waite reduction by pi/2 (33 + 53 bits), minimax polynomials on [-pi/4, pi/4];
# within an ulp or two of libm in float64 (tested), for the angles of the state (< 1e5 rad).
_PIO2_HI, _PIO2_LO = 1.57079632673412561417e00, 6.07710050650619224932e-11
_SIN = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_COS = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def _horner(x, coefficients):
    acc = jnp.full_like(x, coefficients[-1])
    for c in coefficients[-2::-1]:
        acc = acc * x + c
    return acc


@jax.custom_jvp
def sin_cos(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x) without libm calls, float64 (other dtypes use jnp.sin, jnp.cos)."""
    x = jnp.asarray(x)
    if x.dtype != jnp.float64:
        return jnp.sin(x), jnp.cos(x)
    k = jnp.round(x * (2.0 / math.pi))
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    z = r * r
    s = r + (r * z) * _horner(z, _SIN)
    c = (1.0 - 0.5 * z) + (z * z) * _horner(z, _COS)
    q = k - 4.0 * jnp.floor(k * 0.25)  # quadrant, 0..3
    odd = (q == 1.0) | (q == 3.0)
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    return jnp.where(q >= 2.0, -sin, sin), jnp.where((q == 1.0) | (q == 2.0), -cos, cos)


@sin_cos.defjvp
def _sin_cos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    sin, cos = sin_cos(x)
    return (sin, cos), (cos * dx, -sin * dx)


# Softplus without libm calls. XLA:CPU evaluates exp and log1p element by element through
# library routines (~10 ns per ball and evaluation, half of an RK4 step's time); the same
# function written as polynomials in plain arithmetic vectorises. exp's coefficients are
# Taylor's, truncated where the next term is below the dtype's rounding (log1p's: see
# `_log1p_exp_neg`); Estrin's scheme keeps the dependency chains short. Agreement with
# jax.nn.softplus: within 3 ulp in float64 (tested).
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


# fdlibm's log kernel: for sqrt(2)/2 <= 1 + f <= sqrt(2), log(1 + f) = s (2 + R(s^2)) with
# s = f / (2 + f), |s| <= 0.1716, and R these minimax coefficients (error below 2^-58.45).
_LOG_R = (
    6.666666666666735130e-01,
    3.999999999940941908e-01,
    2.857142874366239149e-01,
    2.222219843214978396e-01,
    1.818357216161805012e-01,
    1.531383769920937332e-01,
    1.479819860511658591e-01,
)
# exp(-a) > sqrt(2) - 1 exactly where a < -log(sqrt(2) - 1) = asinh(1).
_ASINH_ONE = math.asinh(1.0)


def _log1p_exp_neg(a: Array, w: Array) -> Array:
    """log1p(w) for w = exp(-a), a >= 0 (so 0 < w <= 1)."""
    if w.dtype != jnp.float64:
        # 2 atanh(s), s = w / (2 + w) <= 1/3: a series in s^2.
        s = w / (2.0 + w)
        return 2.0 * s * _estrin(s * s, [1.0 / (2 * k + 1) for k in range(8)])
    # 1 + w = 2^k (1 + f) with 1 + f in [sqrt(2)/2, sqrt(2)]: k = 1 where w > sqrt(2) - 1,
    # f = (w - 1) / 2 (within half an ulp of f). Seven terms of fdlibm's polynomial instead
    # of eighteen of the series on [0, 1/3]: 10 % fewer operations per RK4 step. The split
    # reads a, not w: a test of w made XLA:CPU copy the exp polynomial into a second fusion
    # (16 % more operations per step).
    upper = a < _ASINH_ONE
    f = jnp.where(upper, 0.5 * w - 0.5, w)
    s = f / (2.0 + f)
    z = s * s
    log = s * (2.0 + z * _estrin(z, _LOG_R))
    hi, lo = _LN2_SPLIT[w.dtype]
    return jnp.where(upper, hi + (log + lo), log)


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
    a = jnp.abs(u)
    w = _exp_neg(a)
    return jnp.maximum(u, 0.0) + _log1p_exp_neg(a, w), w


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


# XLA:CPU runs every fusion of a loop body as a separate kernel, ~50-70 ns of dispatch each;
# one RK4 step of this model is ~50 of them, so a single trajectory is bound by dispatch, not
# arithmetic. A call tagged `xla_cpu_small_call` is instead compiled by XLA:CPU into one
# kernel (the mechanism of its own small-while-loop hoisting pass), and `inlineable=false`
# keeps XLA from inlining the call away first. The tag sits on the call alone (tagging the
# ops inside it too leaves nested calls, which that kernel emitter rejects), only the CPU
# lowering carries it, and `RK4(single_kernel=False)` turns it off. It relies on XLA:CPU
# internals (jaxlib 0.10): tests/test_speed.py checks that the tag still reaches the
# compiled program and that results are the same either way.
_SINGLE_KERNEL_ATTRIBUTES = {"xla_cpu_small_call": "true", "inlineable": "false"}


# Reverse mode transposes the call into a new one that set_xla_metadata never saw. This
# identity marks the call's inputs: transposed, it tags what produces their cotangents,
# which is that transposed call, so the backward sweep is one kernel as well.
@functools.cache
def _tag_cotangent_primitive():
    """The identity primitive, registered on first use rather than at import."""
    from jax.extend.core import Primitive
    from jax.interpreters import ad, batching, mlir

    p = Primitive("bearing_jax_tag_cotangent")
    p.def_impl(lambda x: x)
    p.def_abstract_eval(lambda x: x)
    mlir.register_lowering(p, lambda ctx, x: [x])
    batching.defvectorized(p)
    ad.deflinear2(p, lambda ct, x: [set_xla_metadata(ct, **_SINGLE_KERNEL_ATTRIBUTES)])
    return p


def _tag_cotangent(x):
    if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact):
        return _tag_cotangent_primitive().bind(x)
    return x


def single_kernel_call(fn: Callable, *args):
    """`fn(*args)`, compiled into one kernel on XLA:CPU and as usual on other platforms."""
    call = jax.jit(fn, inline=False)

    def tagged(*args):
        args = jax.tree.map(_tag_cotangent, args)
        return set_xla_metadata(call(*args), **_SINGLE_KERNEL_ATTRIBUTES)

    return jax.lax.platform_dependent(*args, cpu=tagged, default=fn)
