"""Bounded parameterisation of the fitted defect: width, extra clearance d_r, and speed.

`Bounds.for_bearing` is the search box `identify` uses by default: widths from 0.05 mm up to
just below the ball spacing on the faulty race (the widest defect `simulate` takes) and depths
up to the drop a ball can reach into a pit that wide (`defects.max_drop`).

The optimiser works on unconstrained numbers u; each parameter is
`lo * (hi / lo) ** sigmoid(u)`: always inside its bounds, log-uniform in u's scale (widths
and depths span decades), and smooth, so gradients pass. The speed, when fitted, is
`nominal * (1 + tolerance * tanh(u))`. The impacts' timing jitter (the slip of a real
bearing, `features.jittered`), when fitted, follows them, log-uniform in its box too.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from ..defects import defect_type, max_drop
from ..geometry import BearingGeometry, bearing

# The default box's lower corner: 0.05 mm (below what a 48 kHz recording resolves) and
# 0.2 um of extra clearance (about a tenth of the 6205's static contact deflection).
MIN_WIDTH = 0.05e-3
MIN_DEPTH = 0.2e-6
# Its widest defect: this fraction of the arc between neighbouring balls on the faulty race
# (`simulate` refuses a defect as wide as the spacing: two balls would sit in it at once).
MAX_WIDTH_FRACTION = 0.95
# The impacts' timing jitter box (s) where it is fitted (`Bounds.for_bearing(jitter=True)`):
# 0.1 us, a line at 10 kHz then keeps all but 4e-5 of its power (a model's own recording), up to
# 0.5 ms, a quarter of a 6205's outer-race fault period at 1750 rpm (2 % of cage slip
# accumulates such drifts over a 0.2 s window; docs/identification.md, "The model fitted"),
# started at JITTER_START.
JITTER_BOUNDS = (1e-7, 5e-4)
JITTER_START = 2e-5


class Bounds(eqx.Module):
    """Search box of the fit, SI units.

    Attributes:
        width: (lo, hi) width along the race (m).
        depth: (lo, hi) extra clearance d_r (m).
        rpm_tolerance: relative speed range searched around the nominal speed; 0 fixes it.
        jitter: (lo, hi) rms timing jitter of the impacts (s, `features.jittered`), fitted
            after the speed; None: no jitter (perfectly periodic impacts).
    """

    width: tuple[float, float] = (0.05e-3, 1.2e-3)
    depth: tuple[float, float] = (0.2e-6, 30e-6)
    rpm_tolerance: float = eqx.field(static=True, default=0.0)
    jitter: tuple[float, float] | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        boxes = [("width", self.width), ("depth", self.depth)]
        for name, (lo, hi) in boxes + ([("jitter", self.jitter)] if self.jitter else []):
            if not 0 < lo < hi:
                raise ValueError(f"{name} bounds must satisfy 0 < lo < hi, got {(lo, hi)}")
        if not 0 <= self.rpm_tolerance < 0.2:
            raise ValueError(f"rpm_tolerance must be in [0, 0.2), got {self.rpm_tolerance}")

    @classmethod
    def for_bearing(
        cls,
        geometry: BearingGeometry | str,
        fault: str,
        *,
        rpm_tolerance: float = 0.0,
        jitter: bool = False,
    ) -> Bounds:
        """The default search box for a `fault` ("outer" or "inner") of bearing `geometry`:
        width from `MIN_WIDTH` to `MAX_WIDTH_FRACTION` of the ball spacing on that race
        (15.6 mm on the 6205's outer race, 10.3 mm on its inner race), depth from
        `MIN_DEPTH` to `max_drop` of that width (the ball radius, once the pit is wider than
        the ball); with `jitter`, the impacts' timing jitter fitted in `JITTER_BOUNDS`."""
        g = bearing(geometry)
        radius = float(defect_type(fault)(1e-3, 0.0).race_radius(g))
        widest = MAX_WIDTH_FRACTION * g.ball_spacing * radius
        deepest = float(max_drop(widest, g.ball_diameter))
        box = JITTER_BOUNDS if jitter else None
        return cls((MIN_WIDTH, widest), (MIN_DEPTH, deepest), rpm_tolerance, box)

    @property
    def n_params(self) -> int:
        return 2 + (self.rpm_tolerance > 0) + (self.jitter is not None)


class DefectEstimate(eqx.Module):
    """Physical values of the fitted parameters: width (m), depth d_r (m), speed (rpm), and
    the impacts' timing jitter (s; 0 where it is not fitted)."""

    width: Array
    depth: Array
    rpm: Array
    jitter: Array = 0.0


def _to_box(u, lo, hi):
    return lo * (hi / lo) ** jax.nn.sigmoid(u)


def _from_box(p, lo, hi):
    s = jnp.log(p / lo) / jnp.log(hi / lo)
    s = jnp.clip(s, 1e-6, 1 - 1e-6)
    return jnp.log(s) - jnp.log1p(-s)


def to_physical(u: Array, bounds: Bounds, nominal_rpm: float) -> DefectEstimate:
    """Unconstrained vector u (its first `bounds.n_params` entries: width, depth and, when
    fitted, speed; a transfer path's follow) to physical parameters."""
    rpm = (
        nominal_rpm * (1.0 + bounds.rpm_tolerance * jnp.tanh(u[2]))
        if bounds.rpm_tolerance > 0
        else (jnp.asarray(nominal_rpm, u.dtype))
    )
    jitter = 0.0 if bounds.jitter is None else _to_box(u[bounds.n_params - 1], *bounds.jitter)
    width, depth = _to_box(u[0], *bounds.width), _to_box(u[1], *bounds.depth)
    return DefectEstimate(width=width, depth=depth, rpm=rpm, jitter=jitter)


def to_unconstrained(
    width: float, depth: float, bounds: Bounds, rpm: float | None = None, nominal_rpm=None
) -> Array:
    """Physical start (m, m[, rpm]) to the optimiser's unconstrained vector (the jitter, where
    fitted, at `JITTER_START`)."""
    u = [_from_box(jnp.asarray(width), *bounds.width), _from_box(jnp.asarray(depth), *bounds.depth)]
    if bounds.rpm_tolerance > 0:
        rel = 0.0 if rpm is None else (rpm / nominal_rpm - 1.0) / bounds.rpm_tolerance
        u.append(jnp.arctanh(jnp.clip(jnp.asarray(rel), -0.999, 0.999)))
    if bounds.jitter is not None:
        u.append(_from_box(jnp.asarray(JITTER_START), *bounds.jitter))
    return jnp.stack(u)
