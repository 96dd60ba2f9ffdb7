"""Recording loaders: measured or simulated vibration signals as one checked `Recording`.

This layer stands alone (numpy and scipy.io only): loading a file never needs jax or the simulator.
Supported files, chosen by extension:

- `.mat`: a CWRU Bearing Data Center record (signals in g; the sample rate comes from
  `CWRU_CATALOG`, since the files do not store it);
- `.npz`: `signal`, `fs` (Hz) and optional `rpm`, `units` (the simulator's output), read with
  `allow_pickle=False`, so an untrusted file is never unpickled;
- `.wav`: fs from the file, samples scaled to a fraction of full scale;
- `.csv` / `.txt`: one numeric column (optionally a header line); needs `fs=`.

Every problem with a file (missing, empty, corrupted, wrong shape, too short, non-finite, bad fs
or rpm) raises `RecordingError` naming the file and the problem.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import re
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import scipy.io.wavfile

__all__ = [
    "CWRU_CATALOG",
    "MIN_SAMPLES",
    "CatalogEntry",
    "Recording",
    "RecordingError",
    "catalog_entry",
    "cwru_record_number",
    "load_recording",
]

MIN_SAMPLES = 64
"""Shortest signal accepted (samples): less cannot hold even one envelope-analysis window."""


class RecordingError(ValueError):
    """A recording file is missing, unreadable or does not hold a usable signal."""


def _real_number(value: Any) -> float | None:
    """`value` as a float if it is one real number (Python or numpy, not bool), else None."""
    if isinstance(value, bool | np.bool_):
        return None
    array = np.asarray(value)
    if array.size != 1 or array.dtype.kind not in "iuf":
        return None
    return float(array.reshape(()))


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """One channel of a vibration recording, checked on construction.

    Attributes:
        signal: 1-D float64 samples (read-only), in `units`: g for CWRU records, the stored
            units for `.npz`, fraction of full scale for `.wav`.
        fs: sample rate (Hz).
        rpm: shaft speed (rev/min) from the file or the caller; None where unknown.
        channel: the channel read ("DE", "FE", "BA" for CWRU; the column index for `.wav`);
            None for single-channel files.
        source: the file path the recording came from ("" if built in memory).
        record: CWRU record number, or None.
        units: units of `signal`.
        info: catalog facts (for CWRU: fault, diameter_in, load_hp, location, bearing, ...).
    """

    signal: np.ndarray
    fs: float
    rpm: float | None = None
    channel: str | None = None
    source: str = ""
    record: int | None = None
    units: str = "unknown"
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        where = self.source or "recording"
        signal = np.asarray(self.signal)
        if signal.dtype.kind not in "iuf":
            raise RecordingError(
                f"{where}: signal must hold real numbers, got dtype {signal.dtype}"
            )
        squeezed = np.squeeze(signal)
        if squeezed.ndim != 1:
            raise RecordingError(
                f"{where}: signal must be 1-D after squeezing, got shape {signal.shape}"
            )
        if squeezed.size < MIN_SAMPLES:
            raise RecordingError(
                f"{where}: signal has {squeezed.size} samples, fewer than the {MIN_SAMPLES} needed"
            )
        finite = np.isfinite(squeezed)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise RecordingError(
                f"{where}: signal has non-finite values (NaN or inf): {bad.size} of "
                f"{squeezed.size} samples, the first at sample {bad[0]}"
            )
        # A private read-only copy: the record is frozen, so its samples are too.
        samples = np.array(squeezed, dtype=np.float64)
        samples.flags.writeable = False
        object.__setattr__(self, "signal", samples)

        fs = _real_number(self.fs)
        if fs is None or not np.isfinite(fs) or fs <= 0:
            raise RecordingError(
                f"{where}: sample rate fs must be a positive number (Hz), got {self.fs!r}"
            )
        object.__setattr__(self, "fs", fs)
        if self.rpm is not None:
            rpm = _real_number(self.rpm)
            if rpm is None or not np.isfinite(rpm) or rpm <= 0:
                raise RecordingError(f"{where}: rpm must be a positive number, got {self.rpm!r}")
            object.__setattr__(self, "rpm", rpm)
        object.__setattr__(self, "info", dict(self.info))

    @property
    def duration_s(self) -> float:
        """Length of the recording (s)."""
        return self.signal.size / self.fs


# --------------------------------------------------------------------------------------------
# The CWRU Bearing Data Center catalog.
#
# Sources: the Data Center's pages "12k Drive End Bearing Fault Data", "48k Drive End Bearing Fault
# Data", "12k Fan End Bearing Fault Data" and "Normal Baseline Data" (engineering.case.edu/
# bearingdatacenter), as tabulated by Smith & Randall (MSSP 2015, table A2) and in two independent
# public loaders that agree number for number (DouwMarx/dataset_management,
# cwr_dataset/meta_data_table.csv; the CWRU wrapper of L. Venturim and F. Boldt). Correction to the
# list this module was specified from: the 12 kHz drive-end 0.007" outer race @12:00 records are
# 156, 158, 159, 160 (there is no 157), not 156-159. The fan-end set (faults seeded in the fan-end
# bearing, all at 12 kHz) is incomplete in the original: some outer-race groups hold one record.
# In all 161 records, the count public summaries of the Data Center give.
# Known file quirk: 174.mat stores its arrays as X173_*; `load_recording` copes (see there).
# --------------------------------------------------------------------------------------------

_RPM_NOMINAL = {0: 1797.0, 1: 1772.0, 2: 1750.0, 3: 1730.0}
"""Nominal motor speed (rev/min) for each motor load (hp), as the Data Center lists it."""


@dataclasses.dataclass(frozen=True)
class CatalogEntry:
    """Facts about one CWRU record, as the Data Center publishes them.

    Attributes:
        record: record (file) number.
        fault: "none", "inner", "ball" or "outer".
        diameter_in: fault diameter (inch); None for normal records.
        load_hp: motor load (hp), 0 to 3.
        rpm_nominal: nominal motor speed for that load (rev/min); the file's own RPM differs.
        fs: sample rate (Hz), 12000 or 48000.
        location: outer-race fault position, "6", "3" or "12" o'clock (6 is the load zone);
            None for other faults.
        fault_end: where the faulty bearing sits, "drive" or "fan"; None for normal records.
        bearing: the bearing carrying the fault: "6205" (SKF 6205-2RS JEM, drive end; also the
            normal records), "6203" (SKF 6203-2RS JEM, fan end) or "NTN" (an NTN bearing with
            other geometry, used for the 0.028" drive-end faults).
    """

    record: int
    fault: str
    diameter_in: float | None
    load_hp: int
    rpm_nominal: float
    fs: float
    location: str | None
    fault_end: str | None
    bearing: str


# The fault records, one row per (set, fault, diameter, outer-race location): the records at 0,
# 1, 2 and 3 hp, empty where the Data Center has no record for that load.
_CATALOG_FILE = Path(__file__).with_name("cwru_catalog.csv")
_SETS = {  # set -> (sample rate Hz, the faulty bearing's end)
    "drive_12k": (12000.0, "drive"),
    "drive_48k": (48000.0, "drive"),
    "fan_12k": (12000.0, "fan"),
}
_LOADS = ("load_0hp", "load_1hp", "load_2hp", "load_3hp")
_NTN_DIAMETER_IN = 0.028  # the drive-end faults of this size sit in an NTN bearing


def _build_catalog() -> dict[int, CatalogEntry]:
    catalog: dict[int, CatalogEntry] = {}

    def add(record, fault, diameter, load, fs, location, end, bearing):
        if record in catalog:
            raise AssertionError(f"CWRU record {record} listed twice")
        catalog[record] = CatalogEntry(
            record, fault, diameter, load, _RPM_NOMINAL[load], fs, location, end, bearing
        )

    for load, record in enumerate((97, 98, 99, 100)):
        add(record, "none", None, load, 48000.0, None, None, "6205")
    with open(_CATALOG_FILE, newline="") as f:
        for row in csv.DictReader(f):
            fs, end = _SETS[row["set"]]
            diameter = float(row["diameter_in"])
            if end == "fan":
                bearing = "6203"
            else:
                bearing = "NTN" if diameter == _NTN_DIAMETER_IN else "6205"
            location = row["location"] or None
            for load, key in enumerate(_LOADS):
                if row[key]:
                    add(int(row[key]), row["fault"], diameter, load, fs, location, end, bearing)
    return dict(sorted(catalog.items()))


CWRU_CATALOG: Mapping[int, CatalogEntry] = types.MappingProxyType(_build_catalog())
"""Every public CWRU normal, drive-end and fan-end fault record: record number -> `CatalogEntry`."""


def catalog_entry(record: int) -> CatalogEntry:
    """The `CatalogEntry` of CWRU record number `record`; KeyError if the catalog lacks it."""
    number = _real_number(record)
    if number is None or number != int(number) or int(number) not in CWRU_CATALOG:
        raise KeyError(f"{record!r} is not a CWRU record number in CWRU_CATALOG")
    return CWRU_CATALOG[int(number)]


# The file name carries the record number: "132.mat", or the common renamed form
# "12k_Drive_End_OR007@6_2_132.mat" (two to four digits after the last underscore, so the
# one-digit load in "IR007_0.mat" is not taken for a record).
_NAME_NUMBER = re.compile(r"(?:\d+|.*_(\d{2,4}))")
_SIGNAL_VARIABLE = re.compile(r"X(\d+)_(DE|FE|BA)_time")
_RPM_VARIABLE = re.compile(r"X(\d+)RPM")
_MAT_CHANNELS = ("DE", "FE", "BA")


def cwru_record_number(path: str | os.PathLike[str]) -> int | None:
    """The CWRU record number in a file name ("132.mat" -> 132), or None if it holds none."""
    stem = Path(os.fspath(path)).stem
    match = _NAME_NUMBER.fullmatch(stem)
    if match is None:
        return None
    return int(match.group(1) or stem)


# --------------------------------------------------------------------------------------------
# Loaders.
# --------------------------------------------------------------------------------------------


def load_recording(
    path: str | os.PathLike[str],
    *,
    channel: str | int | None = "DE",
    fs: float | None = None,
    rpm: float | None = None,
) -> Recording:
    """Load one channel of a recording file as a checked `Recording`.

    Arguments:
        path: a `.mat` (CWRU), `.npz`, `.wav`, `.csv` or `.txt` file.
        channel: for `.mat`, "DE" (drive end), "FE" (fan end) or "BA" (base); for `.wav`, the
            column index (the default picks column 0); single-channel files accept only the
            default.
        fs: sample rate (Hz); overrides the file's or the catalog's. Required for `.csv`/`.txt`
            and for `.mat` records missing from `CWRU_CATALOG`.
        rpm: shaft speed (rev/min); overrides the file's.

    For a CWRU `.mat` the record number comes from the file name, or, if the name holds none,
    from the file's single `X<nnn>_*_time` family. The arrays of that number are read (official
    files can hold another record's arrays too: 99.mat carries 98's). If the named number has no
    arrays but one other family is present (174.mat stores X173_*), that family is read.

    Raises:
        RecordingError: the file is missing, empty, unreadable or not a usable recording.
    """
    path = Path(os.fspath(path))
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise RecordingError(f"{path}: empty file (0 bytes)")
    suffix = path.suffix.lower()
    loader = _LOADERS.get(suffix)
    if loader is None:
        raise RecordingError(
            f"{path}: unknown extension {suffix or '(none)'!r}; supported: {', '.join(_LOADERS)}"
        )
    return loader(path, channel, fs, rpm)


def _mat_variables(path: Path) -> tuple[list[str], dict[tuple[int, str], str], dict[int, str]]:
    """A CWRU .mat file's variable names, its signal variables by (record, channel) and its
    speed variables by record."""
    try:
        listing = scipy.io.whosmat(str(path))
    except NotImplementedError as err:
        raise RecordingError(
            f"{path}: MATLAB v7.3 (HDF5) files are not supported; save as -v7 ({err})"
        ) from err
    except Exception as err:
        raise RecordingError(f"{path}: not a readable MATLAB .mat file ({err})") from err
    names = [entry[0] for entry in listing]
    signals: dict[tuple[int, str], str] = {}
    rpms: dict[int, str] = {}
    for name in names:
        if match := _SIGNAL_VARIABLE.fullmatch(name):
            signals[(int(match[1]), match[2])] = name
        elif match := _RPM_VARIABLE.fullmatch(name):
            rpms[int(match[1])] = name
    if not signals:
        raise RecordingError(
            f"{path}: holds no CWRU X<nnn>_<DE|FE|BA>_time variable (variables: {_listed(names)})"
        )
    return names, signals, rpms


def _mat_record(path: Path, families: list[int]) -> tuple[int, int]:
    """The record number whose variables to read (of `families`, those the file holds), and
    the record it is catalogued as."""
    named = cwru_record_number(path)
    if named in families:
        number = record = named
    elif len(families) == 1:
        number = families[0]
        record = named if named in CWRU_CATALOG else number
    else:
        said = f"names record {named}" if named is not None else "names no record number"
        raise RecordingError(
            f"{path}: cannot tell which record to read: the file name {said} and the file holds "
            f"{', '.join(f'X{n:03d}' for n in families)}"
        )
    return number, record


def _load_mat(path: Path, channel, fs, rpm) -> Recording:
    if not isinstance(channel, str) or channel.upper() not in _MAT_CHANNELS:
        raise RecordingError(
            f"{path}: channel must be one of {', '.join(_MAT_CHANNELS)} for a CWRU .mat, "
            f"got {channel!r}"
        )
    channel = channel.upper()
    names, signals, rpms = _mat_variables(path)
    number, record = _mat_record(path, sorted({number for number, _ in signals}))
    variable = signals.get((number, channel))
    if variable is None:
        present = [ch for ch in _MAT_CHANNELS if (number, ch) in signals]
        raise RecordingError(
            f"{path}: record {record} has no {channel} channel; it holds {', '.join(present)} "
            f"(variables: {_listed(names)})"
        )
    wanted = [variable] + ([rpms[number]] if number in rpms and rpm is None else [])
    try:
        content = scipy.io.loadmat(str(path), variable_names=wanted)
        signal = content[variable]
    except Exception as err:
        raise RecordingError(
            f"{path}: cannot read {variable}: corrupted .mat file ({err})"
        ) from err

    if rpm is None and number in rpms:
        rpm = _real_number(content[rpms[number]])
        if rpm is None:
            raise RecordingError(f"{path}: {rpms[number]} is not a single number; pass rpm=")

    entry = CWRU_CATALOG.get(record)
    if fs is None:
        if entry is None:
            raise RecordingError(
                f"{path}: record {record} is not in CWRU_CATALOG and the file does not store its "
                "sample rate: pass fs= (Hz)"
            )
        fs = entry.fs
    info: dict[str, Any] = {}
    if entry is not None:
        info = dataclasses.asdict(entry)
        del info["record"]
    info["variable"] = variable
    return Recording(
        signal=signal,
        fs=fs,
        rpm=rpm,
        channel=channel,
        source=str(path),
        record=record,
        units="g",
        info=info,
    )


def _load_npz(path: Path, channel, fs, rpm) -> Recording:
    _single_channel(path, channel)
    try:
        # Recordings are untrusted: never unpickle (an object array is refused below).
        archive = np.load(path, allow_pickle=False)
    except Exception as err:
        raise RecordingError(f"{path}: not a readable .npz archive ({err})") from err
    if not hasattr(archive, "files"):
        raise RecordingError(f"{path}: holds a single .npy array, not an .npz archive")
    with archive:
        keys = list(archive.files)
        if "signal" not in keys:
            raise RecordingError(f"{path}: no 'signal' array (arrays: {_listed(keys)})")
        signal = _npz_array(path, archive, "signal")
        if fs is None:
            if "fs" not in keys:
                raise RecordingError(f"{path}: no 'fs' array (sample rate, Hz); pass fs=")
            fs = _npz_number(path, archive, "fs")
        if rpm is None and "rpm" in keys:
            rpm = _npz_number(path, archive, "rpm")
        units = "unknown"
        if "units" in keys:
            stored = _npz_array(path, archive, "units")
            if stored.dtype.kind not in "US" or stored.size != 1:
                raise RecordingError(f"{path}: 'units' must be one string")
            units = str(stored.reshape(()))
    return Recording(signal=signal, fs=fs, rpm=rpm, source=str(path), units=units)


def _npz_array(path: Path, archive, key: str) -> np.ndarray:
    try:
        return archive[key]
    except ValueError as err:
        if "pickle" in str(err) or "Object arrays" in str(err):
            raise RecordingError(
                f"{path}: '{key}' is an object array (pickled data); refused, recordings are "
                "never unpickled"
            ) from err
        raise RecordingError(f"{path}: cannot read '{key}' ({err})") from err
    except Exception as err:
        raise RecordingError(f"{path}: cannot read '{key}': corrupted archive ({err})") from err


def _npz_number(path: Path, archive, key: str) -> float:
    value = _real_number(_npz_array(path, archive, key))
    if value is None:
        raise RecordingError(f"{path}: '{key}' must be a single real number")
    return value


def _load_wav(path: Path, channel, fs, rpm) -> Recording:
    try:
        rate, data = scipy.io.wavfile.read(path)
    except Exception as err:
        raise RecordingError(f"{path}: not a readable .wav file ({err})") from err
    index = _column_index(channel)
    if index is None:
        raise RecordingError(f"{path}: a .wav channel must be a column index, got {channel!r}")
    columns = 1 if data.ndim == 1 else data.shape[1]
    if not 0 <= index < columns:
        raise RecordingError(f"{path}: channel {index} out of range; the file has {columns}")
    samples = data if data.ndim == 1 else data[:, index]
    return Recording(
        signal=_full_scale(path, samples),
        fs=rate if fs is None else fs,
        rpm=rpm,
        channel=str(index),
        source=str(path),
        units="full scale",
    )


def _column_index(channel) -> int | None:
    """The .wav column a `channel` argument names (the default "DE" picks 0), or None."""
    if channel is None or channel == "DE":
        return 0
    if isinstance(channel, str):
        return int(channel) if channel.strip().isdigit() else None
    number = _real_number(channel)
    return int(number) if number is not None and number == int(number) else None


def _full_scale(path: Path, samples: np.ndarray) -> np.ndarray:
    """Integer PCM samples as a fraction of full scale; float samples unchanged."""
    kind, bits = samples.dtype.kind, 8 * samples.dtype.itemsize
    if kind == "f":
        return samples.astype(np.float64)
    if kind == "u":  # unsigned PCM (8-bit) is offset by half the range
        half = 2.0 ** (bits - 1)
        return (samples.astype(np.float64) - half) / half
    if kind == "i":  # scipy returns 24-bit PCM left-justified in int32, so this scale holds
        return samples.astype(np.float64) / 2.0 ** (bits - 1)
    raise RecordingError(f"{path}: unsupported .wav sample type {samples.dtype}")


def _load_text(path: Path, channel, fs, rpm) -> Recording:
    _single_channel(path, channel)
    if fs is None:
        raise RecordingError(
            f"{path}: a {path.suffix} recording does not store its sample rate: pass fs= (Hz)"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise RecordingError(f"{path}: not a UTF-8 text file ({err})") from err
    delimiter = "," if path.suffix.lower() == ".csv" else None
    lines = [
        line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")
    ]
    if lines and not _numeric_line(lines[0], delimiter):
        lines = lines[1:]  # a header line
    if not lines:
        raise RecordingError(f"{path}: no numeric data")
    try:
        table = np.loadtxt(lines, delimiter=delimiter, dtype=np.float64, ndmin=2)
    except Exception as err:
        raise RecordingError(f"{path}: unparsable numeric column ({err})") from err
    if table.shape[1] != 1:
        raise RecordingError(f"{path}: expected one numeric column, found {table.shape[1]}")
    return Recording(signal=table[:, 0], fs=fs, rpm=rpm, source=str(path))


def _numeric_line(line: str, delimiter: str | None) -> bool:
    try:
        for field in line.split(delimiter):
            float(field)
    except ValueError:
        return False
    return True


def _single_channel(path: Path, channel) -> None:
    if channel not in (None, "DE", 0, "0"):
        raise RecordingError(
            f"{path}: a {path.suffix} recording has one channel; channel={channel!r} does not apply"
        )


def _listed(names: list[str]) -> str:
    return ", ".join(names) if names else "none"


_LOADERS = {
    ".mat": _load_mat,
    ".npz": _load_npz,
    ".wav": _load_wav,
    ".csv": _load_text,
    ".txt": _load_text,
}
