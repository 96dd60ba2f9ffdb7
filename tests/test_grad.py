"""Differentiability: jit, vmap and grad of `simulate` agree with each other and with
finite differences."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj

solver_module = importlib.import_module("bearing_jax.solver")
KW = dict(duration=0.02, fs=12_000.0, step_rpm=1750.0, settle=0.005)
WIDTH, DEPTH, RPM = 0.356e-3, 3e-6, 1750.0


def energy(width, depth, rpm, fault=bj.OuterRaceDefect, **kw):
    sim = bj.simulate(fault(width=width, depth=depth), rpm=rpm, **KW, **kw)
    return jnp.mean(sim.signal**2)


@pytest.fixture(scope="module")
def reverse_grads():
    return jax.jit(jax.grad(energy, argnums=(0, 1, 2)))(WIDTH, DEPTH, RPM)


def central_difference(f, x, rel=1e-6):
    # A small step: 1e-4 of the speed moves the defect by its own edge length in 20 ms.
    h = rel * x
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("argnum", [0, 1, 2])
def test_gradients_match_finite_differences(reverse_grads, argnum):
    point = [WIDTH, DEPTH, RPM]
    f = jax.jit(lambda v: energy(*[v if i == argnum else p for i, p in enumerate(point)]))
    fd = float(central_difference(f, point[argnum]))
    ad = float(reverse_grads[argnum])
    assert ad != 0.0
    assert ad == pytest.approx(fd, rel=1e-4)


def test_forward_and_reverse_mode_agree(reverse_grads):
    fwd = jax.jit(jax.jacfwd(energy, argnums=(0, 1, 2)))(WIDTH, DEPTH, RPM)
    for a, b in zip(fwd, reverse_grads, strict=True):
        assert float(a) == pytest.approx(float(b), rel=1e-8)


def test_checkpointing_does_not_change_gradients(reverse_grads):
    plain = jax.jit(jax.grad(lambda w: energy(w, DEPTH, RPM, solver=bj.RK4(checkpoint=False))))(
        WIDTH
    )
    assert float(plain) == pytest.approx(float(reverse_grads[0]), rel=1e-10)


def test_inner_race_gradient_finite_and_nonzero():
    g = jax.grad(energy, argnums=(0, 1))(WIDTH, DEPTH, RPM, bj.InnerRaceDefect)
    assert all(np.isfinite(float(x)) and float(x) != 0.0 for x in g)


def test_vmap_equals_loop_and_jit_equals_eager():
    widths = jnp.array([0.2e-3, 0.356e-3, 0.5e-3])
    depths = jnp.array([1e-6, 3e-6, 5e-6])
    batched = jax.jit(jax.vmap(lambda w, d: energy(w, d, RPM)))(widths, depths)
    looped = [float(energy(float(w), float(d), RPM)) for w, d in zip(widths, depths, strict=True)]
    np.testing.assert_allclose(np.asarray(batched), looped, rtol=1e-10)
    assert float(jax.jit(energy)(WIDTH, DEPTH, RPM)) == pytest.approx(looped[1], rel=1e-12)


def test_no_recompilation_when_physics_changes(monkeypatch):
    traces = []
    original = solver_module.integrate_rk4

    def counting(*args, **kwargs):
        traces.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(solver_module, "integrate_rk4", counting)
    kw = dict(duration=0.01, fs=12_000.0, step_rpm=1800.0)
    for width, depth, rpm in [
        (0.2e-3, 1e-6, 1700.0),
        (0.3e-3, 2e-6, 1750.0),
        (0.4e-3, 3e-6, 1790.0),
    ]:
        bj.simulate(bj.OuterRaceDefect(width, depth), rpm=rpm, **kw).signal.block_until_ready()
    assert len(traces) == 1


def test_gradient_finite_with_balls_out_of_contact():
    # The contact trap (docs/model.md): with no load, no ball touches. The gradient must then be
    # exactly zero (not NaN), as the underflowed softplus contact predicts.
    params = bj.ModelParameters(load=0.0, clearance=20e-6)

    def f(depth):
        sim = bj.simulate(bj.OuterRaceDefect(WIDTH, depth), rpm=RPM, params=params, **KW)
        return jnp.mean(sim.signal**2)

    g = jax.grad(f)(DEPTH)
    assert np.isfinite(float(g)) and float(g) == 0.0


def test_stored_contact_stiffness_does_not_change_gradients(reverse_grads):
    # Reverse mode keeps each stage's contact stiffness from the forward sweep by default;
    # recomputing it instead must give the same gradient.
    solver = bj.RK4(save_contact_stiffness=False)
    recomputed = jax.jit(jax.grad(lambda w, d: energy(w, d, RPM, solver=solver), argnums=(0, 1)))(
        WIDTH, DEPTH
    )
    for a, b in zip(recomputed, reverse_grads[:2], strict=True):
        assert float(a) == pytest.approx(float(b), rel=1e-10)


@pytest.mark.parametrize("deflection", [-3e-7, -2e-8, 0.0, 1e-8, 4e-6])
def test_hertz_force_derivatives_match_the_plain_formula(deflection):
    # K softplus_L(delta)^1.5 written with jax.nn.softplus: its autodiff derivatives by the
    # deflection, the stiffness and the smoothing length against hertz_force's own rule. The
    # plain formula's length derivative, softplus(u) - u sigmoid(u) with u = delta / L,
    # cancels to its rounding (eps u) in deep contact, hence the absolute tolerance there.
    def plain(x, k, length):
        return k * (length * jax.nn.softplus(x / length)) ** 1.5

    args = (jnp.asarray(deflection), jnp.asarray(9.4e9), jnp.asarray(1e-8))
    value, grads = jax.value_and_grad(bj.hertz_force, argnums=(0, 1, 2))(*args)
    ref_value, ref_grads = jax.value_and_grad(plain, argnums=(0, 1, 2))(*args)
    assert float(value) == pytest.approx(float(ref_value), rel=1e-13)
    cancellation = 1e-14 * abs(float(grads[0])) * abs(deflection) / 1e-8
    for g, r, tol in zip(grads, ref_grads, (0.0, 0.0, cancellation), strict=True):
        assert float(g) == pytest.approx(float(r), rel=1e-12, abs=tol + 1e-300)
