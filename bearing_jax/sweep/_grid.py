"""What a sweep runs: the fault, the configurations and the scalar settings, checked."""

from __future__ import annotations

import math

import numpy as np
from jax.typing import ArrayLike

from ..defects import DEFECT_FAULTS, DEFECT_TYPES, AbstractDefect, defect_type
from ..geometry import BearingGeometry


def fault_class(fault) -> tuple[str, type[AbstractDefect]]:
    """The fault name and defect type of a sweep's `fault` (a defect family, not "none")."""
    try:
        name = None if fault is None else defect_type(fault).fault
    except ValueError:
        name = None
    if name not in DEFECT_FAULTS:
        raise ValueError(
            f"fault must be one of {', '.join(DEFECT_FAULTS)} (or its defect class), got {fault!r}"
        )
    return name, DEFECT_TYPES[name]


def _axis(name: str, values, *, allow_zero: bool = False) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {values!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of numbers, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty: give at least one value")
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        rel = "zero or positive" if allow_zero else "positive"
        raise ValueError(f"{name} must be finite and {rel}, got {float(arr[i]):g} (entry {i})")
    return arr


def configurations(
    widths: ArrayLike, depths: ArrayLike, rpms: ArrayLike, *, grid: bool = True
) -> tuple[np.ndarray, tuple[int, ...]]:
    """The (n_configs, 3) array of (width m, depth m, speed rpm) rows, and the sweep's shape.

    With `grid` the rows are the outer product in C order over (width, depth, speed) and the
    shape is (n_widths, n_depths, n_rpms); without, the three sequences are the columns of an
    explicit list (equal lengths) and the shape is (n_configs,): for rows `[(w, d, rpm), ...]`
    pass `*numpy.transpose(rows), grid=False`. Widths and speeds must be positive, depths zero
    (no extra clearance: a healthy reference) or positive; a ValueError says which is not.
    """
    w = _axis("widths", widths)
    d = _axis("depths", depths, allow_zero=True)
    r = _axis("rpms", rpms)
    if grid:
        ww, dd, rr = np.meshgrid(w, d, r, indexing="ij")
        rows = np.stack([ww.ravel(), dd.ravel(), rr.ravel()], axis=1)
        return rows, (w.size, d.size, r.size)
    if not (w.size == d.size == r.size):
        raise ValueError(
            "grid=False takes equal-length widths, depths and rpms (the columns of a list), "
            f"got {w.size}, {d.size} and {r.size}"
        )
    return np.stack([w, d, r], axis=1), (w.size,)


def positive(name: str, value) -> float:
    """`value` as a float, finite and positive (else ValueError naming it)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def check_fits(cls: type[AbstractDefect], widest: float, geometry: BearingGeometry) -> None:
    """ValueError where a defect `widest` (m) wide would hold two balls at once."""
    race_radius = float(cls(widest, 0.0).race_radius(geometry))
    if widest / race_radius >= geometry.ball_spacing:
        raise ValueError(
            f"defect width {widest * 1e3:.3g} mm is wider than the ball spacing on its race "
            f"({geometry.ball_spacing * race_radius * 1e3:.3g} mm for the {geometry.name}): "
            "two balls would sit in it at once"
        )
