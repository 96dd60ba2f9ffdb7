"""Severity maps of a sweep: one heatmap of a feature over width x depth for each speed.

Built from a grid `SweepResult` (`bearing_jax.sweep`); every panel shares one colour scale, so
speeds compare at a glance. Widths are shown in mm and depths in um, as in reports.
"""

from __future__ import annotations

import os

import numpy as np

from ..defects import defect_type
from ._common import agg_figure, save

_ANNOTATE_MAX_CELLS = 80  # cells per panel up to which each value is written by default
_LOG_SPAN = 10.0

_LABELS = {
    "line_amplitude": ("{line} line amplitude", "m/s²"),
    "line_prominence_db": ("{line} line prominence", "dB"),
    "rms": ("RMS", "m/s²"),
    "kurtosis": ("kurtosis", "-"),
    "crest_factor": ("crest factor", "-"),
}


def plot_sweep(
    result,
    path: str | os.PathLike | None = None,
    *,
    quantity: str = "line_amplitude",
    order: int = 1,
    values=None,
    hatched=None,
    log: bool | None = None,
    annotate: bool | None = None,
    title: str | None = None,
    dpi: int = 120,
):
    """Heatmaps of one feature over defect width x depth, one panel per speed.

    Args:
        result: a grid `SweepResult` (shape (n_widths, n_depths, n_rpms)).
        path: if given, the figure is saved there as PNG.
        quantity: "line_amplitude" (default), "line_prominence_db", "rms", "kurtosis" or
            "crest_factor".
        order: for the line features, the harmonic shown (1 is the fault frequency itself).
        values: per-configuration values to show instead of the result's own `quantity`
            (shape (n_configs,) or (n_configs, n_harmonics)), e.g. the features of the
            signals with sensor noise added; `quantity` then only names them.
        hatched: per-configuration booleans; those cells are hatched, e.g. depths deeper than
            a ball can sink into the width (`bearing_jax.max_drop`).
        log: logarithmic colour scale; default on for amplitudes spanning over 10x.
        annotate: write each cell's value; default when the grid has at most 80 cells a panel.
        title: overall title; default names the fault, quantity and sampling.
        dpi: resolution of the saved PNG.

    Returns:
        The `matplotlib.figure.Figure` (Agg canvas; no pyplot state is created).
    """
    if not result.grid or len(result.shape) != 3:
        raise ValueError("plot_sweep needs a grid sweep (width x depth x speed), not a list")
    if quantity not in _LABELS:
        raise ValueError(f"quantity must be one of {', '.join(_LABELS)}, got {quantity!r}")
    values = np.asarray(getattr(result, quantity) if values is None else values, dtype=float)
    if values.ndim == 2:
        if not 1 <= order <= values.shape[1]:
            raise ValueError(f"order must be 1..{values.shape[1]}, got {order}")
        values = values[:, order - 1]
    grid = result.gridded(values)  # [width][depth][rpm]
    hatch = None if hatched is None else result.gridded(np.asarray(hatched, dtype=bool))
    n_w, n_d, n_r = result.shape
    norm = _colour_scale(grid, quantity, log)
    if annotate is None:
        annotate = n_w * n_d <= _ANNOTATE_MAX_CELLS

    fig = agg_figure((0.6 + 3.6 * n_r, 3.6))
    axes = np.atleast_1d(fig.subplots(1, n_r, sharey=True, squeeze=False)[0])
    widths, depths, rpms = result.axes
    for j, ax in enumerate(axes):
        image = _panel(ax, grid[:, :, j], widths, depths, norm, annotate)
        if hatch is not None:
            _hatch(ax, hatch[:, :, j])
        ax.set_title(f"{rpms[j]:g} rpm", fontsize=10)
    axes[0].set_ylabel("Defect width (mm)")
    cls = defect_type(result.fault)
    name, unit = _LABELS[quantity]
    name = name.format(line=cls.harmonic_label(order))
    fig.colorbar(image, ax=list(axes), label=f"{name} ({unit})", shrink=0.9)
    if title is None:
        title = (
            f"{cls.description} fault: {name}, {result.bearing} bearing, "
            f"{result.duration:g} s at {result.fs:g} Hz"
        )
    fig.suptitle(title, fontsize=11)
    return save(fig, path, dpi)


def _colour_scale(grid: np.ndarray, quantity: str, log: bool | None):
    """One colour scale over every panel: logarithmic (by default) for amplitudes spanning
    over `_LOG_SPAN` times."""
    from matplotlib.colors import LogNorm, Normalize

    finite = grid[np.isfinite(grid)]
    lo = float(finite.min()) if finite.size else 0.0
    hi = float(finite.max()) if finite.size else 1.0
    if log is None:
        log = quantity != "line_prominence_db" and lo > 0 and hi > _LOG_SPAN * lo
    return LogNorm(lo, hi) if log and lo > 0 else Normalize(lo, hi if hi > lo else lo + 1.0)


def _panel(ax, panel: np.ndarray, widths, depths, norm, annotate: bool):
    """One speed's heatmap over width x depth, each cell's value written on it if asked."""
    image = ax.imshow(panel, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    ax.set_xticks(range(len(depths)), [f"{d * 1e6:.3g}" for d in depths])
    ax.set_yticks(range(len(widths)), [f"{w * 1e3:.3g}" for w in widths])
    ax.set_xlabel("Defect depth d_r (µm)")
    if annotate:
        # Dark text on the bright half of the scale, light on the dark half.
        mid = norm.inverse(0.5)
        for (i, k), v in np.ndenumerate(panel):
            ax.text(
                k,
                i,
                "–" if not np.isfinite(v) else f"{v:.3g}",
                ha="center",
                va="center",
                fontsize=7,
                color="black" if np.isfinite(v) and v > mid else "white",
            )
    return image


def _hatch(ax, cells: np.ndarray) -> None:
    from matplotlib.patches import Rectangle

    for i, k in zip(*np.nonzero(cells), strict=True):
        ax.add_patch(Rectangle((k - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", ec="0.85", lw=0))
