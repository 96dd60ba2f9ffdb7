import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj


def test_default_parameters_form_a_load_zone():
    # The contact trap (docs/model.md): the defaults must put balls in contact, around 6 o'clock.
    model = bj.BearingModel.build(rpm=1750.0)
    for cage in np.linspace(0.0, 2 * np.pi / 9, 7):
        y = model.initial_state(cage)
        force, phi, _, _ = model.ball_forces(y)
        loaded = np.asarray(force) > 1.0
        assert 2 <= loaded.sum() <= 5
        # Loaded balls lie within 90 deg of the bottom (270 deg).
        offset = np.angle(np.exp(1j * (np.asarray(phi)[loaded] - 1.5 * np.pi)))
        assert np.all(np.abs(offset) < np.pi / 2)
        # They carry a real share of the load, with contact deflections of micrometres.
        assert float(jnp.sum(force * jnp.sin(phi))) < -0.1 * 1000.0


def test_static_equilibrium_is_at_rest():
    model = bj.BearingModel.build(rpm=1750.0)
    y = model.initial_state(0.0)
    acc = model.accelerations(0.0, y)
    # Vertical balance is solved exactly; the x residual comes from the asymmetric ball set.
    assert abs(float(acc[1])) < 1e-6 and abs(float(acc[3])) < 1e-6
    assert np.all(np.abs(np.asarray(acc)) < 1.0)  # m/s^2, against ~1e3 for the load alone


@pytest.mark.parametrize("resonator", [None, bj.Resonator()])
def test_internal_forces_balance(resonator):
    # Newton's third law: the sum of m a over all bodies equals the external forces only
    # (ground springs and dampers on the housing, and the load on the shaft).
    params = bj.ModelParameters(resonator=resonator)
    model = bj.BearingModel.build(bj.OuterRaceDefect(0.356e-3, 3e-6), 1750.0, params=params)
    rng = np.random.default_rng(0)
    n = model.n_dof
    for _ in range(5):
        y = model.initial_state(rng.uniform(0, 2 * np.pi))
        y = y.at[: 2 * n].add(jnp.asarray(rng.normal(0, 2e-6, 2 * n)))
        a = model.accelerations(0.0, y)
        q, v = y[:n], y[n : 2 * n]
        masses = [params.inner_mass, params.inner_mass, params.outer_mass, params.outer_mass]
        total_x = masses[0] * a[0] + masses[2] * a[2]
        total_y = masses[1] * a[1] + masses[3] * a[3]
        if resonator is not None:
            total_y = total_y + resonator.mass * a[4]
        ext_x = -params.housing_stiffness_x * q[2] - params.housing_damping_x * v[2]
        ext_y = -params.housing_stiffness_y * q[3] - params.housing_damping_y * v[3] - params.load
        assert float(total_x) == pytest.approx(float(ext_x), rel=1e-9, abs=1e-6)
        assert float(total_y) == pytest.approx(float(ext_y), rel=1e-9, abs=1e-6)


def test_energy_conserved_without_damping_or_rotation():
    # With no damping, no load and a (nearly) still cage the model is conservative: kinetic +
    # spring + Hertz energy (2/5 K delta^2.5) stays constant under the RK4 integrator.
    params = bj.ModelParameters(
        shaft_damping=0.0,
        housing_damping_x=0.0,
        housing_damping_y=0.0,
        load=0.0,
        clearance=0.0,
        contact_smoothing=1e-11,
    )
    model = bj.BearingModel.build(rpm=1e-9, params=params)
    y0 = jnp.zeros(model.state_size).at[1].set(-4e-6)  # shaft pushed down, released

    def energy(y):
        q, v = y[:4], y[4:8]
        force, phi, _, _ = model.ball_forces(y)
        delta = (force / model.hertz) ** (2.0 / 3.0)
        hertz = jnp.sum(0.4 * model.hertz * delta**2.5)
        springs = 0.5 * params.shaft_stiffness * ((q[0] - q[2]) ** 2 + (q[1] - q[3]) ** 2)
        springs += 0.5 * params.housing_stiffness_x * q[2] ** 2
        springs += 0.5 * params.housing_stiffness_y * q[3] ** 2
        kinetic = 0.5 * params.inner_mass * (v[0] ** 2 + v[1] ** 2)
        kinetic += 0.5 * params.outer_mass * (v[2] ** 2 + v[3] ** 2)
        return kinetic + springs + hertz

    from bearing_jax.solver import integrate_rk4

    ys = integrate_rk4(model, y0, 2e-7, 200, 50)  # 2 ms, several oscillation periods
    e = jax.vmap(energy)(ys)
    assert float(jnp.max(jnp.abs(e - energy(y0)))) < 1e-6 * float(energy(y0))
    assert float(jnp.max(jnp.abs(ys[:, 1]))) > 1e-6  # it did move


def test_vector_field_jit_vmap_agree():
    model = bj.BearingModel.build(bj.InnerRaceDefect(0.3e-3, 2e-6), 1750.0)
    y0 = model.initial_state(0.3)
    ys = jnp.stack([y0.at[2 * model.n_dof].add(0.01 * k) for k in range(4)])
    eager = jnp.stack([bj.vector_field(0.0, y, model) for y in ys])
    batched = jax.jit(jax.vmap(bj.vector_field, in_axes=(None, 0, None)))(0.0, ys, model)
    np.testing.assert_allclose(np.asarray(batched), np.asarray(eager), rtol=1e-12, atol=1e-12)
