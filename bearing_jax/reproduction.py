"""The seed paper's frequency tables (Tables 2 and 3) beside the same lines read off a signal.

The paper lists, for an outer-race fault (Table 2) and an inner-race fault (Table 3) at 1750 and
1772 rpm, the first three harmonics of the fault frequency (BPFO or BPFI): simulated by its
model, measured on its test rig and computed from its geometry (Table 1: d 8 mm, D 39 mm, 9
balls, contact angle 0). `PAPER_TABLES` holds those numbers as printed (Hz); `harmonic_rows`
reads the same harmonics off the envelope spectrum of any signal (a simulation, a recording) and
puts them beside the kinematic values of a geometry preset and the paper's three rows;
`markdown_table` formats the result. `harmonic_table` builds the paper's table itself from
several sources (a `Diagnosis`, whose lines it reads, or the harmonics in Hz) beside the
theoretical row.

Pure post-processing: this module uses `geometry`, `signal` and `diagnose`'s results, never the
simulator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import equinox as eqx
import numpy as np
from jax.typing import ArrayLike

from .defects import DEFECT_FAULTS, AbstractDefect, defect_type
from .diagnose import Diagnosis, fault_harmonics
from .geometry import BearingGeometry, fault_frequencies
from .geometry import bearing as _geometry
from .signal import (
    envelope_spectrum,
    harmonics,
    line_amplitude,
    prominence_db,
    squared_envelope_spectrum,
)

PAPER_RPMS = (1750.0, 1772.0)
"""Shaft speeds (rev/min) of the paper's Tables 2 and 3."""

PAPER_ROWS = ("simulated", "experimental", "theoretical")
"""The rows of the paper's Tables 2 and 3."""

# Tables 2 and 3 of the seed paper, as printed (Hz), first three harmonics, rows `PAPER_ROWS`.
# The paper's theoretical harmonics are k times the rounded fundamental (3 x 105.6 = 316.8 Hz).
_PRINTED = {
    ("outer", 1750.0): ((104.2, 208.4, 312.6), (105.0, 210.1, 315.1), (104.3, 208.6, 312.9)),
    ("outer", 1772.0): ((105.5, 210.9, 316.4), (105.9, 211.8, 317.7), (105.6, 211.2, 316.8)),
    ("inner", 1750.0): ((158.2, 316.4, 474.6), (157.5, 315.0, 472.5), (158.2, 316.4, 474.6)),
    ("inner", 1772.0): ((160.6, 321.2, 481.8), (161.5, 323.0, 484.5), (160.2, 320.4, 480.6)),
}
PAPER_TABLES: dict[tuple[str, float], dict[str, tuple[float, float, float]]] = {
    key: dict(zip(PAPER_ROWS, rows, strict=True)) for key, rows in _PRINTED.items()
}
"""`PAPER_TABLES[(fault, rpm)][row]`: the paper's harmonics (Hz) for fault "outer" (Table 2) or
"inner" (Table 3), rpm 1750.0 or 1772.0, row "simulated", "experimental" or "theoretical"."""


class HarmonicRow(NamedTuple):
    """One harmonic of a fault frequency: theory, measurement and the paper's values (Hz).

    Attributes:
        fault: "outer", "inner" or "ball".
        rpm: shaft speed (rev/min).
        order: harmonic number k (1, 2, 3, ...).
        label: "BPFO", "2BPFO", "3BPFO", "BPFI", ... (the paper's column names); "2BSF",
            "4BSF", ... for a ball.
        theory_hz: k times the kinematic fault frequency of the geometry used.
        measured_hz: the line's frequency refined from the envelope spectrum
            (`bearing_jax.signal.harmonics`, Hann-window interpolation between bins).
        amplitude: the measured line's amplitude, in the spectrum's units (the signal's for
            "envelope", its square for "squared").
        prominence_db: the measured line over the local median of the spectrum (dB).
        paper_simulated_hz, paper_experimental_hz, paper_theoretical_hz: the paper's rows for
            this fault, speed and order; None where the paper has none.
    """

    fault: str
    rpm: float
    order: int
    label: str
    theory_hz: float
    measured_hz: float
    amplitude: float
    prominence_db: float
    paper_simulated_hz: float | None
    paper_experimental_hz: float | None
    paper_theoretical_hz: float | None

    @property
    def deviation_hz(self) -> float:
        """Measured minus theoretical frequency (Hz)."""
        return self.measured_hz - self.theory_hz


def _fault(fault: str | AbstractDefect) -> type[AbstractDefect]:
    """The defect type of a fault name or defect; ValueError for "none" or anything else."""
    cls = defect_type(fault)
    if cls.fault not in DEFECT_FAULTS:
        raise ValueError(f"fault must be one of {', '.join(DEFECT_FAULTS)}, got {fault!r}")
    return cls


def _fundamental(cls: type[AbstractDefect], bearing, rpm: float) -> float:
    """The defect's characteristic frequency (Hz) for a geometry preset at `rpm`, no slip."""
    return float(cls.fault_frequency(_geometry(bearing), float(rpm)))


def paper_values(fault: str | AbstractDefect, rpm: float) -> dict[str, tuple[float, ...]] | None:
    """The paper's rows for `fault` at `rpm` (rev/min), or None if the paper has no table there."""
    name = _fault(fault).fault
    for speed in PAPER_RPMS:
        if math.isclose(float(rpm), speed, rel_tol=0.0, abs_tol=1e-6):
            return PAPER_TABLES.get((name, speed))
    return None


def harmonic_rows(
    signal: ArrayLike,
    fs: float,
    rpm: float,
    fault: str | AbstractDefect,
    *,
    bearing: str | BearingGeometry = "paper",
    n: int = 3,
    spectrum: str = "envelope",
    band: tuple[float, float] | None = None,
    search_hz: float | None = None,
) -> list[HarmonicRow]:
    """The first `n` harmonics of the fault frequency, measured in `signal`'s envelope spectrum.

    Args:
        signal: 1-D vibration signal (any units), sampled at `fs` (Hz).
        fs: sample rate (Hz).
        rpm: shaft speed (rev/min), for the kinematic frequencies.
        fault: "outer" (BPFO harmonics, Table 2), "inner" (BPFI, Table 3) or "ball" (2BSF,
            not in the paper), or the defect.
        bearing: geometry preset ("paper", "6205", "6203") or a `BearingGeometry`; "paper" is
            the geometry of the paper's Table 1.
        n: number of harmonics (the paper lists 3).
        spectrum: "envelope" (`envelope_spectrum`, as the paper's figures) or "squared"
            (`squared_envelope_spectrum`); both with a Hann window.
        band: optional (f_lo, f_hi) band-pass (Hz) before the envelope.
        search_hz: half-width (Hz) of the search around each nominal line; default two bins.

    Returns:
        One `HarmonicRow` per harmonic, `order` 1..n, with the paper's values where it has them.
    """
    cls = _fault(fault)
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"signal must be 1-D, got shape {x.shape}")
    if spectrum == "envelope":
        freqs, amps = envelope_spectrum(x, fs, band, window="hann")
    elif spectrum == "squared":
        freqs, amps = squared_envelope_spectrum(x, fs, band, window="hann")
    else:
        raise ValueError(f"spectrum must be 'envelope' or 'squared', got {spectrum!r}")
    f0 = _fundamental(cls, bearing, rpm)
    lines = harmonics(freqs, amps, f0, n, search_hz, window="hann")
    measured = np.asarray(lines.freqs_hz, dtype=float)
    amplitude = np.asarray(lines.amplitude, dtype=float)
    prominence = np.asarray(lines.prominence_db, dtype=float)
    paper = paper_values(cls, rpm)
    rows = []
    for i in range(n):
        k = i + 1

        def value(row: str, i: int = i) -> float | None:
            if paper is None or i >= len(paper[row]):
                return None
            return paper[row][i]

        rows.append(
            HarmonicRow(
                fault=cls.fault,
                rpm=float(rpm),
                order=k,
                label=cls.harmonic_label(k),
                theory_hz=k * f0,
                measured_hz=float(measured[i]),
                amplitude=float(amplitude[i]),
                prominence_db=float(prominence[i]),
                paper_simulated_hz=value("simulated"),
                paper_experimental_hz=value("experimental"),
                paper_theoretical_hz=value("theoretical"),
            )
        )
    return rows


class HarmonicTable(eqx.Module):
    """The seed paper's Table 2 or 3: a fault frequency's harmonics from several sources.

    Attributes:
        fault: "outer", "inner" or "ball".
        rpm: speed of the theoretical row (rev/min).
        labels: column labels, e.g. ("BPFO", "2BPFO", "3BPFO").
        rows: source -> harmonics (Hz) in `labels` order; the last is "theoretical".
    """

    fault: str
    rpm: float
    labels: tuple[str, ...]
    rows: dict[str, tuple[float, ...]]

    def deviation_percent(self, row: str, reference: str = "theoretical") -> tuple[float, ...]:
        """`100 (row / reference - 1)` for each harmonic (%)."""
        pairs = zip(self.rows[row], self.rows[reference], strict=True)
        return tuple(100.0 * (a / b - 1.0) for a, b in pairs)

    def to_markdown(self, digits: int = 1) -> str:
        """The table in Markdown, with each row's deviation from the theoretical one."""
        out = [
            f"| N_s = {self.rpm:g} r/min | " + " | ".join(self.labels) + " | vs theory (%) |",
            "|---" * (len(self.labels) + 2) + "|",
        ]
        for name, values in self.rows.items():
            cells = " | ".join(f"{v:.{digits}f} Hz" for v in values)
            deviation = ", ".join(f"{d:+.2f}" for d in self.deviation_percent(name))
            out.append(f"| {name} | {cells} | {deviation} |")
        return "\n".join(out)


def harmonic_table(
    fault: str,
    rpm: float,
    sources: Mapping[str, Diagnosis | Sequence[float]],
    *,
    bearing: str | BearingGeometry = "paper",
    n_harmonics: int = 3,
) -> HarmonicTable:
    """Table 2 (`fault="outer"`) or 3 (`"inner"`) of the seed paper, from measurements.

    Args:
        fault: "outer", "inner" or "ball".
        rpm: shaft speed (rev/min) of the theoretical row.
        sources: row name (e.g. "simulated", "experimental") -> a `Diagnosis`, whose harmonics
            of `fault` are read with `fault_harmonics`, or the harmonics themselves (Hz).
        bearing: geometry of the theoretical row; "paper" (Table 1 of the paper: BPFO 104.3 Hz
            at 1750 rpm) by default.
        n_harmonics: number of columns.

    Returns:
        A `HarmonicTable`: the given rows, then "theoretical" (`fault_frequencies`, no slip).
    """
    cls = _fault(fault)
    rpm = float(rpm)
    if not (math.isfinite(rpm) and rpm > 0):
        raise ValueError(f"rpm must be a positive finite number, got {rpm!r}")
    labels = tuple(cls.harmonic_label(k) for k in range(1, n_harmonics + 1))
    rows: dict[str, tuple[float, ...]] = {}
    for name, source in sources.items():
        if isinstance(source, Diagnosis):
            rows[name] = fault_harmonics(source, cls.fault, n_harmonics)
        else:
            values = tuple(float(v) for v in source)
            if len(values) != n_harmonics:
                raise ValueError(f"row {name!r}: {len(values)} values for {n_harmonics} columns")
            rows[name] = values
    f0 = _fundamental(cls, bearing, rpm)
    rows["theoretical"] = tuple(k * f0 for k in range(1, n_harmonics + 1))
    return HarmonicTable(fault=cls.fault, rpm=rpm, labels=labels, rows=rows)


def markdown_table(rows: Sequence[HarmonicRow], *, digits: int = 1) -> str:
    """A Markdown table of `rows`: theory and measurement here, then the paper's three rows.

    Frequencies are printed with `digits` decimals (the paper prints one); a missing paper value
    prints as an en dash.
    """

    def hz(v: float | None) -> str:
        return "–" if v is None else f"{v:.{digits}f}"

    header = (
        "| fault | rpm | line | theory (Hz) | measured (Hz) | measured − theory (Hz) "
        "| prominence (dB) | paper theory (Hz) | paper simulated (Hz) | paper experimental (Hz) |"
    )
    lines = [header, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r.fault} | {r.rpm:g} | {r.label} | {hz(r.theory_hz)} | {hz(r.measured_hz)} "
            f"| {r.deviation_hz:+.{digits + 1}f} | {r.prominence_db:.0f} "
            f"| {hz(r.paper_theoretical_hz)} | {hz(r.paper_simulated_hz)} "
            f"| {hz(r.paper_experimental_hz)} |"
        )
    return "\n".join(lines)


_STRONGEST_UP_TO = 5.5  # the strongest line is sought up to this multiple of the fault frequency
_FIRST_BIN = 3  # and from this bin up (the envelope's mean and its leakage sit below)
_SEARCH_FTF = 0.4  # the fault line is sought within this fraction of the cage rate (slip)
_SEARCH_BINS = 1.5  # or at least this many bins


def fault_line_report(
    signal: ArrayLike,
    fs: float,
    rpm: float,
    fault: str | AbstractDefect,
    *,
    bearing: str | BearingGeometry = "6205",
) -> dict:
    """The strongest line of `signal`'s envelope spectrum (Hann window), and the line found
    near the fault's characteristic frequency.

    Returns a dict: `expected` (the line's name, "BPFO", ...), `expected_hz`, `strongest_hz`
    and `strongest_amplitude` (the largest bin from 3 bins up to 5.5 x the fault frequency,
    in the signal's units), `found_hz`, `found_amplitude` (interpolated, within 40 % of the
    cage rate of the expected frequency, or 1.5 bins), `prominence_db` (that line over the
    local median) and `resolution_hz`.
    """
    cls = defect_type(fault)
    geometry = _geometry(bearing)
    f0 = float(cls.fault_frequency(geometry, rpm))
    ftf = float(fault_frequencies(geometry, rpm).ftf)
    fe, ae = envelope_spectrum(np.asarray(signal), fs, window="hann")
    fe, ae = np.asarray(fe), np.asarray(ae)
    df = float(fe[1] - fe[0])
    keep = np.flatnonzero((fe <= _STRONGEST_UP_TO * f0) & (np.arange(fe.size) >= _FIRST_BIN))
    k = keep[np.argmax(ae[keep])]
    search = max(_SEARCH_FTF * ftf, _SEARCH_BINS * df)
    max_bins = int(np.ceil(search / df)) + 1
    found_hz, found_amp = line_amplitude(fe, ae, f0, search, window="hann", max_bins=max_bins)
    prom = prominence_db(fe, ae, f0, search, window="hann", max_bins=max_bins)
    return {
        "expected": cls.family,
        "expected_hz": f0,
        "strongest_hz": float(fe[k]),
        "strongest_amplitude": float(ae[k]),
        "found_hz": float(found_hz),
        "found_amplitude": float(found_amp),
        "prominence_db": float(prom),
        "resolution_hz": df,
    }
