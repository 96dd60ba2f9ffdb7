"""Integrators for the bearing model: fixed-step RK4 in `lax.scan`, and diffrax for reference.

Both return the state at the end of each internal sample interval, so the same
post-processing (anti-aliasing and decimation, in `simulate`) serves both.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import diffrax
import jax
import jax.numpy as jnp
from jax import Array
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir

try:  # experimental in jax 0.10: without it, the single-kernel loop is simply off
    from jax.experimental.xla_metadata import set_xla_metadata
except ImportError:  # pragma: no cover - other jax versions
    set_xla_metadata = None

from .model import BearingModel, vector_field

TWO_PI = 2.0 * math.pi

# XLA:CPU runs every fusion of a loop body as a separate kernel, ~50-70 ns of dispatch each;
# one RK4 step of this model is ~50 of them, so a single trajectory is bound by dispatch, not
# arithmetic. A call tagged `xla_cpu_small_call` is instead compiled by XLA:CPU into one
# kernel (the mechanism of its own small-while-loop hoisting pass), and `inlineable=false`
# keeps XLA from inlining the call away first. The tag sits on the call alone (tagging the
# ops inside it too leaves nested calls, which that kernel emitter rejects), only the CPU
# lowering carries it, and `BEARING_JAX_SINGLE_KERNEL=0` (or `single_kernel=False`) turns it
# off. It relies on XLA:CPU internals (jaxlib 0.10): tests/test_speed.py checks that the tag
# still reaches the compiled program and that results are the same either way.
_SINGLE_KERNEL_ATTRIBUTES = {"xla_cpu_small_call": "true", "inlineable": "false"}


# Reverse mode transposes the call into a new one that set_xla_metadata never saw. This
# identity marks the call's inputs: transposed, it tags what produces their cotangents,
# which is that transposed call, so the backward sweep is one kernel as well.
_tag_cotangent_p = Primitive("bearing_jax_tag_cotangent")
_tag_cotangent_p.def_impl(lambda x: x)
_tag_cotangent_p.def_abstract_eval(lambda x: x)
mlir.register_lowering(_tag_cotangent_p, lambda ctx, x: [x])
batching.defvectorized(_tag_cotangent_p)
ad.deflinear2(_tag_cotangent_p, lambda ct, x: [set_xla_metadata(ct, **_SINGLE_KERNEL_ATTRIBUTES)])


def _tag_cotangent(x):
    if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact):
        return _tag_cotangent_p.bind(x)
    return x


def single_kernel_default() -> bool:
    """Whether `integrate_rk4` compiles each sample's sub-steps into one CPU kernel by default.

    True unless the environment variable `BEARING_JAX_SINGLE_KERNEL` is "0" (read per call),
    or this jax has no `jax.experimental.xla_metadata`.
    """
    if set_xla_metadata is None:
        return False
    return os.environ.get("BEARING_JAX_SINGLE_KERNEL", "1").strip().lower() not in ("0", "false")


def _single_kernel_call(fn: Callable, *args):
    """`fn(*args)`, compiled into one kernel on XLA:CPU and as usual on other platforms."""
    call = jax.jit(fn, inline=False)

    def tagged(*args):
        args = jax.tree.map(_tag_cotangent, args)
        return set_xla_metadata(call(*args), **_SINGLE_KERNEL_ATTRIBUTES)

    return jax.lax.platform_dependent(*args, cpu=tagged, default=fn)


def _rk4(f, t, y, dt, args):
    k1 = f(t, y, args)
    k2 = f(t + 0.5 * dt, y + (0.5 * dt) * k1, args)
    k3 = f(t + 0.5 * dt, y + (0.5 * dt) * k2, args)
    k4 = f(t + dt, y + dt * k3, args)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step(t: Array, y: Array, dt: Array, model: BearingModel) -> Array:
    """One classical fourth-order Runge-Kutta step of `vector_field`."""
    return _rk4(vector_field, t, y, dt, model)


def wrap_angles(y: Array, n_dof: int) -> Array:
    """Wrap the three angle entries of the state into [0, 2 pi); leaves the rest alone."""
    return jnp.concatenate([y[: 2 * n_dof], jnp.mod(y[2 * n_dof :], TWO_PI)])


def integrate_rk4(
    model: BearingModel,
    y0: Array,
    dt: Array,
    n_samples: int,
    n_substeps: int,
    *,
    t0: Array | float = 0.0,
    checkpoint: bool = True,
    unroll: int = 1,
    progress: Callable[[int, int], None] | None = None,
    progress_every: int = 1,
    single_kernel: bool | None = None,
) -> Array:
    """Fixed-step RK4: `n_samples` outer steps of `n_substeps` RK4 steps of size `dt` (s).

    Returns the states after each outer step, shape (n_samples, state_size), angles wrapped
    to [0, 2 pi). With `checkpoint`, reverse-mode differentiation stores only the state at
    each outer step and recomputes the sub-steps, so memory grows with `n_samples`, not
    with the number of RK4 steps. `progress(k, n_samples)`, if given, is called from inside
    the compiled loop every `progress_every` outer steps, with k outer steps done.

    For float32, the loop integrates deviations: positions from those of y0 (the ~1e-4 m
    static offset of the loaded shaft would swallow the ~1e-10 m increments of a step) and
    angles from their wrapped values at the start of each outer step (an increment of
    ~1e-4 rad added to an angle of ~6 rad would lose several per cent of itself each step,
    a drift of speed; folded in once per outer step, the rounding is a random walk of
    ~1e-5 rad per second instead).

    With `single_kernel` (default: `single_kernel_default()`, on), XLA:CPU compiles the
    `n_substeps` RK4 steps of each outer step into one kernel instead of ~50 kernels per step
    (2-3x faster for one trajectory, 3-10x for gradients; the same arithmetic, results agree
    to rounding). Forward and reverse mode (`jax.jvp`, `jax.grad`) keep their sweeps in single
    kernels too. Other platforms ignore it.

    `integrate_rk4_batched` runs many configurations at once, batch-minor.
    """
    return _integrate_rk4(
        model,
        y0,
        dt,
        n_samples,
        n_substeps,
        t0=t0,
        checkpoint=checkpoint,
        unroll=unroll,
        progress=progress,
        progress_every=progress_every,
        single_kernel=single_kernel,
    )


def integrate_rk4_batched(
    model: BearingModel,
    y0: Array,
    dt: Array,
    n_samples: int,
    n_substeps: int,
    *,
    t0: Array | float = 0.0,
    checkpoint: bool = True,
    unroll: int = 1,
    progress: Callable[[int, int], None] | None = None,
    progress_every: int = 1,
    single_kernel: bool | None = None,
) -> Array:
    """`integrate_rk4` for B configurations at once, with the batch as the last (minor) axis.

    `y0` has shape (state_size, B); each array leaf of `model` is either shared (a scalar,
    or the shape it has for one configuration) or one value per configuration, shape (B,)
    (e.g. the defect's width and depth, the shaft speed): the model code broadcasts ball
    arrays (n_balls, B) against them. The step `dt` (s), `t0` (s), `n_samples` and
    `n_substeps` are shared. Returns shape (n_samples, state_size, B); configuration b
    equals `integrate_rk4` of its own model and `y0[:, b]` to rounding.

    Why not `jax.vmap(integrate_rk4)`: vmap puts the batch on the major axis (state
    (B, state_size), balls (B, n_balls)), so XLA:CPU vectorises each configuration's 9
    balls (two 4-lane vectors and a masked remainder) and not the configurations; here the
    innermost axis is the batch, so every vector lane is a configuration (measured ~1.6x
    fewer ns per step and configuration at B = 64). The single-kernel treatment, the
    checkpointing, float32 deviations and differentiation (forward and reverse) are those of
    `integrate_rk4`.
    """
    y0 = jnp.asarray(y0)
    if y0.ndim != 2 or y0.shape[0] != model.state_size:
        raise ValueError(
            f"integrate_rk4_batched: y0 must have shape (state_size={model.state_size}, B), "
            f"got {y0.shape}"
        )
    return _integrate_rk4(
        model,
        y0,
        dt,
        n_samples,
        n_substeps,
        t0=t0,
        checkpoint=checkpoint,
        unroll=unroll,
        progress=progress,
        progress_every=progress_every,
        single_kernel=single_kernel,
    )


def _integrate_rk4(
    model,
    y0,
    dt,
    n_samples,
    n_substeps,
    *,
    t0,
    checkpoint,
    unroll,
    progress,
    progress_every,
    single_kernel,
):
    """`integrate_rk4` for a state of shape (state_size, *batch): the entries run along axis
    0 and every operation below acts on whole rows, so trailing batch axes just come along."""
    n = model.n_dof
    dt = jnp.asarray(dt, dtype=y0.dtype)
    t0 = jnp.asarray(t0, dtype=y0.dtype)
    # Positions and velocities are integrated as deviations from (y0's positions, zero
    # velocity); the angles travel as their own carry. Kept apart, an angle's derivative
    # with respect to anything but the speed is a symbolic zero in forward and reverse mode,
    # so differentiating by the defect's width or depth does not carry the trigonometry's
    # tangents through every step (measured, 1 s simulated: jax.jacfwd by width and depth
    # 3.45x -> 2.57x the forward run's time, jax.grad 4.47x -> 4.14x).
    origin = jnp.concatenate([y0[:n], jnp.zeros_like(y0[n : 2 * n])])
    if single_kernel is None:
        single_kernel = single_kernel_default()
    single_kernel = single_kernel and set_xla_metadata is not None

    def advance(z, angles, origin, start, t0, dt, model):
        """`n_substeps` RK4 steps of the deviation `z` (positions, velocities) from `origin`,
        from step `start` at `angles`: the new deviation and the angles' increments."""
        if model.params.slip is None:
            return _rk4_constant_rates(model, z, angles, origin, dt, n_substeps, unroll)
        full = jnp.concatenate([z, jnp.zeros_like(angles)])
        full_origin = jnp.concatenate([origin, angles])

        def substep(full, j):
            t = t0 + (start + j).astype(full.dtype) * dt
            return _rk4(_shifted_field, t, full, dt, (full_origin, model)), None

        full, _ = jax.lax.scan(substep, full, jnp.arange(n_substeps), unroll=unroll)
        return full[: 2 * n], full[2 * n :]

    # Checkpointed inside the single-kernel call, so that reverse mode recomputes the
    # sub-steps in the same kernel as it transposes them.
    steps = jax.checkpoint(advance) if checkpoint else advance

    def sample(carry, k):
        z, angles = carry
        args = (z, angles, origin, k * n_substeps, t0, dt, model)
        z, turned = _single_kernel_call(steps, *args) if single_kernel else steps(*args)
        return z, jnp.mod(angles + turned, TWO_PI)

    def outer(carry, k):
        carry = sample(carry, k)
        if progress is not None:
            jax.lax.cond(
                k % progress_every == 0,
                lambda: jax.debug.callback(progress, k + 1, n_samples),
                lambda: None,
            )
        z, angles = carry
        return carry, jnp.concatenate([z + origin, angles])

    z0 = y0[: 2 * n] - origin
    _, ys = jax.lax.scan(outer, (z0, jnp.mod(y0[2 * n :], TWO_PI)), jnp.arange(n_samples))
    return ys


def _rk4_constant_rates(model, z, angles, origin, dt, n_steps, unroll):
    """`n_steps` RK4 steps of `vector_field`, for angles that turn at constant rates (no
    slip): the deviation `z` of positions and velocities from `origin` and the increment
    of `angles` after them.

    The same arithmetic as `_rk4` on the whole state (bit for bit), but the ball
    kinematics (trigonometry and defect windows, which depend on the angles alone) are
    evaluated twice per step instead of four times: stages 2 and 3 sit at the same angles
    (their angle rates are the same constants), and stage 4's angles are the next step's
    start (up to the rounding of the angle update, ~1e-16 rad).
    """
    half, sixth = 0.5 * dt, dt / 6.0

    def kinematics(turned):
        return model.angle_kinematics(turned + angles)

    def field(z, kin):
        return model.translational_derivative(z + origin, model.expand_kinematics(kin))

    rates = model.angle_rates(0.0)  # (3,), or (3, B) with a speed per configuration
    rates = rates.reshape(rates.shape + (1,) * (z.ndim - rates.ndim))
    rates = jnp.broadcast_to(rates, angles.shape)
    # The angle rows of _rk4's stages, whose k's are these rates: the same expressions.
    stage_turn, step_turn = half * rates, sixth * (rates + 2.0 * rates + 2.0 * rates + rates)

    def step(carry, _):
        # The kinematics of both stage pairs come in the carry, computed once each by the
        # step before: XLA:CPU then keeps them in memory instead of recomputing them (the
        # trigonometry and defect windows) inside each stage that reads them.
        z, turned, kin1, kin2 = carry
        k1 = field(z, kin1)
        k2 = field(z + half * k1, kin2)
        k3 = field(z + half * k2, kin2)
        z4 = z + dt * k3
        kin4 = kinematics(turned + dt * rates)
        k4 = field(z4, kin4)
        z = z + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        turned = turned + step_turn
        return (z, turned, kin4, kinematics(turned + stage_turn)), None

    # Zeros computed from `angles` rather than jnp.zeros_like: the angle-only part of this
    # loop then depends on a sample-varying input, so reverse mode's partial evaluation does
    # not hoist it out of the outer loop as a small loop of its own, which XLA:CPU (jaxlib
    # 0.10) would nest inside the single-kernel call and fail to compile.
    turned = 0.0 * angles
    init = (z, turned, kinematics(turned), kinematics(turned + stage_turn))
    (z, turned, _, _), _ = jax.lax.scan(step, init, None, length=n_steps, unroll=unroll)
    return z, turned


def _shifted_field(t, z, args):
    origin, model = args
    return vector_field(t, z + origin, model)


def integrate_diffrax(
    model: BearingModel,
    y0: Array,
    sample_dt: Array,
    n_samples: int,
    solver: diffrax.AbstractSolver,
    *,
    t0: Array | float = 0.0,
    rtol: float = 1e-10,
    atol: float = 1e-14,
    dt0: float | None = None,
    max_steps: int = 10_000_000,
) -> Array:
    """Adaptive diffrax reference: the state at t0 + k * sample_dt, k = 1..n_samples.

    The angles are not wrapped here (use float64). Errors are controlled by a PID controller
    at `rtol`/`atol` (per state entry, SI units: positions are ~1e-5 m, hence the small atol).
    """
    ts = t0 + sample_dt * jnp.arange(1, n_samples + 1, dtype=y0.dtype)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        solver,
        t0=t0,
        t1=ts[-1],
        dt0=sample_dt / 8 if dt0 is None else dt0,
        y0=y0,
        args=model,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
    )
    n_dof = model.n_dof
    return jax.vmap(lambda y: wrap_angles(y, n_dof))(sol.ys)
