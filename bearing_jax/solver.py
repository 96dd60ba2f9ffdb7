"""Integrators for the bearing model, as strategy objects for `simulate`'s `solver=`.

- `RK4`: fixed-step classical RK4 in `lax.scan` (the default): an outer scan over internal
  samples around an inner scan of sub-steps, for one configuration or a batch of them.
- `Diffrax`: any diffrax solver, adaptive, for reference runs.

Both return the state at the end of each internal sample interval, so the same
post-processing (anti-aliasing and decimation, in `simulate`) serves both. A state of shape
(state_size,) is one configuration; (state_size, B) is B configurations, the batch as the
last (minor) axis (see `integrate_rk4`).
"""

from __future__ import annotations

import abc
import math
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ._kernels import SINGLE_KERNEL_AVAILABLE, single_kernel_call
from ._progress import ProgressMeter
from .contact import CONTACT_STIFFNESS
from .model import BearingModel, vector_field

if TYPE_CHECKING:  # diffrax is imported where it is used: it adds about 1 s to every import
    import diffrax

TWO_PI = 2.0 * math.pi

# What reverse mode keeps from the forward sweep inside a checkpoint besides its inputs: the
# contact stiffness, whose recomputation (the softplus and square root of every ball and
# stage) is most of the cost of recomputing a step.
_STIFFNESS_POLICY = jax.checkpoint_policies.save_only_these_names(CONTACT_STIFFNESS)
# Reverse mode stores the contact stiffness only while it takes at most this much memory: the
# memory target for a gradient through one simulated second (1 GB; at the default step it
# needs about 300 MB per simulated second and configuration). Longer runs recompute it.
STIFFNESS_MEMORY_BYTES = 2**30


class AbstractSolver(eqx.Module):
    """How `simulate` integrates the model from `y0` over `n_samples` internal samples of
    `n_substeps` steps of `dt` (s) each, starting at time `t0` (s)."""

    @abc.abstractmethod
    def integrate(self, model, y0, dt, n_samples, n_substeps, *, t0=0.0, progress=None) -> Array:
        """The states after each internal sample, shape (n_samples, *y0.shape), angles
        wrapped to [0, 2 pi). `model` is a `BearingModel`, `y0` its state (state_size,) or
        (state_size, B), `progress` an optional `ProgressMeter`."""


class RK4(AbstractSolver):
    """Fixed-step classical RK4 at the step `simulate` sets (0.01 deg of shaft rotation by
    default); see `integrate_rk4`.

    Attributes:
        single_kernel: compile each internal sample's sub-steps into one XLA:CPU kernel
            (faster; other platforms ignore it; off where this jax cannot do it).
        checkpoint: checkpoint each internal sample's sub-steps, so reverse-mode memory grows
            with the number of internal samples, not with the number of steps.
        unroll: sub-steps per iteration of the inner scan.
        save_contact_stiffness: with `checkpoint`, reverse mode also stores each RK4 stage's
            contact stiffness (one number per ball and stage: 36 per step, about 300 MB per
            simulated second at the default step) instead of recomputing the contact, about
            1.2x faster; False keeps reverse-mode memory at the states of the internal
            samples alone (about 17 MB per simulated second). None (the default) stores it
            where it takes at most `STIFFNESS_MEMORY_BYTES`.
    """

    single_kernel: bool = eqx.field(default=True, static=True)
    checkpoint: bool = eqx.field(default=True, static=True)
    unroll: int = eqx.field(default=1, static=True)
    save_contact_stiffness: bool | None = eqx.field(default=None, static=True)

    def integrate(self, model, y0, dt, n_samples, n_substeps, *, t0=0.0, progress=None):
        return integrate_rk4(
            model,
            y0,
            dt,
            n_samples,
            n_substeps,
            t0=t0,
            checkpoint=self.checkpoint,
            unroll=self.unroll,
            progress=progress,
            single_kernel=self.single_kernel,
            save_contact_stiffness=self.save_contact_stiffness,
        )


class Diffrax(AbstractSolver):
    """An adaptive diffrax solver (e.g. `diffrax.Dopri8()`), for reference runs: errors are
    controlled by a PID controller at `rtol`/`atol` (per state entry, SI units: positions
    are ~1e-5 m, hence the small atol). The solver step `dt` only sets its first step; a
    batch runs as `jax.vmap` over configurations.

    Attributes:
        solver: the diffrax solver.
        rtol, atol: relative and absolute tolerances.
        max_steps: diffrax's step limit.
    """

    solver: diffrax.AbstractSolver
    rtol: float = eqx.field(default=1e-10, static=True)
    atol: float = eqx.field(default=1e-14, static=True)
    max_steps: int = eqx.field(default=10_000_000, static=True)

    def integrate(self, model, y0, dt, n_samples, n_substeps, *, t0=0.0, progress=None):
        sample_dt = dt * n_substeps

        def one(model, y0):
            return integrate_diffrax(
                model,
                y0,
                sample_dt,
                n_samples,
                self.solver,
                t0=t0,
                rtol=self.rtol,
                atol=self.atol,
                max_steps=self.max_steps,
            )

        if y0.ndim == 1:
            return one(model, y0)

        # Only the defect and the speed carry one value per configuration; a parameter
        # array (e.g. Slip's phases) is shared even if it happens to have B entries.
        def configuration(defect, shaft_rate, y0):
            m = eqx.tree_at(lambda m: (m.defect, m.shaft_rate), model, (defect, shaft_rate))
            return one(m, y0)

        axes = jax.tree.map(_batch_axis, (model.defect, model.shaft_rate))
        return jax.vmap(configuration, in_axes=(*axes, 1), out_axes=2)(
            model.defect, model.shaft_rate, y0
        )


def _batch_axis(x) -> int | None:
    return 0 if jnp.ndim(x) == 1 else None


def as_solver(solver: AbstractSolver | diffrax.AbstractSolver | None) -> AbstractSolver:
    """`solver` as an `AbstractSolver`: None is `RK4()`, a bare diffrax solver is wrapped in
    `Diffrax` with its default tolerances."""
    if solver is None:
        return RK4()
    if isinstance(solver, AbstractSolver):
        return solver
    import diffrax

    if isinstance(solver, diffrax.AbstractSolver):
        return Diffrax(solver)
    raise TypeError(
        f"solver must be bearing_jax.RK4(), bearing_jax.Diffrax(...) or a diffrax solver, "
        f"got {type(solver).__name__}"
    )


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
    progress: ProgressMeter | None = None,
    single_kernel: bool = True,
    save_contact_stiffness: bool | None = None,
) -> Array:
    """Fixed-step RK4: `n_samples` outer steps of `n_substeps` RK4 steps of size `dt` (s).

    `y0` is one state, shape (state_size,), or B of them, shape (state_size, B). Returns the
    states after each outer step, shape (n_samples, *y0.shape), angles wrapped to
    [0, 2 pi). In the batched form each array leaf of `model` is either shared (a scalar, or
    the shape it has for one configuration) or one value per configuration, shape (B,)
    (e.g. the defect's width and depth, the shaft speed): the model code broadcasts ball
    arrays (n_balls, B) against them; configuration b equals the run of its own model and
    `y0[:, b]` to rounding. The batch is the innermost axis so that every CPU vector lane
    is a configuration; under `jax.vmap` the batch would be the major axis and XLA:CPU would
    vectorise each configuration's few balls instead (measured ~1.6x fewer ns per step and
    configuration at B = 64).

    With `checkpoint`, reverse-mode differentiation stores only the state at each outer
    step and recomputes the sub-steps, so memory grows with `n_samples`, not with the
    number of RK4 steps. `progress`, if given, is told of each outer step from inside the
    compiled loop.

    For float32, the loop integrates deviations: positions from those of y0 (the ~1e-4 m
    static offset of the loaded shaft would swallow the ~1e-10 m increments of a step) and
    angles from their wrapped values at the start of each outer step (an increment of
    ~1e-4 rad added to an angle of ~6 rad would lose several per cent of itself each step,
    a drift of speed; folded in once per outer step, the rounding is a random walk of
    ~1e-5 rad per second instead).

    With `single_kernel`, XLA:CPU compiles the `n_substeps` RK4 steps of each outer step
    into one kernel instead of ~50 kernels per step (2-3x faster for one trajectory, 3-10x
    for gradients; the same arithmetic, results agree to rounding). Forward and reverse
    mode keep their sweeps in single kernels too. Other platforms ignore it.
    """
    y0 = jnp.asarray(y0)
    if y0.ndim not in (1, 2) or y0.shape[0] != model.state_size:
        raise ValueError(
            f"integrate_rk4: y0 must have shape (state_size={model.state_size},) or "
            f"(state_size, B), got {y0.shape}"
        )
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
    single_kernel = single_kernel and SINGLE_KERNEL_AVAILABLE
    if save_contact_stiffness is None:
        batch = y0.shape[1] if y0.ndim == 2 else 1
        stored = n_samples * n_substeps * 4 * model.geometry.n_balls * batch * y0.dtype.itemsize
        save_contact_stiffness = stored <= STIFFNESS_MEMORY_BYTES
    save_contact_stiffness = checkpoint and save_contact_stiffness

    def advance(z, angles, origin, start, t0, dt, model):
        """`n_substeps` RK4 steps of the deviation `z` (positions, velocities) from `origin`,
        from step `start` at `angles`: the new deviation and the angles' increments."""
        if model.params.slip is None:
            return _rk4_constant_rates(
                model, z, angles, origin, dt, n_substeps, unroll, save_contact_stiffness
            )
        full = jnp.concatenate([z, jnp.zeros_like(angles)])
        full_origin = jnp.concatenate([origin, angles])

        def substep(full, j):
            t = t0 + (start + j).astype(full.dtype) * dt
            return _rk4(_shifted_field, t, full, dt, (full_origin, model)), None

        full, _ = jax.lax.scan(substep, full, jnp.arange(n_substeps), unroll=unroll)
        return full[: 2 * n], full[2 * n :]

    # Checkpointed inside the single-kernel call, so that reverse mode recomputes the
    # sub-steps in the same kernel as it transposes them.
    policy = _STIFFNESS_POLICY if save_contact_stiffness else None
    steps = jax.checkpoint(advance, policy=policy) if checkpoint else advance

    def sample(carry, k):
        z, angles = carry
        args = (z, angles, origin, k * n_substeps, t0, dt, model)
        z, turned = single_kernel_call(steps, *args) if single_kernel else steps(*args)
        return z, jnp.mod(angles + turned, TWO_PI)

    def outer(carry, k):
        carry = sample(carry, k)
        if progress is not None:
            progress.step(k, n_samples)
        z, angles = carry
        return carry, jnp.concatenate([z + origin, angles])

    z0 = y0[: 2 * n] - origin
    _, ys = jax.lax.scan(outer, (z0, jnp.mod(y0[2 * n :], TWO_PI)), jnp.arange(n_samples))
    return ys


def _rk4_constant_rates(model, z, angles, origin, dt, n_steps, unroll, save_contact_stiffness):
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
        # The kinematics of the three stage angles come in the carry, computed by the step
        # before: XLA:CPU then keeps them in memory instead of recomputing them (the
        # trigonometry and defect windows) inside each stage, or each stored residual, that
        # reads them.
        z, turned, kin1, kin2, kin4 = carry
        k1 = field(z, kin1)
        k2 = field(z + half * k1, kin2)
        k3 = field(z + half * k2, kin2)
        k4 = field(z + dt * k3, kin4)
        z = z + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        turned = turned + step_turn
        kin2, next4 = kinematics(turned + stage_turn), kinematics(turned + dt * rates)
        return (z, turned, kin4, kin2, next4), None

    # Zeros computed from `angles` rather than jnp.zeros_like: the angle-only part of this
    # loop then depends on a sample-varying input, so reverse mode's partial evaluation does
    # not hoist it out of the outer loop as a small loop of its own, which XLA:CPU (jaxlib
    # 0.10) would nest inside the single-kernel call and fail to compile.
    turned = 0.0 * angles
    init = (
        z,
        turned,
        kinematics(turned),
        kinematics(turned + stage_turn),
        kinematics(turned + dt * rates),
    )
    if save_contact_stiffness:
        # Each step's reverse sweep recomputes its kinematics (per bearing, cheap) from the
        # carry instead of reading nine balls' worth of stored per-ball kinematics.
        step = jax.checkpoint(step, policy=_STIFFNESS_POLICY, prevent_cse=False)
    (z, turned, *_), _ = jax.lax.scan(step, init, None, length=n_steps, unroll=unroll)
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
    import diffrax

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
