"""The simulation figure, after the seed paper's Figs. 4 and 8: waveform over envelope spectrum.

Top: the time waveform over a few shaft revolutions (m/s^2). Bottom: the envelope spectrum
(`bearing_jax.signal.envelope_spectrum`, m/s^2) from 0 to a little over `n_harmonics` times the
fault frequency, with the fault frequency and its harmonics marked (BPFO for an outer-race fault
and for a healthy bearing, BPFI with its +-fr sidebands and fr, 2 fr for an inner-race fault,
2 BSF for a ball fault).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from jax.typing import ArrayLike

from ..defects import FAULTS, AbstractDefect, defect_type
from ..geometry import BearingGeometry, FaultFrequencies, fault_frequencies
from ..geometry import bearing as _geometry
from ..signal import envelope_spectrum
from ._common import agg_figure, checked_positive, checked_signal, label_line, plot_waveform, save

__all__ = [
    "FAULTS",
    "MarkedLine",
    "fault_frequency",
    "fault_lines",
    "fault_name",
    "plot_simulation",
]

_SHAFT_LINES = (1, 2)  # multiples of fr marked for a fault that turns with the shaft


class MarkedLine(NamedTuple):
    """One expected line of the envelope spectrum.

    Attributes:
        label: the defect types' line names, e.g. "BPFO", "2BPFO", "BPFI-fr", "fr".
        freq_hz: its frequency (Hz).
        kind: "harmonic" (the fault frequency and its multiples), "sideband" or "shaft" (a
            rotation rate: fr, or the cage rate FTF).
    """

    label: str
    freq_hz: float
    kind: str


def fault_name(fault: str | AbstractDefect | None) -> str:
    """ "none", "outer", "inner" or "ball", from that name or from a defect object."""
    return defect_type(fault).fault


def fault_title(fault: str | AbstractDefect | None) -> str:
    """ "Healthy bearing", "Outer-race fault", ...: a fault in words, for a title."""
    cls = defect_type(fault)
    noun = "bearing" if cls.fault == "none" else "fault"
    return f"{cls.description} {noun}".capitalize()


def _as_dict(frequencies: FaultFrequencies | dict) -> dict[str, float]:
    if isinstance(frequencies, FaultFrequencies):
        return frequencies.as_dict()
    return {k: float(frequencies[k]) for k in ("fr", "ftf", "bpfo", "bpfi", "bsf")}


def _rate(frequencies: dict[str, float], name: str) -> float:
    """A rate named as the defect types name it ("BPFO", "BSF", "fr", "FTF"), in Hz."""
    return frequencies[name.lower()]


def fault_frequency(
    fault: str | AbstractDefect | None, frequencies: FaultFrequencies | dict
) -> tuple[str, float]:
    """The characteristic line of a fault: ("BPFO", Hz), ("BPFI", Hz) or ("2BSF", Hz).

    A healthy bearing ("none") gets BPFO: its varying compliance vibrates at the ball-pass
    frequency (docs/model.md). `frequencies` is `fault_frequencies(...)` or its `as_dict()`.
    """
    cls = defect_type(fault)
    base = cls.family.lstrip("0123456789")
    return cls.family, cls.harmonic_order(1) * _rate(_as_dict(frequencies), base)


def fault_lines(
    fault: str | AbstractDefect | None,
    frequencies: FaultFrequencies | dict,
    n_harmonics: int = 5,
) -> list[MarkedLine]:
    """The lines to mark for a fault: `n_harmonics` multiples of its characteristic frequency
    and, for a defect with sidebands, the sidebands of each and the modulating rate: for an
    inner-race fault +-fr and fr, 2 fr (the defect turns with the shaft); for a ball fault
    +-FTF and FTF (the ball goes round with the cage)."""
    f = _as_dict(frequencies)
    cls = defect_type(fault)
    _, f0 = fault_frequency(cls, f)
    orders = range(1, n_harmonics + 1)
    lines = [MarkedLine(cls.harmonic_label(k), k * f0, "harmonic") for k in orders]
    if cls.sideband_name is None:
        return lines
    spacing = _rate(f, cls.sideband_name)
    for k in orders:
        for sign in (-1, 1):
            lines.append(
                MarkedLine(cls.sideband_label(k, sign), k * f0 + sign * spacing, "sideband")
            )
    if cls.sideband_name == "fr":
        lines += [
            MarkedLine("fr" if m == 1 else f"{m}fr", m * spacing, "shaft") for m in _SHAFT_LINES
        ]
    else:
        lines.append(MarkedLine(cls.sideband_name, spacing, "shaft"))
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
    x = checked_signal(signal, 8)
    fs, rpm = checked_positive("fs", fs), checked_positive("rpm", rpm)
    checked_positive("revolutions", revolutions)
    geometry = _geometry(bearing)
    freqs = fault_frequencies(geometry, rpm).as_dict()
    cls = defect_type(fault)

    fig = agg_figure((9.0, 6.5))
    ax_t, ax_e = fig.subplots(2, 1)
    _waveform_panel(ax_t, x, fs, rpm, revolutions)
    _envelope_panel(ax_e, x, fs, cls, freqs, band, n_harmonics)
    if title is None:
        title = f"{fault_title(cls)}: {geometry.name} bearing, {rpm:g} rpm, fs {fs:g} Hz"
    fig.suptitle(title)
    return save(fig, path, dpi)


def _waveform_panel(ax, x, fs, rpm, revolutions) -> None:
    shown = plot_waveform(ax, x, fs, rpm, revolutions, min_samples=8)
    ax.set_title(
        f"Time waveform: {shown:.3g} shaft revolutions (dotted: one revolution, "
        f"{60.0 / rpm * 1e3:.3g} ms); rms {np.sqrt(np.mean(x**2)):.3g} m/s²",
        fontsize=10,
    )
    ax.set_xlabel("Time (s)")
    ax.set_ylabel("Acceleration (m/s²)")


def _envelope_panel(ax, x, fs, cls, freqs, band, n_harmonics) -> None:
    """The envelope spectrum (Hann window, so that lines between bins do not smear) up to
    `n_harmonics + 0.5` times the fault frequency, the fault's lines marked."""
    label0, f0 = fault_frequency(cls, freqs)
    fe, ae = envelope_spectrum(x, fs, band, window="hann")
    fe, ae = np.asarray(fe), np.asarray(ae)
    f_max = (n_harmonics + 0.5) * f0
    keep = fe <= f_max
    ax.plot(fe[keep], ae[keep], color="k", linewidth=0.8)
    visible = ae[3 : max(4, int(np.sum(keep)))]
    top = float(np.max(visible)) if visible.size else 1.0
    ax.set_xlim(0.0, f_max)
    ax.set_ylim(0.0, 1.25 * top if top > 0 else 1.0)
    df = fe[1] - fe[0]
    _mark_lines(ax, fe, ae, fault_lines(cls, freqs, n_harmonics), f_max, max(1.5 * df, 0.02 * f0))
    ax.set_xlabel("Frequency (Hz)")
    ax.set_ylabel("Envelope amplitude (m/s²)")
    band_text = "whole band" if band is None else f"band {band[0]:g}–{band[1]:g} Hz"
    ax.set_title(
        f"Envelope spectrum ({band_text}, Hann, {df:.3g} Hz resolution); {label0} = {f0:.1f} Hz",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    ax.legend(
        handles=_legend(cls, freqs, label0, f0), loc="upper right", fontsize=8, framealpha=0.9
    )


def _mark_lines(ax, fe, ae, lines, f_max, search) -> None:
    """Each marked line, and the largest bin within `search` Hz of it (the line actually
    found), labelled there; sidebands unlabelled."""
    for line in lines:
        if line.freq_hz <= 0 or line.freq_hz > f_max:
            continue
        ax.axvline(line.freq_hz, **_STYLE[line.kind])
        if line.kind == "sideband":
            continue
        near = np.flatnonzero(np.abs(fe - line.freq_hz) <= search)
        k = near[np.argmax(ae[near])]
        color = _STYLE[line.kind]["color"]
        if line.kind == "harmonic":
            ax.plot(fe[k], ae[k], "o", color=color, markersize=4, markerfacecolor="none")
        label_line(ax, line.label, (fe[k], ae[k]), color, dy=4, fontsize=8, alpha=0.7, pad=0.5)


def _legend(cls, freqs, label0, f0) -> list:
    from matplotlib.lines import Line2D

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
    rate = cls.sideband_name
    if rate is not None:
        spacing = _rate(freqs, rate)
        shaft = "fr, 2fr (shaft rate)" if rate == "fr" else f"{rate} (cage rate)"
        handles += [
            Line2D(
                [],
                [],
                **_STYLE["sideband"],
                label=f"{label0} harmonics ± {rate} ({rate} = {spacing:.1f} Hz)",
            ),
            Line2D([], [], **_STYLE["shaft"], label=shaft),
        ]
    return handles
