"""Bearing geometry, presets and the kinematic fault frequencies.

All lengths in metres, angles in radians, speeds in rev/min only where the name says `rpm`.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

_INCH = 25.4e-3


class BearingGeometry(eqx.Module):
    """Geometry and material of a deep-groove ball bearing.

    Attributes:
        name: preset name, for reports.
        n_balls: number of balls Z (static: it sets array shapes).
        ball_diameter: ball diameter d (m).
        pitch_diameter: pitch diameter D (m).
        contact_angle: contact angle alpha (rad).
        inner_conformity: inner groove radius over ball diameter f_i (-).
        outer_conformity: outer groove radius over ball diameter f_o (-).
        young_modulus: Young's modulus of balls and races E (Pa).
        poisson_ratio: Poisson's ratio nu (-).
    """

    name: str = eqx.field(static=True)
    n_balls: int = eqx.field(static=True)
    ball_diameter: float
    pitch_diameter: float
    contact_angle: float = 0.0
    inner_conformity: float = 0.52
    outer_conformity: float = 0.52
    young_modulus: float = 208e9
    poisson_ratio: float = 0.3

    @property
    def diameter_ratio(self) -> Array:
        """d cos(alpha) / D (-)."""
        return self.ball_diameter * jnp.cos(self.contact_angle) / self.pitch_diameter

    @property
    def outer_race_radius(self) -> Array:
        """Radius of the outer-race contact track, (D + d) / 2 (m)."""
        return 0.5 * (self.pitch_diameter + self.ball_diameter)

    @property
    def inner_race_radius(self) -> Array:
        """Radius of the inner-race contact track, (D - d) / 2 (m)."""
        return 0.5 * (self.pitch_diameter - self.ball_diameter)

    @property
    def ball_radius(self) -> Array:
        """Ball radius d / 2 (m)."""
        return 0.5 * self.ball_diameter

    @property
    def ball_spacing(self) -> float:
        """Angle between neighbouring balls, 2 pi / Z (rad)."""
        return 2.0 * math.pi / self.n_balls


# Sources: "paper" is the seed paper's Table 1. "6205" is the CWRU drive-end SKF 6205-2RS JEM
# (ball 0.3126 in, pitch 1.537 in, 9 balls; CWRU bearing page). "6203" is the CWRU fan-end
# SKF 6203-2RS JEM (ball 0.2656 in, pitch 1.122 in, 8 balls; same page).

BEARINGS: dict[str, BearingGeometry] = {
    "paper": BearingGeometry(name="paper", n_balls=9, ball_diameter=8e-3, pitch_diameter=39e-3),
    "6205": BearingGeometry(
        name="6205", n_balls=9, ball_diameter=0.3126 * _INCH, pitch_diameter=1.537 * _INCH
    ),
    "6203": BearingGeometry(
        name="6203", n_balls=8, ball_diameter=0.2656 * _INCH, pitch_diameter=1.122 * _INCH
    ),
}
DEFAULT_BEARING = "6205"


def bearing(name: str | BearingGeometry = DEFAULT_BEARING) -> BearingGeometry:
    """Return a preset by name ("6205", "paper", "6203"), or pass a geometry through."""
    if isinstance(name, BearingGeometry):
        return name
    try:
        return BEARINGS[str(name)]
    except KeyError:
        raise ValueError(
            f"unknown bearing {name!r}: choose one of {', '.join(sorted(BEARINGS))}"
        ) from None


class FaultFrequencies(eqx.Module):
    """Kinematic frequencies of a bearing at one shaft speed, all in Hz.

    Attributes:
        fr: shaft rotation frequency.
        ftf: fundamental train (cage) frequency, Eq. (3) over 2 pi.
        bpfo: ball pass frequency, outer race.
        bpfi: ball pass frequency, inner race.
        bsf: ball spin frequency (one revolution of a ball about its own axis; a ball defect
            strikes the races at 2 * bsf).
    """

    fr: Array
    ftf: Array
    bpfo: Array
    bpfi: Array
    bsf: Array

    def as_dict(self) -> dict[str, float]:
        """Plain floats, keys fr, ftf, bpfo, bpfi, bsf."""
        return {k: float(getattr(self, k)) for k in ("fr", "ftf", "bpfo", "bpfi", "bsf")}


def fault_frequencies(geometry: BearingGeometry, rpm: ArrayLike) -> FaultFrequencies:
    """Kinematic fault frequencies (Hz) at shaft speed `rpm` (rev/min), no slip."""
    fr = jnp.asarray(rpm) / 60.0
    ratio = geometry.diameter_ratio
    z = geometry.n_balls
    return FaultFrequencies(
        fr=fr,
        ftf=0.5 * fr * (1.0 - ratio),
        bpfo=0.5 * z * fr * (1.0 - ratio),
        bpfi=0.5 * z * fr * (1.0 + ratio),
        bsf=0.5 * fr * geometry.pitch_diameter / geometry.ball_diameter * (1.0 - ratio**2),
    )
