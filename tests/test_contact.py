import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax._kernels import sin_cos
from bearing_jax.contact import race_contact_constants, smooth_max0, three_halves_power


def test_hertz_constant_6205_near_published_values():
    # Eq. (6) with Hamrock & Brewe (1983), E = 208 GPa, nu = 0.3, conformity 0.52 (docs/model.md):
    # K_inner ~ 2.6e10, K_outer ~ 2.7e10, series ~ 9.4e9 N/m^1.5 for the 6205.
    k_in, k_out = race_contact_constants(bj.bearing("6205"))
    assert k_in == pytest.approx(2.6e10, rel=0.03)
    assert k_out == pytest.approx(2.7e10, rel=0.03)
    assert bj.hertz_constant(bj.bearing("6205")) == pytest.approx(9.4e9, rel=0.02)


def test_hertz_constant_6203_near_circulating_value():
    # The 8.753e9 of public 4-DOF codes of the CWRU rig matches the smaller 6203 (docs/model.md).
    assert bj.hertz_constant(bj.bearing("6203")) == pytest.approx(8.753e9, rel=0.03)


def test_tighter_conformity_is_stiffer():
    g = bj.bearing("6205")
    tight = bj.BearingGeometry(
        name="t",
        n_balls=9,
        ball_diameter=g.ball_diameter,
        pitch_diameter=g.pitch_diameter,
        inner_conformity=0.505,
        outer_conformity=0.505,
    )
    assert bj.hertz_constant(tight) > bj.hertz_constant(g)


def test_softplus_tends_to_hard_max():
    x = jnp.linspace(-2e-6, 2e-6, 401)
    errors = []
    for length in [1e-7, 1e-8, 1e-9]:
        err = jnp.max(jnp.abs(bj.smooth_max0(x, length) - jnp.maximum(x, 0.0)))
        # The largest error is length * log(2), at x = 0.
        assert float(err) == pytest.approx(length * np.log(2.0), rel=1e-6)
        errors.append(float(err))
    assert errors[0] > errors[1] > errors[2]


def test_force_is_compression_only_and_hertzian():
    k = 9.4e9
    delta = 5e-6
    assert float(bj.hertz_force(delta, k, 1e-9)) == pytest.approx(k * delta**1.5, rel=1e-6)
    assert float(bj.hertz_force(-5e-6, k, 1e-9)) == 0.0


def test_gradient_finite_out_of_contact():
    # Far from contact the softplus underflows to exactly 0: x * sqrt(x) would give NaN there.
    g = jax.grad(lambda d: bj.hertz_force(d, 9.4e9, 5e-8))
    assert 0.0 <= float(g(-1e-5)) < 1e-100
    assert float(bj.hertz_force(-1e-4, 9.4e9, 5e-8)) == 0.0  # underflowed
    assert float(g(-1e-4)) == 0.0
    assert float(jax.grad(three_halves_power)(0.0)) == 0.0
    assert float(g(3e-6)) == pytest.approx(1.5 * 9.4e9 * np.sqrt(3e-6), rel=1e-6)
    # Forward and reverse mode agree.
    assert float(jax.jvp(lambda d: bj.hertz_force(d, 9.4e9, 5e-8), (3e-6,), (1.0,))[1]) == (
        pytest.approx(float(g(3e-6)))
    )


def test_polynomial_softplus_matches_libm_to_a_few_ulp():
    # The hot loop's softplus and logistic avoid libm calls (XLA:CPU does not vectorise
    # them): they must still be the functions, to a few ulp, across the contact's range.
    u = jnp.concatenate([jnp.linspace(-40.0, 40.0, 20001), jnp.array([-1e-12, 0.0, 1e-12])])
    soft = smooth_max0(u, 1.0)
    exact = jax.nn.softplus(u)
    ulp = np.spacing(np.abs(np.asarray(exact)))
    assert np.max(np.abs(np.asarray(soft - exact)) / ulp) <= 8  # measured: 5
    slope = jax.vmap(jax.grad(lambda x: smooth_max0(x, 1.0)))(u)
    np.testing.assert_allclose(
        np.asarray(slope), np.asarray(jax.nn.sigmoid(u)), rtol=1e-15, atol=1e-300
    )


def test_polynomial_sin_cos_matches_libm():
    x = jnp.concatenate([jnp.linspace(-50.0, 50.0, 100001), jnp.array([0.0, np.pi, 2 * np.pi])])
    s, c = sin_cos(x)
    np.testing.assert_allclose(np.asarray(s), np.sin(np.asarray(x)), rtol=0, atol=4e-16)
    np.testing.assert_allclose(np.asarray(c), np.cos(np.asarray(x)), rtol=0, atol=4e-16)
    ds = jax.vmap(jax.grad(lambda v: sin_cos(v)[0]))(x[:5])
    np.testing.assert_allclose(np.asarray(ds), np.cos(np.asarray(x[:5])), atol=4e-16)
