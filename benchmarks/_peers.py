"""Peer implementations of the bearing model, for the benchmarks only.

Each peer implements exactly the equations of `bearing_jax.model` (Eq. 8 with the shaft
spring reaction on the housing, the softplus-smoothed Hertz contact, the sigmoid-edged
outer-race defect window) for the 4-DOF model with an `OuterRaceDefect` or no defect, and
`check_*` functions assert agreement with `bearing_jax` on a short run before anything is
timed:

- `numba_rk4`: a hand-written RK4 loop compiled by numba (the optional `bench` extra), the
  straightforward way: per-ball `cos`/`sin`, the defect window evaluated for every ball,
  `log1p(exp(-|u|))` softplus; `hard=True` replaces the softplus by `max(delta, 0)`.
- `numpy_rhs`: a numpy right-hand side (vectorised over the balls) for `scipy.integrate`.
- `diffrax_rk4`: the classical RK4 tableau as a diffrax solver, at a constant step.

The physical parameters travel as one float64 array (`pack`), in the order of `FIELDS`.
"""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import bearing_jax as bj

FIELDS = (
    "m1",
    "m2",
    "k1",
    "c1",
    "k2x",
    "k2y",
    "c2x",
    "c2y",
    "load",
    "clearance",
    "hertz",
    "eps",
    "cage_rate",
    "shaft_rate",
    "spin_rate",
    "depth",
    "half_width",
    "edge",
    "centre",
    "radius",
)
N_BALLS = 9
STATE = 11  # x1, y1, x2, y2, their velocities, cage, shaft and spin angles


def pack(model: bj.BearingModel) -> np.ndarray:
    """The peers' parameter array for a 4-DOF `BearingModel` (float64, order of FIELDS)."""
    p, g, d = model.params, model.geometry, model.defect
    if p.resonator is not None or p.slip is not None or g.n_balls != N_BALLS:
        raise ValueError("the peers implement the 4-DOF, 9-ball model without slip")
    if isinstance(d, bj.NoDefect):
        defect = (0.0, 1e-3, 1e-5, 0.0, 1.0)
    elif isinstance(d, bj.OuterRaceDefect) and getattr(d, "profile", "flat") == "flat":
        defect = (d.depth, 0.5 * d.width, d.edge, d.angle, g.outer_race_radius)
    else:
        raise ValueError("the peers implement NoDefect and the flat OuterRaceDefect only")
    values = (
        p.inner_mass,
        p.outer_mass,
        p.shaft_stiffness,
        p.shaft_damping,
        p.housing_stiffness_x,
        p.housing_stiffness_y,
        p.housing_damping_x,
        p.housing_damping_y,
        p.load,
        p.clearance,
        model.hertz,
        p.contact_smoothing,
        model.cage_rate,
        model.shaft_rate,
        model.spin_rate,
        *defect,
    )
    return np.array([float(np.asarray(v)) for v in values], dtype=np.float64)


# --------------------------------------------------------------------------- numpy / scipy


def numpy_rhs(t: float, y: np.ndarray, prm: np.ndarray) -> np.ndarray:
    """dy/dt with numpy, vectorised over the balls (the signature scipy's solve_ivp calls)."""
    m1, m2, k1, c1, k2x, k2y, c2x, c2y, load, clr, hertz, eps = prm[:12]
    cage_rate, shaft_rate, spin_rate, depth, half, edge, centre, radius = prm[12:]
    phi = y[8] + np.arange(N_BALLS) * (2.0 * np.pi / N_BALLS)
    cos, sin = np.cos(phi), np.sin(phi)
    offset = centre - phi
    offset = (offset - 2.0 * np.pi * np.round(offset / (2.0 * np.pi))) * radius
    window = _sigmoid((half + offset) / edge) * _sigmoid((half - offset) / edge)
    delta = (y[0] - y[2]) * cos + (y[1] - y[3]) * sin - clr - depth * window
    u = delta / eps
    soft = eps * (np.maximum(u, 0.0) + np.log1p(np.exp(-np.abs(u))))
    force = hertz * soft * np.sqrt(soft)
    fx, fy = np.dot(force, cos), np.dot(force, sin)
    sx = k1 * (y[0] - y[2]) + c1 * (y[4] - y[6])
    sy = k1 * (y[1] - y[3]) + c1 * (y[5] - y[7])
    out = np.empty(STATE)
    out[:4] = y[4:8]
    out[4] = (-sx - fx) / m1
    out[5] = (-sy - fy - load) / m1
    out[6] = (sx + fx - k2x * y[2] - c2x * y[6]) / m2
    out[7] = (sy + fy - k2y * y[3] - c2y * y[7]) / m2
    out[8:] = cage_rate, shaft_rate, spin_rate
    return out


def _sigmoid(x):
    # Two-sided, so exp never overflows (the window's arguments reach -1e4).
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def numpy_accelerations(ys: np.ndarray, prm: np.ndarray) -> np.ndarray:
    """Accelerations (m/s^2, shape (n, 4)) of the states `ys` (n, 11), from `numpy_rhs`."""
    return np.stack([numpy_rhs(0.0, y, prm)[4:8] for y in ys])


# --------------------------------------------------------------------------------- numba


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


_NUMBA_CACHE: dict[str, object] = {}


def numba_rk4():
    """The compiled numba loop `run(y0, dt, n_samples, n_sub, prm, hard) -> (n_samples, 11)`.

    Compiled on the first call (cached for the process); raises ImportError without numba.
    """
    if "run" in _NUMBA_CACHE:
        return _NUMBA_CACHE["run"]
    import numba

    two_pi = 2.0 * math.pi

    @numba.njit(cache=False, fastmath=False)
    def field(y, prm, hard, out):
        m1, m2, k1, c1 = prm[0], prm[1], prm[2], prm[3]
        k2x, k2y, c2x, c2y = prm[4], prm[5], prm[6], prm[7]
        load, clr, hertz, eps = prm[8], prm[9], prm[10], prm[11]
        depth, half, edge, centre, radius = prm[15], prm[16], prm[17], prm[18], prm[19]
        dx = y[0] - y[2]
        dy = y[1] - y[3]
        fx = 0.0
        fy = 0.0
        for i in range(N_BALLS):
            phi = y[8] + i * (two_pi / N_BALLS)
            c = math.cos(phi)
            s = math.sin(phi)
            off = centre - phi
            off = (off - two_pi * np.round(off / two_pi)) * radius
            a = (half + off) / edge
            b = (half - off) / edge
            sa = 1.0 / (1.0 + math.exp(-a)) if a >= 0 else math.exp(a) / (1.0 + math.exp(a))
            sb = 1.0 / (1.0 + math.exp(-b)) if b >= 0 else math.exp(b) / (1.0 + math.exp(b))
            delta = dx * c + dy * s - clr - depth * sa * sb
            if hard:
                x = delta if delta > 0.0 else 0.0
            else:
                u = delta / eps
                x = eps * (max(u, 0.0) + math.log1p(math.exp(-abs(u))))
            f = hertz * x * math.sqrt(x)
            fx += f * c
            fy += f * s
        sx = k1 * dx + c1 * (y[4] - y[6])
        sy = k1 * dy + c1 * (y[5] - y[7])
        out[0] = y[4]
        out[1] = y[5]
        out[2] = y[6]
        out[3] = y[7]
        out[4] = (-sx - fx) / m1
        out[5] = (-sy - fy - load) / m1
        out[6] = (sx + fx - k2x * y[2] - c2x * y[6]) / m2
        out[7] = (sy + fy - k2y * y[3] - c2y * y[7]) / m2
        out[8] = prm[12]
        out[9] = prm[13]
        out[10] = prm[14]

    @numba.njit(cache=False, fastmath=False)
    def run(y0, dt, n_samples, n_sub, prm, hard):
        y = y0.copy()
        k1 = np.empty(STATE)
        k2 = np.empty(STATE)
        k3 = np.empty(STATE)
        k4 = np.empty(STATE)
        tmp = np.empty(STATE)
        ys = np.empty((n_samples, STATE))
        for k in range(n_samples):
            for _ in range(n_sub):
                field(y, prm, hard, k1)
                for j in range(STATE):
                    tmp[j] = y[j] + 0.5 * dt * k1[j]
                field(tmp, prm, hard, k2)
                for j in range(STATE):
                    tmp[j] = y[j] + 0.5 * dt * k2[j]
                field(tmp, prm, hard, k3)
                for j in range(STATE):
                    tmp[j] = y[j] + dt * k3[j]
                field(tmp, prm, hard, k4)
                for j in range(STATE):
                    y[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            for j in range(8, STATE):  # keep the angles wrapped, as bearing_jax does
                y[j] = y[j] % two_pi
            ys[k] = y
        return ys

    _NUMBA_CACHE["run"] = run
    return run


# ------------------------------------------------------------------------------- diffrax


class RK4(diffrax.AbstractERK):
    """The classical fourth-order Runge-Kutta method as a diffrax solver (constant step)."""

    tableau = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.array([0.0, 0.0, 0.0, 0.0]),
        a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    )
    interpolation_cls = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4


# ------------------------------------------------------------------------ consistency


def _model_and_state(defect=None, params=None, rpm=1750.0):
    model = bj.BearingModel.build(
        bj.OuterRaceDefect(0.356e-3, 3e-6) if defect is None else defect, rpm, params=params
    )
    return model, np.asarray(model.initial_state(0.3))


def check_numpy_rhs(n: int = 5, rtol: float = 1e-9) -> float:
    """Assert `numpy_rhs` equals `bearing_jax.vector_field` on perturbed states."""
    model, y0 = _model_and_state()
    prm = pack(model)
    rng = np.random.default_rng(0)
    worst = 0.0
    field = jax.jit(bj.vector_field)  # compiled once, not dispatched op by op
    for k in range(n):
        y = y0.copy()
        y[:8] += rng.normal(0.0, 1e-6, 8) * np.r_[np.ones(4), 1e3 * np.ones(4)]
        y[8] = 1.5 * np.pi - 0.02 + 0.01 * k  # a ball near the defect
        ref = np.asarray(field(0.0, jnp.asarray(y), model))
        got = numpy_rhs(0.0, y, prm)
        err = np.max(np.abs(got - ref) / (np.abs(ref) + 1e-3))
        worst = max(worst, float(err))
    assert worst < rtol, f"numpy_rhs disagrees with bearing_jax.vector_field: {worst:.3g}"
    return worst


def check_numba(n_samples: int = 96, n_sub: int = 22, rtol: float = 1e-8) -> dict[str, float]:
    """Assert the numba loop reproduces `bearing_jax.solver.integrate_rk4` (softplus), and
    its hard-max variant the same model with a 1e-13 m contact smoothing."""
    from bearing_jax.solver import integrate_rk4

    run = numba_rk4()
    dt = 1.0 / 48_000.0 / n_sub
    # One compiled reference for both models (their parameters are traced).
    reference = jax.jit(lambda model, y0: integrate_rk4(model, y0, dt, n_samples, n_sub))
    out = {}
    for hard, params in ((False, None), (True, bj.ModelParameters(contact_smoothing=1e-13))):
        model, y0 = _model_and_state(params=params)
        ref = np.asarray(reference(model, jnp.asarray(y0)))
        got = run(y0, dt, n_samples, n_sub, pack(model), hard)
        # Velocities (entries 4-7) carry the vibration; compare them relative to their scale.
        err = float(np.max(np.abs(got[:, 4:8] - ref[:, 4:8])) / np.max(np.abs(ref[:, 4:8])))
        tol = rtol if not hard else 1e-5  # the hard max is the 1e-13 softplus to ~1e-7
        assert err < tol, f"numba (hard={hard}) disagrees with bearing_jax: {err:.3g}"
        out["hard" if hard else "softplus"] = err
    return out
