"""The simulation figure, after the seed paper's Figs. 4 and 8: waveform over envelope spectrum.

Top: the time waveform over a few shaft revolutions (m/s^2). Bottom: the envelope spectrum
(`bearing_jax.signal.envelope_spectrum`, m/s^2) from 0 to a little over `n_harmonics` times the
fault frequency, with the fault frequency and its harmonics marked (BPFO for an outer-race fault
and for a healthy bearing, BPFI with its +-fr sidebands and fr, 2 fr for an inner-race fault,
2 BSF for a ball fault).
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import numpy as np
from jax.typing import ArrayLike

from ..defects import FAULTS, AbstractDefect, BallDefect, InnerRaceDefect, NoDefect, OuterRaceDefect
from ..geometry import BearingGeometry, FaultFrequencies, fault_frequencies
from ..geometry import bearing as _geometry
from ..signal import envelope_spectrum

_TITLES = {
    "none": "Healthy bearing",
    "outer": "Outer-race fault",
    "inner": "Inner-race fault",
    "ball": "Ball fault",
}
_DEFECT_NAMES = {
    NoDefect: "none",
    OuterRaceDefect: "outer",
    InnerRaceDefect: "inner",
    BallDefect: "ball",
}


class MarkedLine(NamedTuple):
    """One expected line of the envelope spectrum.

    Attributes:
        label: e.g. "BPFO", "2×BPFO", "BPFI−fr", "fr".
        freq_hz: its frequency (Hz).
        kind: "harmonic" (the fault frequency and its multiples), "sideband" or "shaft" (a
            rotation rate: fr, or the cage rate FTF).
    """

    label: str
    freq_hz: float
    kind: str


def fault_name(fault: str | AbstractDefect | None) -> str:
    """ "none", "outer", "inner" or "ball", from that name or from a defect object."""
    if fault is None:
        return "none"
    if isinstance(fault, AbstractDefect):
        for cls, name in _DEFECT_NAMES.items():
            if isinstance(fault, cls):
                return name
        raise ValueError(f"fault: no figure for defects of type {type(fault).__name__}")
    name = str(fault).lower()
    if name not in FAULTS:
        raise ValueError(f"unknown fault {fault!r}: choose one of {', '.join(FAULTS)}")
    return name


def _as_dict(frequencies: FaultFrequencies | dict) -> dict[str, float]:
    if isinstance(frequencies, FaultFrequencies):
        return frequencies.as_dict()
    return {k: float(frequencies[k]) for k in ("fr", "ftf", "bpfo", "bpfi", "bsf")}


def fault_frequency(
    fault: str | AbstractDefect | None, frequencies: FaultFrequencies | dict
) -> tuple[str, float]:
    """The characteristic line of a fault: ("BPFO", Hz), ("BPFI", Hz) or ("2BSF", Hz).

    A healthy bearing ("none") gets BPFO: its varying compliance vibrates at the ball-pass
    frequency (physics.md). `frequencies` is `fault_frequencies(...)` or its `as_dict()`.
    """
    f = _as_dict(frequencies)
    name = fault_name(fault)
    if name == "inner":
        return "BPFI", f["bpfi"]
    if name == "ball":
        return "2BSF", 2.0 * f["bsf"]
    return "BPFO", f["bpfo"]


def fault_lines(
    fault: str | AbstractDefect | None,
    frequencies: FaultFrequencies | dict,
    n_harmonics: int = 5,
) -> list[MarkedLine]:
    """The lines to mark for a fault: `n_harmonics` multiples of its characteristic frequency;
    for an inner-race fault also the +-fr sidebands of each and the shaft lines fr, 2 fr (the
    defect turns with the shaft); for a ball fault the +-FTF sidebands and FTF (the ball goes
    round with the cage)."""
    f = _as_dict(frequencies)
    label, f0 = fault_frequency(fault, f)
    lines = []
    for k in range(1, n_harmonics + 1):
        if label == "2BSF":
            text = "2BSF" if k == 1 else f"{2 * k}BSF"
        else:
            text = label if k == 1 else f"{k}×{label}"
        lines.append(MarkedLine(text, k * f0, "harmonic"))
    if fault_name(fault) == "inner":
        fr = f["fr"]
        for k in range(1, n_harmonics + 1):
            base = label if k == 1 else f"{k}×{label}"
            lines.append(MarkedLine(f"{base}−fr", k * f0 - fr, "sideband"))
            lines.append(MarkedLine(f"{base}+fr", k * f0 + fr, "sideband"))
        lines.append(MarkedLine("fr", fr, "shaft"))
        lines.append(MarkedLine("2fr", 2.0 * fr, "shaft"))
    elif fault_name(fault) == "ball":
        ftf = f["ftf"]
        for k in range(1, n_harmonics + 1):
            base = f"{2 * k}BSF"
            lines.append(MarkedLine(f"{base}−FTF", k * f0 - ftf, "sideband"))
            lines.append(MarkedLine(f"{base}+FTF", k * f0 + ftf, "sideband"))
        lines.append(MarkedLine("FTF", ftf, "shaft"))
    return lines


_STYLE = {
    "harmonic": dict(color="tab:red", linestyle="--", linewidth=0.9, alpha=0.8),
    "sideband": dict(color="tab:blue", linestyle=":", linewidth=0.9, alpha=0.8),
    "shaft": dict(color="tab:green", linestyle="-.", linewidth=0.9, alpha=0.8),
}


def plot_simulation(
    signal: ArrayLike,
    fs: float,
    rpm: float,
    bearing: str | BearingGeometry,
    fault: str | AbstractDefect | None,
    path: str | os.PathLike | None = None,
    *,
    band: tuple[float, float] | None = None,
    revolutions: float = 3.0,
    n_harmonics: int = 5,
    title: str | None = None,
    dpi: int = 120,
):
    """Waveform and envelope spectrum of a vibration signal, with the fault lines marked.

    Args:
        signal: 1-D acceleration (m/s^2), sampled at `fs`.
        fs: sample rate (Hz).
        rpm: shaft speed (rev/min), for the fault frequencies.
        bearing: geometry preset ("6205", "paper", "6203") or a `BearingGeometry`.
        fault: "none", "outer", "inner", "ball", or a defect object.
        path: if given, the figure is saved there as PNG.
        band: optional (f_lo, f_hi) band-pass (Hz) before the envelope, e.g. around the
            resonance; default None, the envelope of the whole band.
        revolutions: shaft revolutions shown in the waveform (or the whole signal, if shorter).
        n_harmonics: number of multiples of the fault frequency marked; the spectrum runs to
            `n_harmonics + 0.5` times the fault frequency.
        title: overall title; default names fault, bearing and speed.
        dpi: resolution of the saved PNG.

    Returns:
        The `matplotlib.figure.Figure` (Agg canvas; no pyplot state is created).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or x.size < 8:
        raise ValueError(f"signal must be 1-D with at least 8 samples, got shape {x.shape}")
    for name, value in (("fs", fs), ("rpm", rpm), ("revolutions", revolutions)):
        if not (math.isfinite(float(value)) and float(value) > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    fs, rpm = float(fs), float(rpm)
    geometry = _geometry(bearing)
    freqs = fault_frequencies(geometry, rpm).as_dict()
    name = fault_name(fault)
    label0, f0 = fault_frequency(name, freqs)
    lines = fault_lines(name, freqs, n_harmonics)

    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_t, ax_e = fig.subplots(2, 1)

    # Waveform: a few shaft revolutions.
    period = 60.0 / rpm
    n_show = int(min(x.size, max(8, round(revolutions * period * fs))))
    t = np.arange(n_show) / fs
    ax_t.plot(t, x[:n_show], color="k", linewidth=0.6)
    for k in range(1, int(n_show / fs / period) + 1):
        ax_t.axvline(k * period, color="0.6", linewidth=0.6, linestyle=":")
    shown = n_show / fs / period
    ax_t.set_title(
        f"Time waveform: {shown:.3g} shaft revolutions (dotted: one revolution, "
        f"{period * 1e3:.3g} ms); rms {np.sqrt(np.mean(x**2)):.3g} m/s²",
        fontsize=10,
    )
    ax_t.set_xlabel("Time (s)")
    ax_t.set_ylabel("Acceleration (m/s²)")
    ax_t.set_xlim(0.0, t[-1])
    ax_t.grid(alpha=0.3)

    # Envelope spectrum, Hann window so that lines between bins do not smear.
    fe, ae = envelope_spectrum(x, fs, band, window="hann")
    fe, ae = np.asarray(fe), np.asarray(ae)
    f_max = (n_harmonics + 0.5) * f0
    keep = fe <= f_max
    ax_e.plot(fe[keep], ae[keep], color="k", linewidth=0.8)
    visible = ae[3 : max(4, int(np.sum(keep)))]
    top = float(np.max(visible)) if visible.size else 1.0
    ax_e.set_xlim(0.0, f_max)
    ax_e.set_ylim(0.0, 1.25 * top if top > 0 else 1.0)
    # Each marked line, and the largest bin near it (the line actually found), labelled there.
    df = fe[1] - fe[0]
    search = max(1.5 * df, 0.02 * f0)
    for line in lines:
        if line.freq_hz <= 0 or line.freq_hz > f_max:
            continue
        ax_e.axvline(line.freq_hz, **_STYLE[line.kind])
        if line.kind == "sideband":
            continue
        near = np.flatnonzero(np.abs(fe - line.freq_hz) <= search)
        k = near[np.argmax(ae[near])]
        color = _STYLE[line.kind]["color"]
        if line.kind == "harmonic":
            ax_e.plot(fe[k], ae[k], "o", color=color, markersize=4, markerfacecolor="none")
        ax_e.annotate(
            line.label,
            (fe[k], ae[k]),
            xytext=(0, 4),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=8,
            color=color,
            bbox=dict(facecolor="white", edgecolor="none", alpha=0.7, pad=0.5),
        )
    ax_e.set_xlabel("Frequency (Hz)")
    ax_e.set_ylabel("Envelope amplitude (m/s²)")
    band_text = "whole band" if band is None else f"band {band[0]:g}–{band[1]:g} Hz"
    ax_e.set_title(
        f"Envelope spectrum ({band_text}, Hann, {df:.3g} Hz resolution); {label0} = {f0:.1f} Hz",
        fontsize=10,
    )
    ax_e.grid(alpha=0.3)
    handles = [
        Line2D([], [], **_STYLE["harmonic"], label=f"{label0} = {f0:.1f} Hz and harmonics"),
        Line2D(
            [],
            [],
            marker="o",
            color="tab:red",
            linestyle="none",
            markerfacecolor="none",
            label="largest bin near each harmonic",
        ),
    ]
    if name == "inner":
        handles += [
            Line2D([], [], **_STYLE["sideband"], label=f"k×BPFI ± fr (fr = {freqs['fr']:.1f} Hz)"),
            Line2D([], [], **_STYLE["shaft"], label="fr, 2fr (shaft rate)"),
        ]
    elif name == "ball":
        handles += [
            Line2D(
                [], [], **_STYLE["sideband"], label=f"2k×BSF ± FTF (FTF = {freqs['ftf']:.1f} Hz)"
            ),
            Line2D([], [], **_STYLE["shaft"], label="FTF (cage rate)"),
        ]
    ax_e.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)

    if title is None:
        title = f"{_TITLES[name]}: {geometry.name} bearing, {rpm:g} rpm, fs {fs:g} Hz"
    fig.suptitle(title)
    if path is not None:
        fig.savefig(os.fspath(path), dpi=dpi)
    return fig
