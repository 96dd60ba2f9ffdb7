"""The diagnosis figure, after the seed paper's Figs. 5, 7, 9 and 11.

Three panels: the time waveform over a few shaft revolutions; the fast kurtogram (level by
frequency) of the view the diagnosis reports, the demodulation band outlined and the levels too
narrow to carry the fault harmonics shaded; and the squared envelope spectrum of that band, with
the diagnosed family's harmonics, sidebands and the shaft lines marked where
`bearing_jax.diagnose.diagnose` found them.
"""

from __future__ import annotations

import math
import os

import numpy as np
from jax.typing import ArrayLike

from ..defects import DEFECT_FAULTS, AbstractDefect, defect_type
from ..diagnose import SHAFT_LINES, Diagnosis, Line, kurtogram_levels, view_signal
from ..signal import fast_kurtogram, squared_envelope_spectrum
from ._common import agg_figure, checked_positive, checked_signal, label_line, plot_waveform, save

_STYLE = {
    "harmonic": dict(color="tab:red"),
    "sideband": dict(color="tab:blue"),
    "shaft": dict(color="tab:green"),
}
_MIN_SAMPLES = 64
_EXTRA_LEVELS = 2  # kurtogram levels shown beyond the deepest the diagnosis uses


def _shown_family(diagnosis: Diagnosis) -> type[AbstractDefect]:
    """The diagnosed family, or for "none" and "uncertain" the family with the most
    evidence."""
    if diagnosis.fault in DEFECT_FAULTS:
        return defect_type(diagnosis.fault)
    return defect_type(max(diagnosis.evidence_db, key=diagnosis.evidence_db.get))


def _marked_lines(diagnosis: Diagnosis, cls: type[AbstractDefect]) -> list[tuple[Line, str]]:
    """The lines to mark, each with its kind: `cls`'s harmonics and sidebands, the shaft lines,
    and the modulating rate where it is not the shaft's (FTF of a ball fault)."""
    n = len(diagnosis.lines)
    kinds = {cls.harmonic_label(k): "harmonic" for k in range(1, n + 1)}
    if cls.sideband_name is not None:
        kinds |= {cls.sideband_label(k, s): "sideband" for k in range(1, n + 1) for s in (-1, 1)}
        kinds[cls.sideband_name] = "shaft"
    kinds |= {name: "shaft" for name in SHAFT_LINES}
    return [(line, kinds[line.name]) for line in diagnosis.lines if line.name in kinds]


def plot_diagnosis(
    signal: ArrayLike,
    fs: float,
    diagnosis: Diagnosis,
    path: str | os.PathLike | None = None,
    *,
    title: str | None = None,
    units: str = "",
    revolutions: float = 5.0,
    n_levels: int | None = None,
    dpi: int = 120,
):
    """Waveform, kurtogram and envelope spectrum of a diagnosed signal.

    Args:
        signal: the 1-D signal that was diagnosed, sampled at `fs`.
        fs: sample rate (Hz).
        diagnosis: `diagnose(signal, fs, ...)`'s result.
        path: if given, the figure is saved there (PNG, or any format matplotlib writes).
        title: overall title; default names the fault, confidence, speed and band.
        units: units of `signal` for the waveform axis ("g", "m/s²"); "" for none.
        revolutions: shaft revolutions shown in the waveform (the whole signal if shorter).
        n_levels: kurtogram levels shown; default two deeper than the diagnosis uses (as far
            as the signal's length allows).
        dpi: resolution of the saved file.

    Returns:
        The `matplotlib.figure.Figure` (Agg canvas; no pyplot state is created).
    """
    x = checked_signal(signal, _MIN_SAMPLES)
    fs = checked_positive("fs", fs)
    if not isinstance(diagnosis, Diagnosis):
        raise ValueError(f"diagnosis must be a Diagnosis, got {type(diagnosis).__name__}")

    fig = agg_figure((11.0, 8.0))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.0), height_ratios=(1.0, 1.15))
    ax_t, ax_k, ax_e = (fig.add_subplot(grid[cell]) for cell in ((0, 0), (0, 1), (1, slice(None))))
    y = view_signal(x, diagnosis.method)
    _waveform_panel(ax_t, x, fs, diagnosis.rpm, revolutions, units)
    _kurtogram_panel(fig, ax_k, y, fs, diagnosis, n_levels)
    _spectrum_panel(ax_e, y, fs, diagnosis)
    if title is None:
        title = (
            f"Diagnosis: {diagnosis.finding} (confidence {diagnosis.confidence:.2f}); "
            f"{diagnosis.bearing} bearing, {diagnosis.rpm:.1f} rpm "
            f"(given {diagnosis.rpm_given:g}), fs {fs:g} Hz"
        )
    fig.suptitle(title)
    return save(fig, path, dpi)


def _waveform_panel(ax, x, fs, rpm, revolutions, units) -> None:
    """The waveform (mean removed) over a few shaft revolutions."""
    centred = x - np.mean(x)
    shown = plot_waveform(
        ax, centred, fs, rpm, revolutions, min_samples=_MIN_SAMPLES, time_scale=1e3, linewidth=0.5
    )
    rms = float(np.sqrt(np.mean(centred**2)))
    ax.set_title(
        f"Waveform: {shown:.3g} revolutions (dotted), rms {rms:.3g}{' ' + units}", fontsize=10
    )
    ax.set_xlabel("Time (ms)")
    ax.set_ylabel("Signal" + (f" ({units})" if units else ""))


def _kurtogram_panel(fig, ax, y, fs, diagnosis: Diagnosis, n_levels) -> None:
    """The kurtogram of the view reported, the levels too narrow for the fault harmonics
    hatched and the demodulation band outlined."""
    from matplotlib.patches import Rectangle

    bw_min = diagnosis.min_band_hz
    deepest = max(1, int(math.floor(math.log2(y.size / 16))) - 1)
    if n_levels is None:
        n_levels = min(kurtogram_levels(y.size, fs, bw_min) + _EXTRA_LEVELS, deepest)
    kurt = fast_kurtogram(y, fs, int(max(1, min(n_levels, deepest))))
    kmap = np.asarray(kurt.kurtosis)
    edges = np.linspace(0.0, fs / 2.0, kmap.shape[1] + 1) / 1e3
    rows = np.arange(kmap.shape[0] + 1) - 0.5
    mesh = ax.pcolormesh(edges, rows, kmap, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label="spectral kurtosis", pad=0.01)
    widths = fs / 2.0 / np.asarray(kurt.n_bands)
    for row in np.flatnonzero(widths < bw_min):
        ax.add_patch(
            Rectangle(
                (0.0, row - 0.5),
                fs / 2e3,
                1.0,
                facecolor="white",
                alpha=0.45,
                edgecolor="none",
                hatch="//",
            )
        )
    lo, hi = diagnosis.band_hz
    band_row = int(np.argmin(np.abs(widths - (hi - lo))))
    ax.add_patch(
        Rectangle(
            (lo / 1e3, band_row - 0.5),
            (hi - lo) / 1e3,
            1.0,
            facecolor="none",
            edgecolor="red",
            linewidth=2.0,
        )
    )
    ax.set_yticks(np.arange(kmap.shape[0]))
    ax.set_yticklabels([f"{lv:.1f}" for lv in np.asarray(kurt.levels)], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(f"Frequency (kHz); hatched: bands narrower than {bw_min:.0f} Hz")
    ax.set_ylabel("Level")
    ax.set_title(
        f"Fast kurtogram of the {diagnosis.view}; band {lo / 1e3:.3g}–{hi / 1e3:.3g} kHz (red)",
        fontsize=10,
    )


def _spectrum_panel(ax, y, fs, diagnosis: Diagnosis) -> None:
    """The squared envelope spectrum of the band, the lines marked where they were found."""
    cls = _shown_family(diagnosis)
    lines = _marked_lines(diagnosis, cls)
    lo, hi = diagnosis.band_hz
    freqs, ses = squared_envelope_spectrum(y, fs, (lo, hi), window="hann")
    freqs, ses = np.asarray(freqs), np.asarray(ses)
    top_hz = max((line.hz for line, _ in lines), default=10.0 * diagnosis.rpm / 60.0)
    f_max = 1.12 * top_hz
    keep = (freqs > 0) & (freqs <= f_max)
    ax.plot(freqs[keep], ses[keep], color="k", linewidth=0.7)
    visible = ses[keep][3:]
    peak = float(np.max(visible)) if visible.size else 1.0
    ax.set_xlim(0.0, f_max)
    ax.set_ylim(0.0, 1.22 * peak if peak > 0 else 1.0)
    df = freqs[1] - freqs[0]
    lift = 0.025 * peak
    for line, kind in lines:
        color = _STYLE[kind]["color"]
        k = int(np.clip(round(line.hz / df), 0, ses.size - 1))
        amp = min(float(np.max(ses[max(k - 2, 0) : k + 3])), 1.05 * peak)
        ax.plot(line.hz, amp + lift, marker="v", color=color, markersize=5, linestyle="none")
        if kind != "sideband":
            text = f"{line.name}\n{line.hz:.1f} Hz"
            label_line(
                ax, text, (line.hz, amp + lift), color, dy=5, fontsize=7.5, alpha=0.75, pad=0.4
            )
    evidence = ", ".join(f"{f} {e:.1f}" for f, e in diagnosis.evidence_db.items())
    ax.set_title(
        f"Squared envelope spectrum, band {lo:.0f}–{hi:.0f} Hz ({df:.3g} Hz bins); "
        f"evidence (dB): {evidence}; threshold {diagnosis.threshold_db:g}",
        fontsize=10,
    )
    ax.set_xlabel("Frequency (Hz)")
    ax.set_ylabel("Squared envelope amplitude")
    ax.grid(alpha=0.3)
    ax.legend(handles=_legend(cls), loc="upper right", fontsize=8, framealpha=0.9)


def _legend(cls: type[AbstractDefect]) -> list:
    from matplotlib.lines import Line2D

    shaft = list(SHAFT_LINES)
    entries = [("harmonic", f"{cls.family} and harmonics")]
    if cls.sideband_name is not None:
        entries.append(("sideband", f"± {cls.sideband_name} sidebands"))
        if cls.sideband_name not in shaft:
            shaft.append(cls.sideband_name)
    entries.append(("shaft", ", ".join(shaft)))
    return [
        Line2D([], [], marker="v", linestyle="none", label=text, **_STYLE[kind])
        for kind, text in entries
    ]
