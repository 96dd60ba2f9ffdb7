"""The lumped parameters of Eq. (8), and the optional housing resonator and cage slip.

SI units throughout; the sources of the defaults are in docs/model.md.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._checks import NON_NEGATIVE, POSITIVE, Pending, Rule, check


class Resonator(eqx.Module):
    """A single-DOF high-frequency resonator on the housing, moving vertically.

    It stands for the sensor / structure resonance that carries the fault impacts in real
    recordings; when present, the measured `signal` is its acceleration.

    Attributes:
        frequency_hz: natural frequency (Hz) on a fixed base. The default, 3.5 kHz, is where
            analyses of the CWRU records put the drive-end fault resonance (3-4 kHz,
            docs/model.md); Sawalhi & Randall
            (2008) used 15 kHz, which lies above 12 kHz data's Nyquist frequency.
        damping_ratio: fraction of critical damping (-), 0.05 as in Sawalhi & Randall.
        mass: mass (kg), 1 kg as in Sawalhi & Randall.
    """

    frequency_hz: ArrayLike = 3500.0
    damping_ratio: ArrayLike = 0.05
    mass: ArrayLike = 1.0

    def __check_init__(self):
        _check_fields(self, _RESONATOR_RULES, None)

    @property
    def stiffness(self) -> Array:
        return self.mass * (2.0 * jnp.pi * self.frequency_hz) ** 2

    @property
    def damping(self) -> Array:
        return 2.0 * self.damping_ratio * self.mass * 2.0 * jnp.pi * self.frequency_hz


class Slip(eqx.Module):
    """Seeded random cage-speed fluctuation, the slip of real bearings.

    The cage speed becomes w_c (1 + g(t)) with g a sum of `n` cosines of random phase and of
    random frequencies between 0.05 and 0.5 times the cage frequency, scaled to rms `rms`
    (1-2 % is typical). Ball passes then jitter and the higher envelope harmonics smear, as
    on real rigs. Build it with `Slip.random`.
    """

    rms: ArrayLike
    frequency_ratios: Array  # times the cage frequency, shape (n,)
    phases: Array  # rad, shape (n,)

    @classmethod
    def random(cls, rms: float = 0.01, seed: int = 0, n: int = 8) -> Slip:
        rng = np.random.default_rng(seed)
        return cls(
            rms=rms,
            frequency_ratios=jnp.asarray(rng.uniform(0.05, 0.5, n)),
            phases=jnp.asarray(rng.uniform(0.0, 2.0 * np.pi, n)),
        )

    def speed_factor(self, t: Array, cage_rate: Array) -> Array:
        """1 + g(t), the relative cage speed at time t (s), cage rate in rad/s."""
        # Terms along axis 0, (n, *batch): cage_rate may be one rate per configuration (the
        # batch-minor layout of `solver.integrate_rk4`).
        trailing = (1,) * jnp.ndim(cage_rate)
        omega = self.frequency_ratios.reshape((-1,) + trailing) * cage_rate
        phases = self.phases.reshape((-1,) + trailing)
        g = jnp.sum(jnp.cos(omega * t + phases), axis=0) * math.sqrt(2.0 / self.phases.shape[0])
        return 1.0 + self.rms * g


class ModelParameters(eqx.Module):
    """Lumped parameters of Eq. (8), SI units.

    Defaults: rotor mass 5.5 kg from the paper's Table 1; the stiffnesses and damping of the
    shaft (7.42e7 N/m, 1376.8 N s/m) and housing (6.64 kg, 1.51e7 N/m, 2210.7 N s/m) from the
    Sawalhi & Randall (2008) lineage (docs/model.md). Clearance 5 um (CN class for a 25 mm bore)
    and load 1000 N are chosen together: a radial load above k_shaft * C_r (about 370 N) is
    needed for balls to touch at all, and 1000 N gives a load zone of about +-60 deg with
    three balls in contact and about 6 um of contact deflection, so a few-um defect unloads a
    ball without the model falling into the no-contact trap (docs/model.md).

    Attributes:
        inner_mass: m1, inner race and shaft (kg).
        outer_mass: m2, outer race and housing (kg).
        shaft_stiffness: k1x = k1y (N/m), between shaft and housing.
        shaft_damping: c1 (N s/m).
        housing_stiffness_x, housing_stiffness_y: k2x, k2y (N/m), housing to ground.
        housing_damping_x, housing_damping_y: c2x, c2y (N s/m).
        load: radial load W (N), pushing the shaft down (-y).
        clearance: radial internal clearance C_r (m).
        hertz: ball load-deflection constant K (N/m^1.5); None computes it from the
            geometry with Eq. (6).
        contact_smoothing: softplus length scale of the contact (m); see `smooth_max0`.
        resonator: optional housing resonator (off by default: the paper's model).
        slip: optional random cage slip (off by default).
    """

    inner_mass: ArrayLike = 5.5
    outer_mass: ArrayLike = 6.64
    shaft_stiffness: ArrayLike = 7.42e7
    shaft_damping: ArrayLike = 1376.8
    housing_stiffness_x: ArrayLike = 1.51e7
    housing_stiffness_y: ArrayLike = 1.51e7
    housing_damping_x: ArrayLike = 2210.7
    housing_damping_y: ArrayLike = 2210.7
    load: ArrayLike = 1000.0
    clearance: ArrayLike = 5e-6
    hertz: ArrayLike | None = None
    contact_smoothing: ArrayLike = 5e-8
    resonator: Resonator | None = None
    slip: Slip | None = None

    def __check_init__(self):
        _check_fields(self, _PARAMETER_RULES, None)

    def check(self, pending: Pending) -> None:
        """Check every field against its rule: a ValueError for a concrete value out of
        range; a traced one's condition goes to `pending` (see `_checks.raise_if`)."""
        _check_fields(self, _PARAMETER_RULES, pending)
        if self.resonator is not None:
            _check_fields(self.resonator, _RESONATOR_RULES, pending)


_PARAMETER_RULES: dict[str, Rule] = {
    "inner_mass": POSITIVE,
    "outer_mass": POSITIVE,
    "shaft_stiffness": POSITIVE,
    "shaft_damping": NON_NEGATIVE,
    "housing_stiffness_x": POSITIVE,
    "housing_stiffness_y": POSITIVE,
    "housing_damping_x": NON_NEGATIVE,
    "housing_damping_y": NON_NEGATIVE,
    "load": NON_NEGATIVE,
    "clearance": NON_NEGATIVE,  # a preload (negative clearance) is not modelled
    "hertz": POSITIVE,
    "contact_smoothing": POSITIVE,
}
_RESONATOR_RULES: dict[str, Rule] = {
    "frequency_hz": POSITIVE,
    "damping_ratio": NON_NEGATIVE,
    "mass": POSITIVE,
}


def _check_fields(module: eqx.Module, rules: dict[str, Rule], pending: Pending | None) -> None:
    """Check the fields of `module` named in `rules` (`_checks.check`); None fields are
    skipped, and traced ones too where `pending` is None (`__check_init__`)."""
    for name, rule in rules.items():
        value = getattr(module, name)
        if value is not None:
            check(name, value, rule, pending)
