"""A batched `simulate` (1-D defect fields or speeds: the batch-minor RK4 loop that `sweep`
runs) equals `jax.vmap` of single runs for every defect, with the resonator and with slip,
and its forward-mode derivatives equal vmap's.

Short runs (5 ms after 2 ms of settling, 12 kHz) with three configurations that differ in
width, depth and speed: the step count is shared, from the fastest speed.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.solver import integrate_rk4

WIDTHS = np.array([0.2e-3, 0.35e-3, 0.5e-3])  # m
DEPTHS = np.array([1e-6, 3e-6, 6e-6])  # m
RPMS = np.array([1730.0, 1750.0, 1797.0])
RUN = dict(duration=0.005, fs=12_000.0, settle=0.002, step_rpm=1797.0)
FIELDS = (
    "signal",
    "accel_x",
    "accel_y",
    "inner_displacement",
    "outer_displacement",
    "inner_velocity",
    "outer_velocity",
    "inner_acceleration",
    "outer_acceleration",
    "rpm",
    "dt",
)


def vmapped(cls, params=None):
    def one(w, d, r):
        return bj.simulate(cls(w, d), rpm=r, params=params, **RUN)

    return jax.vmap(one)(WIDTHS, DEPTHS, RPMS)


def batched(cls, params=None):
    defect = cls(jnp.asarray(WIDTHS), jnp.asarray(DEPTHS))
    return bj.simulate(defect, rpm=jnp.asarray(RPMS), params=params, **RUN)


@pytest.mark.parametrize(
    "cls, params",
    [
        (bj.OuterRaceDefect, None),
        (bj.InnerRaceDefect, None),
        (bj.BallDefect, None),
        (bj.OuterRaceDefect, bj.ModelParameters(resonator=bj.Resonator())),
        (bj.InnerRaceDefect, bj.ModelParameters(slip=bj.Slip.random(0.01, seed=1))),
    ],
    ids=["outer", "inner", "ball", "outer+resonator", "inner+slip"],
)
def test_batch_equals_vmap_of_simulate(cls, params):
    ref, new = vmapped(cls, params), batched(cls, params)
    for key in FIELDS:
        a, b = np.asarray(getattr(ref, key)), np.asarray(getattr(new, key))
        assert a.shape == b.shape, key
        # Equal to rounding: vectorising over another axis may round (e.g. a division)
        # differently, and the impacts amplify a last-bit difference to ~1e-11 in 0.01 s.
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9 * np.abs(a).max(), err_msg=key)
    np.testing.assert_array_equal(np.asarray(new.finite), np.asarray(ref.finite))
    assert new.n_substeps == ref.n_substeps and new.fs == ref.fs


def test_batch_shares_scalar_fields():
    """A field given once (here the depth) holds for every configuration."""
    defect = bj.OuterRaceDefect(jnp.asarray(WIDTHS), 3e-6)
    new = bj.simulate(defect, rpm=jnp.asarray(RPMS), **RUN)
    ref = jax.vmap(
        lambda w, r: bj.simulate(bj.OuterRaceDefect(w, 3e-6), rpm=r, **RUN), in_axes=(0, 0)
    )(WIDTHS, RPMS)
    np.testing.assert_allclose(
        new.signal, ref.signal, rtol=1e-9, atol=1e-9 * np.abs(ref.signal).max()
    )


def test_batch_forward_mode_derivatives_equal_vmap():
    """d(signal energy)/d(width, depth) per configuration, through the batch-minor loop."""

    def energy(sim):
        return jnp.sum(sim.signal**2, axis=-1)

    def f_batch(w, d):
        return energy(bj.simulate(bj.OuterRaceDefect(w, d), rpm=jnp.asarray(RPMS), **RUN))

    def f_vmap(w, d):
        def one(w, d, r):
            return energy(bj.simulate(bj.OuterRaceDefect(w, d), rpm=r, **RUN))

        return jax.vmap(one)(w, d, jnp.asarray(RPMS))

    w, d = jnp.asarray(WIDTHS), jnp.asarray(DEPTHS)
    new = jax.jit(jax.jacfwd(f_batch, argnums=(0, 1)))(w, d)
    ref = jax.jit(jax.jacfwd(f_vmap, argnums=(0, 1)))(w, d)
    for a, b in zip(ref, new, strict=True):
        assert np.all(np.isfinite(b)) and np.any(np.diag(np.asarray(b)) != 0)
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max())


def test_batched_integrate_rk4_columns_equal_single_runs():
    models = [
        bj.BearingModel.build(bj.OuterRaceDefect(w, d), r)
        for w, d, r in zip(WIDTHS, DEPTHS, RPMS, strict=True)
    ]
    y0s = [m.initial_state(0.0) for m in models]
    batch = bj.BearingModel.build(
        bj.OuterRaceDefect(jnp.asarray(WIDTHS), jnp.asarray(DEPTHS)), jnp.asarray(RPMS)
    )
    ys = integrate_rk4(batch, jnp.stack(y0s, axis=1), 2e-7, 20, 10)
    assert ys.shape == (20, batch.state_size, len(models))
    for b, (m, y0) in enumerate(zip(models, y0s, strict=True)):
        np.testing.assert_allclose(
            ys[..., b], integrate_rk4(m, y0, 2e-7, 20, 10), rtol=1e-12, atol=1e-18
        )
    with pytest.raises(ValueError, match="state_size"):
        integrate_rk4(batch, y0s[0][:-1], 2e-7, 20, 10)


def test_batched_diffrax_equals_single_runs():
    """The diffrax reference runs a batch too (as a vmap), equal to its single runs."""
    solver = bj.Diffrax(diffrax.Tsit5(), rtol=1e-8, atol=1e-12)
    defect = bj.OuterRaceDefect(jnp.asarray(WIDTHS[:2]), jnp.asarray(DEPTHS[:2]))
    new = bj.simulate(defect, rpm=jnp.asarray(RPMS[:2]), solver=solver, **RUN)
    for b in range(2):
        one = bj.simulate(
            bj.OuterRaceDefect(WIDTHS[b], DEPTHS[b]), rpm=RPMS[b], solver=solver, **RUN
        )
        np.testing.assert_allclose(new.signal[b], one.signal, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "defect, rpm",
    [
        (bj.OuterRaceDefect(jnp.asarray(WIDTHS), jnp.asarray(DEPTHS[:2])), 1750.0),
        (bj.OuterRaceDefect(jnp.asarray(WIDTHS), 3e-6), jnp.asarray(RPMS[:2])),
        (bj.OuterRaceDefect(jnp.ones((2, 2)) * 1e-4, 3e-6), 1750.0),
    ],
    ids=["widths-vs-depths", "widths-vs-speeds", "2-d"],
)
def test_mismatched_batch_shapes_are_refused(defect, rpm):
    with pytest.raises(ValueError, match="1-D arrays of one length"):
        bj.simulate(defect, rpm=rpm, **RUN)
