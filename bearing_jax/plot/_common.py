"""What the figures share: argument checks, an Agg figure, the waveform panel, line labels."""

from __future__ import annotations

import math
import os

import numpy as np

_LABEL_BOX = dict(facecolor="white", edgecolor="none")


def checked_signal(signal, min_samples: int) -> np.ndarray:
    """`signal` as a 1-D float array of at least `min_samples` samples (else ValueError)."""
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or x.size < min_samples:
        raise ValueError(
            f"signal must be 1-D with at least {min_samples} samples, got shape {x.shape}"
        )
    return x


def checked_positive(name: str, value) -> float:
    """`value` as a float, finite and positive (else ValueError naming it)."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def agg_figure(figsize: tuple[float, float]):
    """A constrained-layout `Figure` on its own Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: str | os.PathLike | None, dpi: int):
    """Save `fig` to `path` if given; return it."""
    if path is not None:
        fig.savefig(os.fspath(path), dpi=dpi)
    return fig


def plot_waveform(
    ax,
    x: np.ndarray,
    fs: float,
    rpm: float,
    revolutions: float,
    *,
    min_samples: int,
    time_scale: float = 1.0,
    linewidth: float = 0.6,
) -> float:
    """Plot the first `revolutions` shaft revolutions of `x` (at least `min_samples`), a dotted
    line at each revolution, time in seconds times `time_scale`; return the revolutions shown."""
    period = 60.0 / rpm
    n_show = int(min(x.size, max(min_samples, round(revolutions * period * fs))))
    t = np.arange(n_show) / fs * time_scale
    ax.plot(t, x[:n_show], color="k", linewidth=linewidth)
    for k in range(1, int(n_show / fs / period) + 1):
        ax.axvline(k * period * time_scale, color="0.6", linewidth=0.6, linestyle=":")
    ax.set_xlim(0.0, t[-1])
    ax.grid(alpha=0.3)
    return n_show / fs / period


def label_line(ax, text: str, xy, color, *, dy: float, fontsize: float, alpha: float, pad: float):
    """A line's name just above the point `xy`, on a white box."""
    ax.annotate(
        text,
        xy,
        xytext=(0, dy),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize=fontsize,
        color=color,
        bbox=dict(_LABEL_BOX, alpha=alpha, pad=pad),
    )
