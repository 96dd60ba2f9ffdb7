"""The 4-DOF bearing model of Eq. (8): its state layout and the vector field.

The state `y` is a flat array: positions (x1, y1, x2, y2[, yr]) in m, then the matching
velocities in m/s, then three angles in rad: cage (ball 0's position), shaft, and ball spin
relative to the cage. Carrying the angles in the state, rather than computing them from t,
lets the fixed-step solver keep them wrapped to [0, 2 pi), so float32 does not lose the
phase over a long run; RK4 integrates their constant rates exactly.

Body 1 is the inner race with the shaft, body 2 the outer race with the housing; y points up,
the load W pushes the shaft down, so the load zone is at 6 o'clock (270 deg).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._kernels import sin_cos
from .contact import hertz_constant, hertz_force
from .defects import AbstractDefect, NoDefect
from .geometry import BearingGeometry, bearing
from .parameters import ModelParameters, Resonator, Slip

__all__ = ["BearingModel", "ModelParameters", "Resonator", "Slip", "vector_field"]


class BearingModel(eqx.Module):
    """Everything the vector field needs: geometry, parameters, defect and shaft speed.

    Build it with `BearingModel.build`; it is the `args` of `vector_field`.
    """

    geometry: BearingGeometry
    params: ModelParameters
    defect: AbstractDefect
    shaft_rate: ArrayLike  # rad/s
    hertz: ArrayLike  # N/m^1.5, resolved from params or geometry

    @classmethod
    def build(
        cls,
        defect: AbstractDefect | None = None,
        rpm: ArrayLike = 1750.0,
        geometry: BearingGeometry | str = "6205",
        params: ModelParameters | None = None,
    ) -> BearingModel:
        geometry = bearing(geometry)
        params = ModelParameters() if params is None else params
        k = hertz_constant(geometry) if params.hertz is None else params.hertz
        return cls(
            geometry=geometry,
            params=params,
            defect=NoDefect() if defect is None else defect,
            shaft_rate=jnp.asarray(rpm) * (2.0 * jnp.pi / 60.0),
            hertz=k,
        )

    @property
    def n_dof(self) -> int:
        """Number of translational degrees of freedom (4, or 5 with the resonator)."""
        return 4 if self.params.resonator is None else 5

    @property
    def state_size(self) -> int:
        return 2 * self.n_dof + 3

    @property
    def cage_rate(self) -> Array:
        """Cage angular speed w_c (rad/s), Eq. (3)."""
        return 0.5 * (1.0 - self.geometry.diameter_ratio) * self.shaft_rate

    @property
    def spin_rate(self) -> Array:
        """Ball spin speed w_r relative to the cage (rad/s), Eq. (11)."""
        g = self.geometry
        return (
            0.5 * self.shaft_rate * g.pitch_diameter / g.ball_diameter * (1.0 - g.diameter_ratio**2)
        )

    def ball_kinematics(self, angles: Array) -> tuple[Array, Array, Array, Array]:
        """What depends on the three angles (cage, shaft, spin; rad) alone: each ball's
        angle phi_i (rad), its cos and sin, and its gap, the clearance plus the defect's
        extra clearance (m). Shapes (n_balls, *batch), where `angles` is (3, *batch).

        Split from the rest of the vector field so that a solver can reuse it between
        stages at the same angles (see `solver.integrate_rk4`); it is
        `expand_kinematics(angle_kinematics(angles))`.
        """
        return self.expand_kinematics(self.angle_kinematics(angles))

    def angle_kinematics(self, angles: Array) -> tuple:
        """The per-bearing part of `ball_kinematics` (nothing per ball): the cage angle, its
        sin and cos, and the defect's `clearance_parts`. A solver can keep this in memory
        and expand it per ball where it is used (`expand_kinematics`, a few operations)."""
        cage, shaft, spin = angles[0], angles[1], angles[2]
        sin_c, cos_c = sin_cos(cage)
        return cage, sin_c, cos_c, self.defect.clearance_parts(self.geometry, cage, shaft, spin)

    def expand_kinematics(self, compact: tuple) -> tuple[Array, Array, Array, Array]:
        """`ball_kinematics` from `angle_kinematics`."""
        z = self.geometry.n_balls
        cage, sin_c, cos_c, parts = compact
        # One sin/cos of the cage angle, rotated to each ball by constants (angle addition):
        # the hot loop's trigonometry does not grow with the number of balls.
        # Ball arrays are (n_balls, *batch): angles may carry trailing batch axes (the
        # batch-minor layout of `solver`'s batched loop), so the constants get trailing 1s.
        offsets = (np.arange(z) * (2.0 * np.pi / z)).reshape((z,) + (1,) * jnp.ndim(cage))
        cos_o, sin_o = (jnp.asarray(f(offsets), cage.dtype) for f in (np.cos, np.sin))
        cos = cos_c * cos_o - sin_c * sin_o
        sin = sin_c * cos_o + cos_c * sin_o
        phi = cage + jnp.asarray(offsets, cage.dtype)
        gap = self.params.clearance + self.defect.expand_clearance(self.geometry, parts, phi)
        return phi, cos, sin, gap

    def contact_forces(self, y: Array, kinematics: tuple[Array, Array, Array, Array]) -> Array:
        """Contact force on each ball (N) of state `y`, given its `ball_kinematics`."""
        _, cos, sin, gap = kinematics
        # Eq. (12): relative approach along each ball's line, less clearance and defect.
        deflection = (y[0] - y[2]) * cos + (y[1] - y[3]) * sin - gap
        return hertz_force(deflection, self.hertz, self.params.contact_smoothing)

    def ball_forces(self, y: Array) -> tuple[Array, Array, Array, Array]:
        """Contact force on each ball (N), the ball angles phi_i (rad) and their cos, sin."""
        n = self.n_dof
        kinematics = self.ball_kinematics(y[2 * n : 2 * n + 3])
        phi, cos, sin, _ = kinematics
        return self.contact_forces(y, kinematics), phi, cos, sin

    def accelerations(self, t: ArrayLike, y: Array) -> Array:
        """Accelerations of the translational DOFs (m/s^2), Eq. (8)."""
        n = self.n_dof
        return self._accelerations(y, self.ball_kinematics(y[2 * n : 2 * n + 3]))

    def _accelerations(self, y: Array, kinematics: tuple[Array, Array, Array, Array]) -> Array:
        p = self.params
        n = self.n_dof
        q, v = y[:n], y[n : 2 * n]
        _, cos, sin, _ = kinematics
        force = self.contact_forces(y, kinematics)
        fx = jnp.sum(force * cos, axis=0)
        fy = jnp.sum(force * sin, axis=0)
        # The shaft spring and damper couple shaft and housing; unlike Eq. (8) as printed,
        # whose housing rows keep the damper reaction but drop the spring's, both reactions
        # act on the housing, so the internal forces balance.
        sx = p.shaft_stiffness * (q[0] - q[2]) + p.shaft_damping * (v[0] - v[2])
        sy = p.shaft_stiffness * (q[1] - q[3]) + p.shaft_damping * (v[1] - v[3])
        a1x = (-sx - fx) / p.inner_mass
        a1y = (-sy - fy - p.load) / p.inner_mass
        h2x = p.housing_stiffness_x * q[2] + p.housing_damping_x * v[2]
        h2y = p.housing_stiffness_y * q[3] + p.housing_damping_y * v[3]
        if p.resonator is None:
            a2x = (sx + fx - h2x) / p.outer_mass
            a2y = (sy + fy - h2y) / p.outer_mass
            return _stack([a1x, a1y, a2x, a2y])
        r = p.resonator
        sr = r.stiffness * (q[4] - q[3]) + r.damping * (v[4] - v[3])
        a2x = (sx + fx - h2x) / p.outer_mass
        a2y = (sy + fy - h2y + sr) / p.outer_mass
        ar = -sr / r.mass
        return _stack([a1x, a1y, a2x, a2y, ar])

    def derivative(
        self, t: ArrayLike, y: Array, kinematics: tuple[Array, Array, Array, Array]
    ) -> Array:
        """dy/dt at state `y`, given the `ball_kinematics` of its angles."""
        rates = self.angle_rates(t)
        rates = jnp.broadcast_to(
            rates.reshape(rates.shape + (1,) * (y.ndim - rates.ndim)), (3,) + y.shape[1:]
        )
        return jnp.concatenate([self.translational_derivative(y, kinematics), rates])

    def translational_derivative(
        self, y: Array, kinematics: tuple[Array, Array, Array, Array]
    ) -> Array:
        """d/dt of the positions and velocities (the first 2 n_dof entries of `derivative`)
        at state `y`, of which only those entries are read, given its `ball_kinematics`."""
        n = self.n_dof
        return jnp.concatenate([y[n : 2 * n], self._accelerations(y, kinematics)])

    def angle_rates(self, t: ArrayLike) -> Array:
        """d/dt of (cage, shaft, spin) angles (rad/s)."""
        cage = self.cage_rate
        if self.params.slip is not None:
            cage = cage * self.params.slip.speed_factor(jnp.asarray(t), self.cage_rate)
        return _stack([cage, self.shaft_rate, self.spin_rate])

    def initial_state(self, cage_angle: ArrayLike = 0.0) -> Array:
        """Static equilibrium of the healthy bearing under the load, at rest (state vector).

        Starting there instead of at the paper's x0 = y0 = 1 um skips most of the start-up
        transient. The vertical shaft-housing offset solves k1 e + F_y(e) = -W by Newton's
        method (a fixed number of iterations, so it is differentiable and jit-safe).
        """
        p = self.params
        n = self.n_dof
        z = self.geometry.n_balls
        e0 = jnp.asarray(-p.load / p.shaft_stiffness)
        phi = cage_angle + jnp.arange(z, dtype=e0.dtype) * (2.0 * jnp.pi / z)
        sin = jnp.sin(phi)

        def residual(e):
            f = hertz_force(e * sin - p.clearance, self.hertz, p.contact_smoothing)
            return p.shaft_stiffness * e + jnp.sum(f * sin) + p.load

        def newton(e, _):
            r, dr = jax.jvp(residual, (e,), (jnp.ones_like(e),))
            return e - r / dr, None

        e, _ = jax.lax.scan(newton, e0, None, length=30)
        y2 = -p.load / p.housing_stiffness_y
        q = [0.0, y2 + e, 0.0, y2] + [y2] * (n - 4)
        angles = [cage_angle, 0.0, 0.0]
        return jnp.stack([jnp.asarray(a, dtype=e.dtype) for a in q + [0.0] * n + angles])


def _stack(xs: list) -> Array:
    """`jnp.stack` along a new leading axis, broadcasting the entries to one shape first (in
    the batched layout some are per configuration and some shared)."""
    shape = jnp.broadcast_shapes(*(jnp.shape(x) for x in xs))
    return jnp.stack([jnp.broadcast_to(x, shape) for x in xs])


def vector_field(t: ArrayLike, y: Array, args: BearingModel) -> Array:
    """dy/dt of the bearing model, with diffrax's signature `f(t, y, args)`."""
    model = args
    n = model.n_dof
    return model.derivative(t, y, model.ball_kinematics(y[2 * n : 2 * n + 3]))
