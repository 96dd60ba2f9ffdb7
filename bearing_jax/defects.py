"""Localised defects (Eqs. 9-11): the extra radial clearance each ball sees.

A defect of physical width `width` (m) along the race (or ball) surface spans the angle
`width / r` on the body it sits on, with `r` that body's contact radius. Inside that window
the ball sees an extra clearance `depth` (the paper's d_r, m). The window edges are sigmoids
of length `edge` (m, measured along the surface) so that the response, and its derivative
with respect to the width, are smooth; as `edge` -> 0 the paper's rectangular window returns.
"""

from __future__ import annotations

import abc
import math
import statistics
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._checks import NON_NEGATIVE, POSITIVE, check
from ._kernels import floor_remainder, logistic, sin_cos, smooth_max0
from .geometry import BearingGeometry, bearing, fault_frequencies

# Default edge length (m): about 3 solver steps of surface travel at 1750 rpm and 0.01 deg,
# short against the smallest CWRU pit (0.178 mm).
DEFAULT_EDGE = 5e-6
_OUTER_RACE_SIX_OCLOCK = 1.5 * math.pi  # y is up, so 270 deg is the bottom of the bearing.


def wrap_angle(angle: ArrayLike) -> Array:
    """Wrap an angle (rad) into [-pi, pi] (round-based: a fraction of fmod's cost)."""
    angle = jnp.asarray(angle)
    return angle - (2.0 * jnp.pi) * jnp.round(angle / (2.0 * jnp.pi))


def smooth_window(offset: ArrayLike, half_width: ArrayLike, edge: ArrayLike) -> Array:
    """Smooth indicator of |offset| < half_width, sigmoid edges of scale `edge` (same units)."""
    inverse = 1.0 / edge
    return logistic((half_width + offset) * inverse) * logistic((half_width - offset) * inverse)


def max_drop(width: ArrayLike, ball_diameter: ArrayLike) -> Array:
    """Largest depth (m) a ball of `ball_diameter` can sink into a pit of `width` (m).

    A ball wider than the pit rests on both edges: its centre drops r - sqrt(r^2 - w^2/4),
    about w^2 / (8 r) (1.0 um for 0.178 mm and a 7.94 mm ball). Pits wider than the ball
    return the ball radius.
    """
    r = 0.5 * jnp.asarray(ball_diameter)
    half = jnp.minimum(0.5 * jnp.asarray(width), r)
    return r - jnp.sqrt(jnp.maximum(r**2 - half**2, 0.0))


class AbstractDefect(eqx.Module):
    """A localised defect: maps the ball positions to each ball's extra clearance (m).

    A defect type also knows its own kinematics and names, as class-level facts that hold
    without an instance (so `OuterRaceDefect.fault_frequency(geometry, rpm)` works before a
    width is known):

    - `fault`: its short name ("outer", "inner", "ball"; "none" for a healthy bearing), the
      name the CLI and the results use;
    - `family`: the label of its characteristic envelope line ("BPFO", "BPFI", "2BSF");
    - `fault_frequency`: that line's frequency (Hz) at a shaft speed;
    - `sideband_name` and `sideband_frequency`: the modulation that splits each harmonic
      into sidebands (the shaft rate fr for an inner-race defect, which turns with the
      shaft; the cage rate FTF for a ball defect, which goes round with the cage), or None;
    - `harmonic_label(k)` and `sideband_label(k, sign)`: the names of those lines.
    """

    fault: ClassVar[str]
    family: ClassVar[str]
    description: ClassVar[str]  # e.g. "outer-race", for "outer-race fault"
    sideband_name: ClassVar[str | None] = None

    @classmethod
    @abc.abstractmethod
    def fault_frequency(cls, geometry: BearingGeometry, rpm: ArrayLike) -> Array:
        """Frequency (Hz) of the defect's characteristic envelope line at `rpm` (rev/min)."""

    @classmethod
    def sideband_frequency(cls, geometry: BearingGeometry, rpm: ArrayLike) -> Array | None:
        """Spacing (Hz) of the sidebands around each harmonic, or None (no modulation)."""
        return None

    @classmethod
    def harmonic_order(cls, k: int) -> int:
        """The multiple of the family's base frequency that harmonic `k` (1, 2, ...) is: k, or
        2 k for "2BSF" (a ball defect strikes twice per spin)."""
        return 2 * k if cls.family.startswith("2") else k

    @classmethod
    def harmonic_label(cls, k: int) -> str:
        """Name of the k-th harmonic (k >= 1): "BPFO", "2BPFO", ...; "2BSF", "4BSF", ..."""
        base = cls.family.lstrip("0123456789")
        order = cls.harmonic_order(k)
        return base if order == 1 else f"{order}{base}"

    @classmethod
    def sideband_label(cls, k: int, sign: int) -> str:
        """Name of the lower (`sign` < 0) or upper sideband of the k-th harmonic."""
        return f"{cls.harmonic_label(k)}{'-' if sign < 0 else '+'}{cls.sideband_name}"

    @abc.abstractmethod
    def clearance(
        self, geometry: BearingGeometry, ball_angles: Array, shaft_angle: Array, spin_angle: Array
    ) -> Array:
        """Extra clearance (m) of each ball, shape (n_balls,).

        `ball_angles` are the ball positions phi_i (rad, Eq. 2), `shaft_angle` the inner-race
        rotation (rad) and `spin_angle` a ball's rotation about its own axis relative to the
        cage (rad).
        """

    def clearance_parts(self, geometry: BearingGeometry, cage_angle, shaft_angle, spin_angle):
        """What `clearance` needs that is not per ball (a pytree), for solvers that keep it
        in memory and expand it per ball with `expand_clearance`. By default: everything
        the angles determine (the ball angles are cage_angle + i 2 pi / n_balls)."""
        return cage_angle, shaft_angle, spin_angle

    def expand_clearance(self, geometry: BearingGeometry, parts, ball_angles: Array) -> Array:
        """`clearance` (n_balls, *batch) from `clearance_parts` and the ball angles."""
        _, shaft_angle, spin_angle = parts
        return self.clearance(geometry, ball_angles, shaft_angle, spin_angle)

    @abc.abstractmethod
    def race_radius(self, geometry: BearingGeometry) -> Array:
        """Radius (m) of the surface the defect sits on."""

    def angular_width(self, geometry: BearingGeometry) -> Array:
        """The defect's angular width phi_b on its own body (rad)."""
        return self.width / self.race_radius(geometry)


class NoDefect(AbstractDefect):
    """A healthy bearing. Its line is BPFO: the load carried by a changing set of balls
    makes even a healthy bearing's stiffness vary at the ball-pass frequency."""

    fault: ClassVar[str] = "none"
    family: ClassVar[str] = "BPFO"
    description: ClassVar[str] = "healthy"
    width: float = 0.0
    depth: float = 0.0

    @classmethod
    def fault_frequency(cls, geometry, rpm):
        return fault_frequencies(geometry, rpm).bpfo

    def clearance(self, geometry, ball_angles, shaft_angle, spin_angle):
        return jnp.zeros_like(ball_angles)

    def clearance_parts(self, geometry, cage_angle, shaft_angle, spin_angle):
        return ()

    def expand_clearance(self, geometry, parts, ball_angles):
        return jnp.zeros_like(ball_angles)

    def race_radius(self, geometry):
        return geometry.outer_race_radius


PROFILES = ("flat", "ball")


def ball_drop(
    offset: ArrayLike, width: ArrayLike, ball_radius: ArrayLike, edge: ArrayLike
) -> Array:
    """How far (m) a ball's centre sinks into a pit of `width` when `offset` (m) from its
    centre: the ball rests on the nearer edge, so it sinks r - sqrt(r^2 - s^2) with s the
    distance to that edge (zero outside the pit, `max_drop` at the centre). The kinks at the
    centre and the edges are rounded over `edge` (m).
    """
    r = ball_radius
    a = jnp.sqrt(jnp.asarray(offset) ** 2 + edge**2) - edge  # smooth |offset|
    s = jnp.minimum(smooth_max0(0.5 * width - a, edge), r)
    # s = r (a ball deep inside a pit wider than itself, which rests on the floor): the root
    # is 0 and, through the double where, so is its derivative (sqrt's at 0 is inf, and inf
    # times the clamped s's zero derivative would be NaN).
    q = r**2 - s**2
    root = jnp.where(q > 0.0, jnp.sqrt(jnp.where(q > 0.0, q, 1.0)), 0.0)
    return s**2 / (r + root)


class _RaceDefect(AbstractDefect):
    width: ArrayLike
    depth: ArrayLike
    angle: ArrayLike
    edge: ArrayLike
    profile: str = eqx.field(static=True)

    def __check_init__(self):
        check("defect width", self.width, POSITIVE, None, unit="m")
        check("defect depth", self.depth, NON_NEGATIVE, None, unit="m")
        check("defect edge", self.edge, POSITIVE, None, unit="m")
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")

    def _pit(self, geometry, offset):
        """Extra clearance (m) at surface offsets (m) from the centre, by profile: "flat" is
        the paper's d_r over the width (Eq. 9-10); "ball" caps d_r at the depth the ball can
        actually reach into a pit narrower than itself (the effective drop: docs/model.md)."""
        if self.profile == "flat":
            return self.depth * smooth_window(offset, 0.5 * self.width, self.edge)
        drop = ball_drop(offset, self.width, geometry.ball_radius, self.edge)
        # Smooth min(depth, drop), rounded over 1 % of the depth.
        length = 0.01 * self.depth + 1e-12
        return self.depth - smooth_max0(self.depth - drop, length)

    def _clearances(self, geometry, ball_angles, centre):
        return self._expand(geometry, self._parts(geometry, ball_angles[0], centre))

    def _expand(self, geometry, parts):
        z = geometry.n_balls
        lo_ball, hi_ball, pair = parts
        index = jnp.arange(z, dtype=pair.dtype).reshape((z,) + (1,) * jnp.ndim(lo_ball))
        return jnp.where(index == lo_ball, pair[0], 0.0) + jnp.where(index == hi_ball, pair[1], 0.0)

    def _parts(self, geometry, ball0, centre):
        """Extra clearance of every ball, from the two balls that bracket the centre.

        The defect is narrower than the ball spacing (`simulate` checks it), so every other
        ball sits more than half a spacing from its edges, where the sigmoid edges are zero
        to double precision: evaluating two balls instead of all of them is exact, and it
        keeps the hot loop's transcendental work independent of the number of balls.
        """
        z = geometry.n_balls
        spacing = 2.0 * jnp.pi / z
        radius = self.race_radius(geometry)
        # Offset of the defect centre ahead of ball 0, in [0, 2 pi), then the ball just
        # behind it (lo) and the one just ahead (lo + 1).
        ahead = floor_remainder(centre - ball0, 2.0 * jnp.pi, inverse=0.5 / jnp.pi)
        lo = jnp.floor(ahead / spacing)
        offsets = jnp.stack([ahead - lo * spacing, ahead - (lo + 1.0) * spacing])
        pair = self._pit(geometry, offsets * radius)
        lo_ball = floor_remainder(lo, z)  # lo is a small whole number: exact
        hi_ball = jnp.where(lo_ball == z - 1, 0.0, lo_ball + 1.0)
        return lo_ball, hi_ball, pair


class OuterRaceDefect(_RaceDefect):
    """A defect on the fixed outer race (Eq. 9).

    Attributes:
        width: width along the race (m).
        depth: extra clearance d_r (m).
        angle: angular position of the defect's centre (rad, y up, x horizontal): 3 pi / 2,
            6 o'clock in the load zone, by default (CWRU's outer-race faults sit there).
        edge: sigmoid edge length (m).
        profile: "flat" (the paper's rectangular extra clearance) or "ball" (d_r capped by
            the depth a ball can reach into the pit, see `ball_drop`).
    """

    fault: ClassVar[str] = "outer"
    family: ClassVar[str] = "BPFO"
    description: ClassVar[str] = "outer-race"

    def __init__(
        self, width, depth, angle=_OUTER_RACE_SIX_OCLOCK, edge=DEFAULT_EDGE, profile="flat"
    ):
        self.width, self.depth, self.angle, self.edge = width, depth, angle, edge
        self.profile = profile

    @classmethod
    def fault_frequency(cls, geometry, rpm):
        return fault_frequencies(geometry, rpm).bpfo

    def race_radius(self, geometry):
        return geometry.outer_race_radius

    def clearance(self, geometry, ball_angles, shaft_angle, spin_angle):
        return self._clearances(geometry, ball_angles, self.angle)

    def clearance_parts(self, geometry, cage_angle, shaft_angle, spin_angle):
        return self._parts(geometry, cage_angle, self.angle)

    def expand_clearance(self, geometry, parts, ball_angles):
        return self._expand(geometry, parts)


class InnerRaceDefect(_RaceDefect):
    """A defect on the inner race, turning with the shaft (Eq. 10).

    Attributes:
        width: width along the race (m).
        depth: extra clearance d_r (m).
        angle: position of the defect's centre at t = 0 (rad); it then moves as
            angle + shaft angle.
        edge: sigmoid edge length (m).
        profile: "flat" or "ball", as for `OuterRaceDefect`.
    """

    fault: ClassVar[str] = "inner"
    family: ClassVar[str] = "BPFI"
    description: ClassVar[str] = "inner-race"
    sideband_name: ClassVar[str | None] = "fr"

    def __init__(self, width, depth, angle=0.0, edge=DEFAULT_EDGE, profile="flat"):
        self.width, self.depth, self.angle, self.edge = width, depth, angle, edge
        self.profile = profile

    @classmethod
    def fault_frequency(cls, geometry, rpm):
        return fault_frequencies(geometry, rpm).bpfi

    @classmethod
    def sideband_frequency(cls, geometry, rpm):
        return fault_frequencies(geometry, rpm).fr

    def race_radius(self, geometry):
        return geometry.inner_race_radius

    def clearance(self, geometry, ball_angles, shaft_angle, spin_angle):
        return self._clearances(geometry, ball_angles, self.angle + shaft_angle)

    def clearance_parts(self, geometry, cage_angle, shaft_angle, spin_angle):
        return self._parts(geometry, cage_angle, self.angle + shaft_angle)

    def expand_clearance(self, geometry, parts, ball_angles):
        return self._expand(geometry, parts)


# Ball-defect wander (`BallWander`). Its slow phase advances once per `cycle_revolutions`
# cage revolutions, to within this fraction; the integer orders searched for it are bounded so
# that a few dozen candidates per spin order always contain one (checked for every preset).
WANDER_CYCLE_TOLERANCE = 0.25
WANDER_MAX_SPIN_ORDER = 16
WANDER_MAX_CAGE_ORDER = 32
# Width of the visibility's on/off transitions, in rms of the wander process: a defect fades in
# or out over about a tenth of the process's swing, a few spins at the default cycle.
WANDER_SOFTNESS = 0.1


def _wander_orders(geometry: BearingGeometry, cycle_revolutions: float) -> tuple[int, int, int]:
    """Integer orders (cage, shaft, spin) whose combination of the three angles advances at
    1 / `cycle_revolutions` of the cage rate (within `WANDER_CYCLE_TOLERANCE`): the fewest
    cage turns first (cage slip then barely moves it), then the smallest orders."""
    gamma = float(geometry.diameter_ratio)
    cage = 0.5 * (1.0 - gamma)  # cage and spin rates in shaft revolutions (Eqs. 3, 11)
    spin = 0.5 * float(geometry.pitch_diameter) / float(geometry.ball_diameter) * (1 - gamma**2)
    target = cage / cycle_revolutions
    best = None
    for a in sorted(range(-WANDER_MAX_CAGE_ORDER, WANDER_MAX_CAGE_ORDER + 1), key=abs):
        for c in range(WANDER_MAX_SPIN_ORDER + 1):
            b = round(target - a * cage - c * spin)
            rate = a * cage + b + c * spin
            if (a, b, c) != (0, 0, 0) and abs(rate / target - 1.0) <= WANDER_CYCLE_TOLERANCE:
                key = (abs(a), abs(b) + c)
                if best is None or key < best[0]:
                    best = (key, (a, b, c))
        if best is not None:
            return best[1]
    raise ValueError(
        f"no wander cycle of {cycle_revolutions} cage revolutions for this geometry: "
        "choose another cycle_revolutions"
    )


def _harmonics(slow: Array, n: int) -> tuple[Array, Array]:
    """cos(k slow) and sin(k slow), k = 1..n, shape (n, *slow.shape): one sin and cos, then
    the angle-addition recurrence (a few multiplications per harmonic in the hot loop)."""
    sin1, cos1 = sin_cos(slow)
    cos_k, sin_k = [cos1], [sin1]
    for _ in range(n - 1):
        c, s = cos_k[-1], sin_k[-1]
        cos_k.append(c * cos1 - s * sin1)
        sin_k.append(s * cos1 + c * sin1)
    return jnp.stack(cos_k), jnp.stack(sin_k)


def _series(coefficients: tuple, harmonics: tuple[Array, Array]) -> Array:
    """sum_k a_k cos(k slow) - b_k sin(k slow), k = 1..n, from `coefficients` ((a_k), (b_k))
    and `_harmonics(slow, n)`."""
    cos_k, sin_k = harmonics
    trailing = (1,) * (cos_k.ndim - 1)
    a, b = (np.asarray(c, dtype=cos_k.dtype).reshape((-1,) + trailing) for c in coefficients)
    return jnp.sum(a * cos_k - b * sin_k, axis=0)


def _random_series(rng: np.random.Generator, n: int) -> tuple:
    """Coefficients ((a_k), (b_k)) of sqrt(2 / n) sum_k cos(k slow + phase_k), k = 1..n, with
    seeded random phases: unit rms over the slow phase."""
    phases = rng.uniform(0.0, 2.0 * np.pi, n)
    scale = math.sqrt(2.0 / n)
    return tuple(tuple(float(v) * scale for v in f(phases)) for f in (np.cos, np.sin))


class BallWander(eqx.Module):
    """Seeded slow wander of a ball's spin axis: its defect meets the races only part of
    the time, and its spin phase drifts (docs/model.md, "Ball faults that come and go").

    The wander follows a slow phase psi = a cage + b shaft + c spin (integer orders, so it
    is a smooth function of the model's wrapped angles) that advances once per about
    `cycle_revolutions` cage revolutions. Two random Fourier series of psi of unit rms
    (harmonics 1..n, seeded phases) drive it: the defect's visibility, a logistic of the
    first series that is 1 (the defect meets the contact track) a fraction `duty` of the
    time and 0 otherwise, changing over 4-32 cage revolutions at the defaults; and a drift
    of the defect's spin phase, `phase_rms` (rad) times the second series. Both are smooth
    in the angles and leave the defect's width and depth differentiable. Build it with
    `BallWander.random(geometry, ...)`: the orders depend on the bearing's kinematic ratios.
    """

    orders: tuple[int, int, int] = eqx.field(static=True)  # (cage, shaft, spin)
    # Cosine and sine coefficients ((a_k), (b_k)), k = 1..n: static, so that they are
    # constants of the compiled solver loop and a defect's array fields stay its width,
    # depth and angle (one value, or one per configuration of a batch).
    visibility_series: tuple = eqx.field(static=True)
    drift_series: tuple = eqx.field(static=True)  # of the drift, per unit of phase_rms
    threshold: float = eqx.field(static=True)  # the visibility's level, in rms of its series
    phase_rms: float = eqx.field(static=True)  # rad

    @classmethod
    def random(
        cls,
        geometry: BearingGeometry | str,
        seed: int = 0,
        duty: float = 0.5,
        cycle_revolutions: float = 32.0,
        phase_rms: float = 0.0,
        n: int = 8,
    ) -> BallWander:
        """A wander of `geometry` (a `BearingGeometry` or preset name): visible a fraction
        `duty` (0 < duty <= 1) of the time, slowest cycle `cycle_revolutions` cage
        revolutions, spin-phase drift `phase_rms` rad, `n` harmonics."""
        if not 0.0 < duty <= 1.0:
            raise ValueError(f"wander duty must lie in (0, 1], got {duty!r}")
        if not cycle_revolutions > 0.0:
            raise ValueError(
                f"wander cycle_revolutions must be positive, got {cycle_revolutions!r}"
            )
        if n < 1:
            raise ValueError(f"wander harmonics n must be at least 1, got {n!r}")
        rng = np.random.default_rng(seed)
        # The series is near Gaussian (a sum of n cosines of random phase): the defect is
        # visible where it exceeds its (1 - duty) quantile; duty 1 keeps it always visible.
        threshold = -1e3 if duty == 1.0 else statistics.NormalDist().inv_cdf(1.0 - duty)
        return cls(
            orders=_wander_orders(bearing(geometry), cycle_revolutions),
            visibility_series=_random_series(rng, n),
            drift_series=_random_series(rng, n),
            threshold=float(threshold),
            phase_rms=float(phase_rms),
        )

    def slow_phase(self, cage_angle: Array, shaft_angle: Array, spin_angle: Array) -> Array:
        """psi (rad) at the model's three angles."""
        a, b, c = self.orders
        return a * cage_angle + b * shaft_angle + c * spin_angle

    def state(self, slow: Array) -> tuple[Array, Array]:
        """(visibility, drift) at slow phase `slow`: how much of the defect meets the races,
        in [0, 1], and its spin-phase drift (rad)."""
        harmonics = _harmonics(slow, len(self.visibility_series[0]))
        level = _series(self.visibility_series, harmonics) - self.threshold
        drift = self.phase_rms * _series(self.drift_series, harmonics)
        return logistic(level / WANDER_SOFTNESS), drift


class BallDefect(AbstractDefect):
    """A defect on one ball, striking the inner and the outer race once per spin (Eq. 11).

    Attributes:
        width: width along the ball surface (m).
        depth: extra clearance d_r (m).
        ball: index of the defective ball (static).
        angle: spin angle of the defect at t = 0 (rad).
        edge: sigmoid edge length (m).
        wander: None (the defect spins about a fixed axis and strikes at every spin, the
            paper's Eq. 11), or a `BallWander`: its impacts come and go.
    """

    fault: ClassVar[str] = "ball"
    family: ClassVar[str] = "2BSF"
    description: ClassVar[str] = "ball"
    sideband_name: ClassVar[str | None] = "FTF"
    width: ArrayLike
    depth: ArrayLike
    ball: int = eqx.field(static=True)
    angle: ArrayLike
    edge: ArrayLike
    wander: BallWander | None

    def __init__(self, width, depth, ball=0, angle=0.0, edge=DEFAULT_EDGE, wander=None):
        self.width, self.depth, self.ball, self.angle, self.edge = width, depth, ball, angle, edge
        self.wander = wander

    @classmethod
    def fault_frequency(cls, geometry, rpm):
        return 2.0 * fault_frequencies(geometry, rpm).bsf

    @classmethod
    def sideband_frequency(cls, geometry, rpm):
        return fault_frequencies(geometry, rpm).ftf

    def __check_init__(self):
        check("defect width", self.width, POSITIVE, None, unit="m")
        check("defect depth", self.depth, NON_NEGATIVE, None, unit="m")
        if self.ball < 0:
            raise ValueError(f"ball index must be non-negative, got {self.ball}")

    def race_radius(self, geometry):
        return geometry.ball_radius

    def clearance(self, geometry, ball_angles, shaft_angle, spin_angle):
        # Ball 0's position is the cage angle.
        parts = self.clearance_parts(geometry, ball_angles[0], shaft_angle, spin_angle)
        return self.expand_clearance(geometry, parts, ball_angles)

    def clearance_parts(self, geometry, cage_angle, shaft_angle, spin_angle):
        radius = geometry.ball_radius
        half = 0.5 * self.width
        # Eq. (11): the defect faces a race while its spin angle lies in (0, phi_b) or
        # (pi, pi + phi_b); both windows are centred at half the width.
        phase = spin_angle + self.angle - half / radius
        if self.wander is not None:
            slow = self.wander.slow_phase(cage_angle, shaft_angle, spin_angle)
            visibility, drift = self.wander.state(slow)
            phase = phase + drift
        hit = sum(
            smooth_window(wrap_angle(phase - c) * radius, half, self.edge) for c in (0.0, jnp.pi)
        )
        if self.wander is not None:
            hit = hit * visibility
        return self.depth * hit

    def expand_clearance(self, geometry, parts, ball_angles):
        onehot = jnp.zeros_like(ball_angles).at[self.ball % geometry.n_balls].set(1.0)
        return parts * onehot


DEFECT_TYPES: dict[str, type[AbstractDefect]] = {
    cls.fault: cls for cls in (NoDefect, OuterRaceDefect, InnerRaceDefect, BallDefect)
}
"""Every defect type by its `fault` name: "none", "outer", "inner", "ball"."""

FAULTS = tuple(DEFECT_TYPES)
"""The fault names, "none" first."""

DEFECT_FAULTS = FAULTS[1:]
"""The names of the three defect families (no "none")."""


def defect_type(fault: str | AbstractDefect | type[AbstractDefect] | None) -> type[AbstractDefect]:
    """The defect type of a fault name ("none", "outer", "inner", "ball"; any case), of a
    defect, or of a defect type; None is a healthy bearing. Raises ValueError for anything
    else, listing the names."""
    if fault is None:
        return NoDefect
    if isinstance(fault, type) and issubclass(fault, AbstractDefect):
        return fault
    if isinstance(fault, AbstractDefect):
        return type(fault)
    if isinstance(fault, str) and fault.lower() in DEFECT_TYPES:
        return DEFECT_TYPES[fault.lower()]
    raise ValueError(f"unknown fault {fault!r}: choose one of {', '.join(FAULTS)}")
