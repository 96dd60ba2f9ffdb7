import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bearing_jax as bj

G = bj.bearing("6205")


def _outer(width, depth=3e-6, edge=1e-7):
    return bj.OuterRaceDefect(width=width, depth=depth, edge=edge)


def _balls(cage):
    return cage + jnp.arange(G.n_balls) * (2 * jnp.pi / G.n_balls)


def test_outer_window_width_and_depth():
    d = _outer(0.356e-3)
    # Ball 3 sweeps through the defect as the cage turns.
    cages = d.angle - 3 * 2 * jnp.pi / 9 + jnp.linspace(-0.05, 0.05, 20001)
    c = jax.vmap(lambda cage: d.clearance(G, _balls(cage), 0.0, 0.0))(cages)
    assert float(c.max()) == pytest.approx(3e-6, rel=1e-6)
    assert float(jnp.abs(c[:, [0, 1, 2, 4, 5, 6, 7, 8]]).max()) == 0.0
    # Width of the window in angle = width / outer race radius (phi_b).
    span = float(jnp.sum(c[:, 3] / 3e-6) * (cages[1] - cages[0]))
    assert span == pytest.approx(0.356e-3 / float(G.outer_race_radius), rel=1e-3)
    assert float(d.clearance(G, _balls(d.angle + 0.1), 0.0, 0.0)[0]) < 1e-12


@pytest.mark.parametrize("width_mm", [0.178, 3.0, 8.0])
def test_two_ball_window_equals_every_ball(width_mm):
    # The fast window (two bracketing balls) against the plain one over all balls.
    d = bj.OuterRaceDefect(width=width_mm * 1e-3, depth=3e-6)
    r = float(G.outer_race_radius)
    for cage in np.linspace(0.0, 2 * np.pi, 97):
        phi = _balls(cage)
        plain = bj.defects.smooth_window(
            bj.defects.wrap_angle(phi - d.angle) * r, 0.5 * d.width, d.edge
        )
        np.testing.assert_allclose(
            np.asarray(d.clearance(G, phi, 0.0, 0.0)), 3e-6 * np.asarray(plain), atol=1e-20
        )


def test_inner_defect_turns_with_shaft():
    d = bj.InnerRaceDefect(width=0.356e-3, depth=3e-6, angle=0.0)
    balls = _balls(1.0)
    assert float(d.clearance(G, balls, 0.0, 0.0)[0]) < 1e-12
    assert float(d.clearance(G, balls, 1.0, 0.0)[0]) == pytest.approx(3e-6)
    # Same physical width spans a larger angle on the smaller inner race.
    assert float(d.angular_width(G)) > float(_outer(0.356e-3).angular_width(G))


def test_ball_defect_strikes_twice_per_spin_on_one_ball():
    d = bj.BallDefect(width=0.356e-3, depth=3e-6, ball=2, edge=1e-7)
    phi = jnp.arange(9) * 2 * jnp.pi / 9
    spins = jnp.linspace(-0.3, 2 * jnp.pi - 0.3, 100001)
    c = jax.vmap(lambda s: d.clearance(G, phi, 0.0, s))(spins)
    assert float(jnp.abs(c[:, [0, 1, 3, 4, 5, 6, 7, 8]]).max()) == 0.0
    hit = np.asarray(c[:, 2] > 1.5e-6).astype(int)
    assert np.count_nonzero(np.diff(hit) == 1) == 2  # enters the defect twice per revolution


def test_window_derivative_wrt_width_nonzero():
    cages = jnp.linspace(1.5 * np.pi - 0.02, 1.5 * np.pi + 0.02, 4001)

    def area(w):
        d = bj.OuterRaceDefect(w, 3e-6)
        return jnp.sum(jax.vmap(lambda c: d.clearance(G, _balls(c), 0.0, 0.0))(cages))

    g = jax.grad(area)(0.356e-3)
    assert np.isfinite(float(g)) and float(g) > 0


@pytest.mark.parametrize(
    "width_mm, drop_um", [(0.178, 1.0), (0.356, 4.0), (0.533, 9.0), (0.711, 16.0)]
)
def test_max_drop_matches_physics_notes(width_mm, drop_um):
    drop = float(bj.max_drop(width_mm * 1e-3, G.ball_diameter)) * 1e6
    assert drop == pytest.approx(drop_um, abs=0.1)


@pytest.mark.parametrize(
    "kw",
    [
        dict(width=0.0, depth=1e-6),
        dict(width=-1e-4, depth=1e-6),
        dict(width=1e-4, depth=-1e-6),
        dict(width=float("nan"), depth=1e-6),
    ],
)
def test_bad_defects(kw):
    for cls in (bj.OuterRaceDefect, bj.InnerRaceDefect, bj.BallDefect):
        with pytest.raises(ValueError, match="width|depth"):
            cls(**kw)


def test_ball_profile_caps_depth_at_the_reachable_drop():
    w = 0.356e-3
    reach = float(bj.max_drop(w, G.ball_diameter))
    cages = 1.5 * np.pi - 3 * 2 * np.pi / 9 + jnp.linspace(-0.02, 0.02, 8001)
    for depth, peak in [(279e-6, reach), (2e-6, 2e-6)]:
        d = bj.OuterRaceDefect(w, depth, profile="ball", edge=1e-7)
        c = jax.vmap(lambda cage, d=d: d.clearance(G, _balls(cage), 0.0, 0.0)[3])(cages)
        assert float(c.max()) == pytest.approx(peak, rel=0.02)
        assert float(c[0]) < 1e-12  # outside the pit
    # The deep pit's profile is the ball's arc: no dependence on depth beyond the reach.
    deep = bj.OuterRaceDefect(w, 279e-6, profile="ball")
    deeper = bj.OuterRaceDefect(w, 1e-3, profile="ball")
    phi = _balls(1.5 * np.pi - 3 * 2 * np.pi / 9 + 0.003)
    np.testing.assert_allclose(
        np.asarray(deep.clearance(G, phi, 0.0, 0.0)), np.asarray(deeper.clearance(G, phi, 0.0, 0.0))
    )
    with pytest.raises(ValueError, match="profile"):
        bj.OuterRaceDefect(w, 1e-6, profile="round")


def _constant_speed_angles(rpm, t):
    """(cage, shaft, spin) angles (rad, wrapped) of a run without slip, as simulate's output
    samples see them (t = 0 at the first sample)."""
    m = bj.BearingModel.build(rpm=rpm, geometry=G)
    return [jnp.mod(float(r) * t, 2 * jnp.pi) for r in (m.cage_rate, m.shaft_rate, m.spin_rate)]


def _strikes(rpm, t):
    """Index of the half spin (one strike of a ball defect) each time of `t` falls in."""
    spin_rate = float(bj.BearingModel.build(rpm=rpm, geometry=G).spin_rate)
    return np.floor(spin_rate * np.asarray(t) / np.pi).astype(int)


def test_wandering_ball_defect_comes_and_goes():
    # Per strike (half a spin), the fixed-axis defect always reaches its full depth; the
    # wandering one reaches it on some strikes and stays near zero on others, and is
    # visible about `duty` of the time.
    depth = 3e-6
    wander = bj.BallWander.random(G, seed=1, duty=0.5, cycle_revolutions=2.0)
    fixed, wandering = (bj.BallDefect(0.3e-3, depth, wander=w) for w in (None, wander))
    t = jnp.arange(0.0, 0.4, 5e-6)
    angles = _constant_speed_angles(1800.0, t)
    strike = _strikes(1800.0, t)
    n = strike.max()  # the last strike is cut short
    for defect, full in ((fixed, n), (wandering, None)):
        c = np.asarray(defect.clearance_parts(G, *angles))
        peaks = np.array([c[strike == j].max() for j in range(n)]) / depth
        if full:
            np.testing.assert_allclose(peaks, 1.0, atol=1e-6)
        else:
            assert np.sum(peaks > 0.99) >= 0.2 * n and np.sum(peaks < 0.01) >= 0.2 * n
    visibility, drift = wander.state(wander.slow_phase(*angles))
    assert 0.35 < float(jnp.mean(visibility > 0.5)) < 0.65
    assert float(jnp.max(jnp.abs(drift))) == 0.0  # phase_rms 0: no drift


def test_wander_always_visible_is_the_fixed_axis_defect():
    t = jnp.linspace(0.0, 0.2, 20001)
    angles = _constant_speed_angles(1200.0, t)
    fixed = bj.BallDefect(0.3e-3, 3e-6)
    always = bj.BallDefect(0.3e-3, 3e-6, wander=bj.BallWander.random(G, duty=1.0))
    np.testing.assert_allclose(
        always.clearance_parts(G, *angles), fixed.clearance_parts(G, *angles), atol=1e-18
    )


def test_wander_drift_moves_the_strikes_and_keeps_the_depth_differentiable():
    t = jnp.linspace(0.0, 0.1, 2001)
    angles = _constant_speed_angles(1200.0, t)
    wander = bj.BallWander.random(G, seed=3, duty=1.0, phase_rms=0.5, cycle_revolutions=2.0)
    drift = wander.state(wander.slow_phase(*angles))[1]
    assert 0.2 < float(jnp.std(drift)) < 1.0

    def total(width, depth):
        d = bj.BallDefect(width, depth, wander=wander)
        balls = angles[0] + jnp.arange(G.n_balls)[:, None] * (2 * jnp.pi / G.n_balls)
        return jnp.sum(d.clearance(G, balls, angles[1], angles[2]))

    g_width, g_depth = jax.grad(total, argnums=(0, 1))(0.3e-3, 3e-6)
    assert np.isfinite(g_width) and g_width > 0 and np.isfinite(g_depth) and g_depth > 0


@pytest.mark.parametrize("kw", [{"duty": 0.0}, {"duty": 1.5}, {"cycle_revolutions": 0.0}, {"n": 0}])
def test_bad_wander(kw):
    with pytest.raises(ValueError):
        bj.BallWander.random(G, **kw)


def test_wandering_ball_impacts_come_and_go_in_the_response():
    # A short simulation: the response to each strike in the load zone (the fixed-axis
    # defect's, less the healthy bearing's) is there while the wander shows the defect and
    # gone while it hides it.
    wander = bj.BallWander.random(G, seed=1, duty=0.5, cycle_revolutions=2.0)
    kw = {"rpm": 1800.0, "duration": 0.1, "fs": 12_000.0}
    # A batch of two: depth 0 is the healthy bearing (one compilation for both).
    healthy, fixed = np.asarray(
        bj.simulate(bj.BallDefect(0.3e-3, jnp.array([0.0, 3e-6])), **kw).signal
    )
    wandering = np.asarray(bj.simulate(bj.BallDefect(0.3e-3, 3e-6, wander=wander), **kw).signal)
    fixed, wandering = fixed - healthy, wandering - healthy
    t = jnp.arange(len(healthy)) / kw["fs"]
    angles = _constant_speed_angles(kw["rpm"], t)
    visibility = np.asarray(wander.state(wander.slow_phase(*angles))[0])
    strike = _strikes(kw["rpm"], t)
    energy = np.array([np.sum(fixed[strike == j] ** 2) for j in range(strike.max())])
    seen, hidden = [], []
    for j in np.flatnonzero(energy > 0.01 * energy.max()):
        ratio = np.sum(wandering[strike == j] ** 2) / energy[j]
        inside = visibility[strike == j]
        if inside.min() > 0.95:
            seen.append(ratio)
        elif inside.max() < 0.05:
            hidden.append(ratio)
    assert seen and hidden
    assert all(0.7 < r < 1.5 for r in seen), seen
    assert all(r < 0.05 for r in hidden), hidden
