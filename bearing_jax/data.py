"""Recording loaders: measured or simulated vibration signals as one checked `Recording`.

This layer stands alone (numpy, scipy.io and, for MATLAB v7.3 files, h5py): loading a file
never needs jax or the simulator. Supported files, chosen by extension:

- `.mat`, a CWRU Bearing Data Center record (variables `X<nnn>_DE_time`, `_FE_time`,
  `_BA_time`, `X<nnn>RPM`; signals in g; the sample rate comes from `CWRU_CATALOG`, since the
  files do not store it);
- `.mat` of any other layout, MATLAB v4-v7 (scipy.io) or v7.3 (HDF5, h5py: arrays are stored
  transposed and read back in MATLAB's shape; structs are groups). Struct fields are named
  "a.b". The signal is `variable=`, else the only numeric array of at least `MIN_SAMPLES`
  elements; the sample rate is `fs=`, `fs_variable=`, else the only variable named as in
  `FS_NAMES`; the speed is `rpm=`, `rpm_variable=` (rev/min), `shaft_hz_variable=` (Hz), else
  the only variable named as in `RPM_NAMES` or `SHAFT_HZ_NAMES`. Cells, text, logical, complex
  and object values are listed in messages, never read as signals;
- `.npz`, read with `allow_pickle=False`, so an untrusted file is never unpickled: the
  simulator's `signal`, `fs` (Hz), `rpm` and `units`, or any layout as for `.mat`;
- `.wav`: fs from the file, samples scaled to a fraction of full scale;
- `.csv` / `.txt`: numeric columns (optionally a header line), comma- or whitespace-separated;
  needs `fs=`.

`channel=` picks a CWRU channel ("DE", "FE", "BA"), a `.wav` channel (index), a CSV column
(index or header name), or a row or column of a 2-D array (the long axis is time). A source of
several channels without `channel=` is refused with the channels it holds (a CSV with one numeric
column among text ones gives that one).

A given `fs` or `rpm` overrides the file's or the catalog's; where it departs from it (any
departure of fs, more than `RPM_OVERRIDE_TOLERANCE` of rpm) the recording's `info["warnings"]`
says so. `info` also says which variable, and where fs and rpm, came from
(`Recording.describe`).

Every problem with a file (missing, empty, corrupted, truncated, declaring more than
`MAX_SAMPLES` elements, an ambiguous signal or channel, wrong shape, too short, non-finite,
all zero, constant, subnormal, bad fs or rpm) raises `RecordingError` naming the file and the
problem.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import struct
import types
import warnings as warnings_module
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import scipy.io.wavfile

__all__ = [
    "CWRU_CATALOG",
    "FS_NAMES",
    "MAX_SAMPLES",
    "MIN_SAMPLES",
    "RPM_NAMES",
    "RPM_OVERRIDE_TOLERANCE",
    "SHAFT_HZ_NAMES",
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
        channel: the channel read ("DE", "FE", "BA" for CWRU; the index for a `.wav` or a
            2-D array; the header name, else the index, for a CSV column); None for
            single-channel sources.
        source: the file path the recording came from ("" if built in memory).
        record: CWRU record number, or None.
        units: units of `signal`.
        info: catalog facts (for CWRU: fault, diameter_in, load_hp, location, bearing, ...);
            from `load_recording` also "variable" (the array read, or None), "fs_source" and
            "rpm_source" ("given", "variable NAME", "file header", "CWRU catalog (record N)";
            None where there is no rpm), "warnings" (given values that contradict the file)
            and, for a `.mat` or `.npz` of any layout, "numbers" (its single-number variables).

    The signal must hold at least `MIN_SAMPLES` finite samples, not all equal, whose largest
    magnitude is a normal float64 (a subnormal peak means the samples have lost precision).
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
        peak = float(np.max(np.abs(samples)))
        if peak == 0.0:
            raise RecordingError(f"{where}: signal is all zeros (a dead or unconnected channel?)")
        if peak < np.finfo(np.float64).tiny:
            raise RecordingError(
                f"{where}: signal is subnormal (largest magnitude {peak:.3g}, below "
                f"{np.finfo(np.float64).tiny:.3g}): its samples have lost precision; rescale the "
                "recording (check its units and sample type)"
            )
        if samples.min() == samples.max():
            raise RecordingError(
                f"{where}: signal is constant ({samples[0]:g} throughout): nothing to analyse"
            )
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

    @property
    def warnings(self) -> tuple[str, ...]:
        """Given values (fs, rpm) that depart from what the file or the catalog says."""
        return tuple(self.info.get("warnings", ()))

    def describe(self) -> dict[str, Any]:
        """Where the recording came from, in plain values: `{file, record, variable, channel,
        fs, fs_source, rpm, rpm_source, units, samples}`."""
        return {
            "file": self.source,
            "record": self.record,
            "variable": self.info.get("variable"),
            "channel": self.channel,
            "fs": self.fs,
            "fs_source": self.info.get("fs_source"),
            "rpm": self.rpm,
            "rpm_source": self.info.get("rpm_source"),
            "units": self.units,
            "samples": int(self.signal.size),
        }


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

MAX_SAMPLES = 2**28
"""Largest array read (elements, 2 GiB as float64): a file declaring more is refused unread."""

RPM_OVERRIDE_TOLERANCE = 0.02
"""A given rpm departing from the file's (or the catalog's) by more than this fraction is
reported in the recording's warnings; any departure of a given fs is."""

FS_NAMES = ("fs", "sr", "fs_hz", "sample_rate", "samplerate", "sampling_rate", "sample_rate_hz")
"""Variable names (the last part of a struct path, any case) read as the sample rate (Hz)."""

RPM_NAMES = ("rpm", "shaft_rpm", "speed_rpm")
"""Variable names read as the shaft speed (rev/min)."""

SHAFT_HZ_NAMES = ("shaft_hz", "shaft_rate_hz", "fr_hz")
"""Variable names read as the shaft rate (Hz, times 60 for rev/min)."""


def load_recording(
    path: str | os.PathLike[str],
    *,
    channel: str | int | None = None,
    variable: str | None = None,
    fs: float | None = None,
    rpm: float | None = None,
    fs_variable: str | None = None,
    rpm_variable: str | None = None,
    shaft_hz_variable: str | None = None,
) -> Recording:
    """Load one channel of a recording file as a checked `Recording`.

    Arguments:
        path: a `.mat` (MATLAB v4, v5/v7 or v7.3/HDF5; CWRU records or any layout), `.npz`,
            `.wav`, `.csv` or `.txt` file.
        channel: which channel: "DE" (drive end, the default), "FE" (fan end) or "BA" (base) of
            a CWRU record; the index of a `.wav` channel; the index or header name of a CSV
            column; the index along the short axis of a 2-D array (its long axis is time).
            None takes the only channel there is, and refuses a multi-channel source, listing
            what it holds.
        variable: the array holding the signal in a `.mat` or `.npz` file; struct fields as
            "a.b". None takes a CWRU record's channel, an `.npz` file's "signal", or else the
            only numeric array of at least `MIN_SAMPLES` elements.
        fs: sample rate (Hz), overriding the file's or the catalog's.
        rpm: shaft speed (rev/min), overriding the file's.
        fs_variable: the `.mat`/`.npz` variable holding the sample rate (Hz). None reads the
            only numeric variable named as in `FS_NAMES`, if there is one.
        rpm_variable: the variable holding the shaft speed (rev/min). None reads the only one
            named as in `RPM_NAMES` (or `SHAFT_HZ_NAMES`), or a CWRU record's X<nnn>RPM.
        shaft_hz_variable: the variable holding the shaft rate (Hz), instead of `rpm_variable`.

    For a CWRU `.mat` the record number comes from the file name, or, if the name holds none,
    from the file's single `X<nnn>_*_time` family. The arrays of that number are read (official
    files can hold another record's arrays too: 99.mat carries 98's). If the named number has no
    arrays but one other family is present (174.mat stores X173_*), that family is read.

    The recording's `info` says where things came from: "variable", "fs_source" and
    "rpm_source" (`Recording.describe`), and "warnings" lists each given fs or rpm that departs
    from what the file or the catalog says.

    Raises:
        RecordingError: the file is missing, empty, unreadable or not a usable recording; the
            channel, the variable or the sample rate cannot be told.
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
    request = _Request(channel, variable, fs, rpm, fs_variable, rpm_variable, shaft_hz_variable)
    if request.rpm_variable is not None and request.shaft_hz_variable is not None:
        raise RecordingError(f"{path}: pass rpm_variable or shaft_hz_variable, not both")
    try:
        return loader(path, request)
    except RecordingError:
        raise
    except MemoryError as err:
        raise RecordingError(f"{path}: too large to load ({err or 'out of memory'})") from err


@dataclasses.dataclass(frozen=True)
class _Request:
    """What the caller asked `load_recording` for."""

    channel: str | int | None
    variable: str | None
    fs: float | None
    rpm: float | None
    fs_variable: str | None
    rpm_variable: str | None
    shaft_hz_variable: str | None


_UNITS = {"fs": "Hz", "rpm": "rpm"}


def _warn_departure(
    warnings: list[str], quantity: str, given: float, stored: float, said_by: str
) -> None:
    """Add to `warnings` a given `quantity` ("fs" or "rpm") that departs from the one the file
    or the catalog gives (any departure for fs; more than `RPM_OVERRIDE_TOLERANCE` for rpm)."""
    given_number, stored_number = _real_number(given), _real_number(stored)
    if given_number is None or stored_number is None or not stored_number > 0:
        return  # a bad given value is refused by `Recording`
    tolerance = RPM_OVERRIDE_TOLERANCE if quantity == "rpm" else 1e-9
    if abs(given_number - stored_number) <= tolerance * stored_number:
        return
    unit = _UNITS[quantity]
    warnings.append(
        f"the given {quantity} {given_number:g} {unit} departs from the {stored_number:g} {unit} "
        f"{said_by} ({100 * (given_number / stored_number - 1):+.1f} %); the analysis uses "
        f"{given_number:g} {unit}"
    )


def _with_given(
    quantity: str,
    given: float | None,
    stored: float | None,
    source: str | None,
    said_by: str,
    warnings: list[str],
) -> tuple[float | None, str | None]:
    """The value to use and its source: the caller's if given (a departure from the stored
    value is added to `warnings`), else the stored one."""
    if given is None:
        return stored, source
    if stored is not None:
        _warn_departure(warnings, quantity, given, stored, said_by)
    return given, "given"


# ---------------------------------------------------------------------------------- .mat files

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    """Whether the file is HDF5 (MATLAB v7.3): the signature at 0, 512, 1024, ... bytes."""
    with open(path, "rb") as f:
        offset = 0
        while True:
            f.seek(offset)
            head = f.read(len(_HDF5_SIGNATURE))
            if len(head) < len(_HDF5_SIGNATURE):
                return False
            if head == _HDF5_SIGNATURE:
                return True
            offset = 512 if offset == 0 else 2 * offset


def _load_mat(path: Path, request: _Request) -> Recording:
    if _is_hdf5(path):
        return _load_hdf5(path, request)
    try:
        listing = scipy.io.whosmat(str(path))
    except NotImplementedError as err:  # a v7.3 header, but no HDF5 signature
        raise RecordingError(
            f"{path}: a MATLAB v7.3 header without HDF5 content: truncated or corrupted ({err})"
        ) from err
    except Exception as err:
        raise RecordingError(f"{path}: not a readable MATLAB .mat file ({err})") from err
    names = [entry[0] for entry in listing]
    signals, rpms = _cwru_variables(names)
    if signals and (request.variable is None or request.variable in signals.values()):
        return _load_cwru(path, request, names, signals, rpms)
    for name, shape, _ in listing:
        _check_size(path, name, shape)
    arrays, others = _v5_variables(path)
    return _from_variables(path, request, arrays, others, kind=".mat")


def _check_size(path: Path, name: str, shape) -> None:
    elements = math.prod(int(n) for n in shape)
    if elements > MAX_SAMPLES:
        raise RecordingError(
            f"{path}: {name} declares {_shape_text(shape)} = {elements} elements, more than "
            f"the {MAX_SAMPLES} read at most (corrupted, or split the recording)"
        )


def _v5_variables(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The numeric arrays of a MATLAB v4-v7 file by name (struct fields as "a.b") and a
    description of everything else. MATLAB files hold no pickles: cells and objects load as
    plain arrays of arrays, which are listed, never called."""
    try:
        content = scipy.io.loadmat(str(path), chars_as_strings=True)
    except Exception as err:
        raise RecordingError(f"{path}: cannot read: corrupted .mat file ({err})") from err
    arrays: dict[str, np.ndarray] = {}
    others: dict[str, str] = {}
    for name, value in content.items():
        if not name.startswith("__"):
            _walk_v5(name, value, arrays, others, 0)
    return arrays, others


_MAX_DEPTH = 8  # struct nesting followed


def _walk_v5(name: str, value, arrays: dict, others: dict, depth: int) -> None:
    if isinstance(value, scipy.io.matlab.MatlabOpaque | scipy.io.matlab.MatlabFunction):
        others[name] = "MATLAB object"
    elif isinstance(value, np.ndarray) and value.dtype.names:
        if value.size != 1 or depth >= _MAX_DEPTH:
            others[name] = f"{_shape_text(value.shape)} struct array"
            return
        element = value.reshape(-1)[0]
        for field in value.dtype.names:
            _walk_v5(f"{name}.{field}", element[field], arrays, others, depth + 1)
    elif isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        arrays[name] = value
    elif isinstance(value, np.ndarray):
        others[name] = f"{_shape_text(value.shape)} {_kind_text(value.dtype)}"
    else:
        others[name] = type(value).__name__


def _kind_text(dtype: np.dtype) -> str:
    return {"U": "text", "S": "text", "O": "cell", "b": "logical", "c": "complex"}.get(
        dtype.kind, str(dtype)
    )


def _load_hdf5(path: Path, request: _Request) -> Recording:
    """A MATLAB v7.3 (HDF5) file's recording: its numeric arrays in MATLAB's shape (HDF5 stores
    them transposed), struct fields (HDF5 groups) as "a.b", read only where used; cells
    (object references), links and data stored in other files are described, never
    followed."""
    import h5py

    found = _Found()
    try:
        with h5py.File(path, "r") as f:
            _walk_hdf5(path, f, "", found, 0)
            return _from_variables(path, request, found.arrays, found.others, kind=".mat (v7.3)")
    except (RecordingError, MemoryError):
        raise
    except Exception as err:
        raise RecordingError(f"{path}: cannot read: corrupted MATLAB v7.3 file ({err})") from err


class _Stored:
    """An HDF5 dataset standing for the array MATLAB saved (its transpose), read on use."""

    def __init__(self, dataset):
        self.dataset = dataset
        self.shape = tuple(dataset.shape[::-1])
        self.dtype = dataset.dtype
        self.size = int(dataset.size)

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.dataset[()], dtype=dtype).T


def _matlab_class(obj) -> str:
    value = obj.attrs.get("MATLAB_class", b"")
    return value.decode("ascii", "replace") if isinstance(value, bytes) else str(value)


_MAX_OBJECTS = 2_000  # HDF5 objects visited at most (hard links can make cycles)


@dataclasses.dataclass
class _Found:
    """What a walk through an HDF5 file has found: numeric arrays, descriptions of the rest,
    and the number of objects visited."""

    arrays: dict[str, _Stored] = dataclasses.field(default_factory=dict)
    others: dict[str, str] = dataclasses.field(default_factory=dict)
    visited: int = 0


def _walk_hdf5(path: Path, group, prefix: str, found: _Found, depth: int) -> None:
    import h5py

    for key in group:
        if key.startswith("#"):  # "#refs#", "#subsystem#": MATLAB's own storage
            continue
        found.visited += 1
        if found.visited > _MAX_OBJECTS:
            raise RecordingError(f"{path}: more than {_MAX_OBJECTS} HDF5 objects: not read")
        name = prefix + key
        if not isinstance(group.get(key, getlink=True), h5py.HardLink):
            found.others[name] = "link"  # soft and external links are not followed
            continue
        obj = group[key]
        matlab_class = _matlab_class(obj)
        if isinstance(obj, h5py.Group):
            if matlab_class in ("", "struct") and depth < _MAX_DEPTH and not _sparse(obj):
                _walk_hdf5(path, obj, name + ".", found, depth + 1)
            else:
                found.others[name] = matlab_class or "group"
        elif isinstance(obj, h5py.Dataset):
            if obj.external or obj.is_virtual:  # data in other files: never read
                found.others[name] = "data stored outside the file"
            elif (
                obj.dtype.kind not in "iuf"
                or matlab_class in ("char", "logical", "cell")
                or obj.attrs.get("MATLAB_empty", 0)
            ):
                shape = _shape_text(obj.shape[::-1])
                found.others[name] = f"{shape} {matlab_class or obj.dtype}"
            else:
                _check_size(path, name, obj.shape[::-1])
                found.arrays[name] = _Stored(obj)


def _sparse(group) -> bool:
    return "MATLAB_sparse" in group.attrs


def _cwru_variables(names: list[str]) -> tuple[dict[tuple[int, str], str], dict[int, str]]:
    """A .mat file's CWRU signal variables by (record, channel) and speed variables by
    record."""
    signals: dict[tuple[int, str], str] = {}
    rpms: dict[int, str] = {}
    for name in names:
        if match := _SIGNAL_VARIABLE.fullmatch(name):
            signals[(int(match[1]), match[2])] = name
        elif match := _RPM_VARIABLE.fullmatch(name):
            rpms[int(match[1])] = name
    return signals, rpms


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


def _load_cwru(path: Path, request: _Request, names, signals, rpms) -> Recording:
    if any(v is not None for v in (request.fs_variable, request.rpm_variable)) or (
        request.shaft_hz_variable is not None
    ):
        raise RecordingError(
            f"{path}: a CWRU record stores no sample-rate variable and its speed is X<nnn>RPM; "
            "pass fs= or rpm= instead"
        )
    named = cwru_record_number(path)
    if request.variable is not None:
        if request.channel is not None:
            raise RecordingError(f"{path}: pass variable= or channel=, not both")
        variable = request.variable
        number, channel = next(key for key, name in signals.items() if name == variable)
        holds_named = any(n == named for n, _ in signals)
        record = named if named in CWRU_CATALOG and not holds_named else number
    else:
        channel = "DE" if request.channel is None else request.channel
        if not isinstance(channel, str) or channel.upper() not in _MAT_CHANNELS:
            raise RecordingError(
                f"{path}: channel must be one of {', '.join(_MAT_CHANNELS)} for a CWRU .mat, "
                f"got {channel!r}"
            )
        channel = channel.upper()
        number, record = _mat_record(path, sorted({number for number, _ in signals}))
        variable = signals.get((number, channel))
        if variable is None:
            present = [ch for ch in _MAT_CHANNELS if (number, ch) in signals]
            raise RecordingError(
                f"{path}: record {record} has no {channel} channel; it holds "
                f"{', '.join(present)} (variables: {_listed(names)})"
            )
    wanted = [variable] + ([rpms[number]] if number in rpms else [])
    try:
        content = scipy.io.loadmat(str(path), variable_names=wanted)
        signal = content[variable]
    except Exception as err:
        raise RecordingError(
            f"{path}: cannot read {variable}: corrupted .mat file ({err})"
        ) from err

    entry = CWRU_CATALOG.get(record)
    warnings: list[str] = []
    file_rpm = None
    if number in rpms:
        file_rpm = _real_number(content[rpms[number]])
        if file_rpm is None and request.rpm is None:
            raise RecordingError(f"{path}: {rpms[number]} is not a single number; pass rpm=")
    if request.rpm is None:
        rpm, rpm_source = file_rpm, (f"variable {rpms[number]}" if file_rpm is not None else None)
    else:
        rpm, rpm_source = request.rpm, "given"
        if file_rpm is not None:
            _warn_departure(warnings, "rpm", rpm, file_rpm, f"the file's {rpms[number]} says")
        elif entry is not None:
            said = f"the CWRU catalog says for record {record} ({entry.load_hp} hp)"
            _warn_departure(warnings, "rpm", rpm, entry.rpm_nominal, said)
    if request.fs is not None:
        fs, fs_source = request.fs, "given"
        if entry is not None:
            said = f"the CWRU catalog says for record {record}"
            _warn_departure(warnings, "fs", fs, entry.fs, said)
    elif entry is not None:
        fs, fs_source = entry.fs, f"CWRU catalog (record {record})"
    else:
        raise RecordingError(
            f"{path}: record {record} is not in CWRU_CATALOG and the file does not store its "
            "sample rate: pass fs= (Hz)"
        )
    info: dict[str, Any] = {}
    if entry is not None:
        info = dataclasses.asdict(entry)
        del info["record"]
    info |= _provenance(variable, fs_source, rpm_source, warnings)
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


def _provenance(variable, fs_source, rpm_source, warnings) -> dict[str, Any]:
    return {
        "variable": variable,
        "fs_source": fs_source,
        "rpm_source": rpm_source,
        "warnings": list(warnings),
    }


# ------------------------------------------------------------ variables of any .mat or .npz


def _shape_text(shape) -> str:
    return "x".join(str(int(n)) for n in shape) if len(shape) else "scalar"


_MAX_LISTED = 24  # variables named in a message


def _describe_variables(arrays: dict[str, np.ndarray], others: dict[str, str]) -> str:
    """Every variable with its shape (and a single number's value), for error messages."""
    parts = []
    for name, array in arrays.items():
        text = f"{name} ({_shape_text(array.shape)} {array.dtype}"
        if array.size == 1:
            text += f" = {np.asarray(array).reshape(-1)[0]:g}"
        parts.append(text + ")")
    parts += [f"{name} ({what})" for name, what in others.items()]
    if len(parts) > _MAX_LISTED:
        parts = [*parts[:_MAX_LISTED], f"and {len(parts) - _MAX_LISTED} more"]
    return ", ".join(parts) if parts else "none"


def _signal_like(array: np.ndarray) -> bool:
    shape = [n for n in array.shape if n != 1]
    return len(shape) in (1, 2) and max(shape) >= MIN_SAMPLES


def _from_variables(
    path: Path,
    request: _Request,
    arrays: dict[str, np.ndarray],
    others: dict[str, str],
    *,
    kind: str,
    default: str | None = None,
    units: str = "unknown",
) -> Recording:
    """The recording in a file's variables (a .mat of any layout, an .npz archive)."""
    listing = _describe_variables(arrays, others)
    name = request.variable
    if name is None and default is not None and (default in arrays or default in others):
        name = default
    if name is None:
        candidates = [n for n, a in arrays.items() if _signal_like(a)]
        if len(candidates) != 1:
            found = "no" if not candidates else f"{len(candidates)}"
            raise RecordingError(
                f"{path}: {found} numeric arrays of at least {MIN_SAMPLES} samples, cannot "
                f"tell which holds the signal: pass variable= (variables: {listing})"
            )
        name = candidates[0]
    elif name not in arrays:
        what = f"is {others[name]}, not real numbers" if name in others else "not found"
        raise RecordingError(f"{path}: variable {name!r} {what} (variables: {listing})")
    signal, channel = _pick_channel(path, name, np.asarray(arrays[name]), request.channel)

    warnings: list[str] = []
    parent = name.rpartition(".")[0]
    stored_fs, fs_source = _named_number(
        path,
        arrays,
        request.fs_variable,
        FS_NAMES,
        parent,
        "sample rate",
        "fs_variable=",
        listing,
        given=request.fs,
    )
    fs, fs_source = _with_given(
        "fs", request.fs, stored_fs, fs_source, f"the file's {fs_source} says", warnings
    )
    if fs is None:
        raise RecordingError(
            f"{path}: no sample rate: the {kind} file has no variable named "
            f"{', '.join(FS_NAMES)}; pass fs= (Hz) or fs_variable= (variables: {listing})"
        )
    stored_rpm, rpm_source = _stored_rpm(path, arrays, request, parent, listing)
    rpm, rpm_source = _with_given(
        "rpm", request.rpm, stored_rpm, rpm_source, f"the file's {rpm_source} says", warnings
    )
    info = _provenance(name, fs_source, rpm_source, warnings)
    info["numbers"] = {
        n: float(np.asarray(a).reshape(-1)[0]) for n, a in arrays.items() if a.size == 1
    }
    return Recording(signal, fs, rpm, channel, str(path), units=units, info=info)


def _stored_rpm(path, arrays, request: _Request, parent: str, listing: str):
    """The shaft speed (rev/min) the variables store and its source; (None, None) if none."""
    option = "rpm_variable= or shaft_hz_variable="
    given = request.rpm
    if request.shaft_hz_variable is None:
        rpm, source = _named_number(
            path,
            arrays,
            request.rpm_variable,
            RPM_NAMES,
            parent,
            "shaft speed",
            option,
            listing,
            given=given,
        )
        if rpm is not None or request.rpm_variable is not None:
            return rpm, source
    hz, source = _named_number(
        path,
        arrays,
        request.shaft_hz_variable,
        SHAFT_HZ_NAMES,
        parent,
        "shaft rate",
        option,
        listing,
        given=given,
    )
    if hz is None:
        return None, None
    return 60.0 * hz, f"{source} (Hz x 60)"


def _named_number(
    path: Path,
    arrays: dict[str, np.ndarray],
    named: str | None,
    names: tuple[str, ...],
    parent: str,
    what: str,
    option: str,
    listing: str,
    *,
    given: float | None,
) -> tuple[float | None, str | None]:
    """A single number and its source: the variable `named`, else the only one whose last name
    part is one of `names` (any case; those in the signal's struct `parent` first); (None,
    None) if there is none, or if the search is unclear and a value is `given` anyway."""
    searched = named is None
    if searched:
        matches = [n for n in arrays if n.rpartition(".")[2].lower() in names]
        near = [n for n in matches if n.rpartition(".")[0] == parent]
        matches = near or matches
        if not matches:
            return None, None
        if len(matches) > 1:
            if given is not None:
                return None, None
            raise RecordingError(
                f"{path}: several {what} variables ({', '.join(matches)}): name one with {option}"
            )
        named = matches[0]
    elif named not in arrays:
        raise RecordingError(f"{path}: {what} variable {named!r} not found (variables: {listing})")
    value = _real_number(arrays[named]) if arrays[named].size == 1 else None
    if value is None:
        if searched and given is not None:
            return None, None
        raise RecordingError(
            f"{path}: {what} variable {named!r} must be a single real number, got "
            f"{_shape_text(arrays[named].shape)} {arrays[named].dtype}"
        )
    return value, f"variable {named}"


def _channel_index(channel) -> int | None:
    """The index a `channel` argument names (an int, or a string of digits), or None."""
    if isinstance(channel, str):
        return int(channel) if channel.strip().isdigit() else None
    number = _real_number(channel)
    return int(number) if number is not None and number == int(number) else None


def _pick_channel(
    path: Path, name: str, array: np.ndarray, channel
) -> tuple[np.ndarray, str | None]:
    """One channel of a 1-D or 2-D array (the long axis is time), as (samples, channel)."""
    squeezed = np.squeeze(array)
    if squeezed.ndim <= 1:
        if channel is not None and _channel_index(channel) != 0:
            raise RecordingError(
                f"{path}: {name} ({_shape_text(array.shape)}) is one channel; channel="
                f"{channel!r} does not apply"
            )
        return squeezed, None
    if squeezed.ndim > 2:
        raise RecordingError(
            f"{path}: {name} is {_shape_text(array.shape)}: a signal must be 1-D, or 2-D with "
            "one axis for the channels"
        )
    rows, cols = squeezed.shape
    if rows == cols:
        raise RecordingError(
            f"{path}: {name} is {rows}x{cols}: cannot tell the time axis of a square array"
        )
    axis = 1 if rows > cols else 0  # the channel axis, the shorter one
    count = squeezed.shape[axis]
    if channel is None:
        raise RecordingError(
            f"{path}: {name} ({_shape_text(squeezed.shape)}) holds {count} channels: pass "
            f"channel= an index 0-{count - 1}"
        )
    index = _channel_index(channel)
    if index is None or not 0 <= index < count:
        raise RecordingError(
            f"{path}: channel {channel!r} is not an index 0-{count - 1} of the {count} channels "
            f"of {name} ({_shape_text(squeezed.shape)})"
        )
    return np.take(squeezed, index, axis=axis), str(index)


def _text_only(path: Path, request: _Request) -> None:
    named = [
        option
        for option, value in (
            ("variable", request.variable),
            ("fs_variable", request.fs_variable),
            ("rpm_variable", request.rpm_variable),
            ("shaft_hz_variable", request.shaft_hz_variable),
        )
        if value is not None
    ]
    if named:
        raise RecordingError(
            f"{path}: a {path.suffix} file has no named variables; {', '.join(named)} applies "
            "to .mat and .npz files"
        )


# ---------------------------------------------------------------------------------- .npz files


def _load_npz(path: Path, request: _Request) -> Recording:
    try:
        # Recordings are untrusted: never unpickle (an object array is refused below).
        archive = np.load(path, allow_pickle=False)
    except Exception as err:
        raise RecordingError(f"{path}: not a readable .npz archive ({err})") from err
    if not hasattr(archive, "files"):
        raise RecordingError(f"{path}: holds a single .npy array, not an .npz archive")
    with archive:
        arrays: dict[str, np.ndarray] = {}
        others: dict[str, str] = {}
        units = "unknown"
        for key in archive.files:
            _check_npz_member(path, archive, key)
            array = _npz_array(path, archive, key)
            if key == "units":
                if array.dtype.kind not in "US" or array.size != 1:
                    raise RecordingError(f"{path}: 'units' must be one string")
                units = str(array.reshape(()))
            if array.dtype.kind in "iuf":
                arrays[key] = array
            else:
                others[key] = f"{_shape_text(array.shape)} {_kind_text(array.dtype)}"
    return _from_variables(
        path, request, arrays, others, kind=".npz", default="signal", units=units
    )


def _check_npz_member(path: Path, archive, key: str) -> None:
    """Refuse an array whose header declares more data than the archive holds, unread."""
    member = key + ".npy"
    try:
        info = archive.zip.getinfo(member)
        with archive.zip.open(member) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
            header = f.tell()
    except Exception as err:
        raise RecordingError(f"{path}: cannot read '{key}': corrupted archive ({err})") from err
    _check_size(path, repr(key), shape)
    needed = math.prod(shape) * dtype.itemsize
    if dtype.kind != "O" and needed > info.file_size - header:
        raise RecordingError(
            f"{path}: '{key}' declares {_shape_text(shape)} {dtype} ({needed} bytes) but the "
            f"archive holds {info.file_size - header}: truncated or corrupted"
        )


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


# ---------------------------------------------------------------------------------- .wav files

_WAV_TRUNCATED = ("prematurely", "Incomplete chunk")


def _load_wav(path: Path, request: _Request) -> Recording:
    _text_only(path, request)
    try:
        with warnings_module.catch_warnings(record=True) as caught:
            warnings_module.simplefilter("always")
            rate, data = scipy.io.wavfile.read(path)
    except Exception as err:
        raise RecordingError(f"{path}: not a readable .wav file ({err})") from err
    for warning in caught:
        if any(text in str(warning.message) for text in _WAV_TRUNCATED):
            raise RecordingError(f"{path}: truncated .wav file ({warning.message})")
    declared, held = _wav_data_bytes(path)
    if declared > held:
        raise RecordingError(
            f"{path}: truncated .wav file: its data chunk declares {declared} bytes, the file "
            f"holds {held}"
        )
    columns = 1 if data.ndim == 1 else data.shape[1]
    if request.channel is None:
        if columns != 1:
            raise RecordingError(
                f"{path}: the .wav file holds {columns} channels: pass channel= an index "
                f"0-{columns - 1}"
            )
        index = 0
    else:
        index = _channel_index(request.channel)
        if index is None or not 0 <= index < columns:
            raise RecordingError(
                f"{path}: channel {request.channel!r} is not an index 0-{columns - 1} of the "
                f"file's {columns} channel{'s' if columns > 1 else ''}"
            )
    samples = data if data.ndim == 1 else data[:, index]
    warnings: list[str] = []
    fs, fs_source = _with_given(
        "fs", request.fs, float(rate), "file header", "the file's header says", warnings
    )
    return Recording(
        signal=_full_scale(path, samples),
        fs=fs,
        rpm=request.rpm,
        channel=str(index),
        source=str(path),
        units="full scale",
        info=_provenance(None, fs_source, "given" if request.rpm is not None else None, warnings),
    )


_RF64_SIZE = 0xFFFFFFFF  # an RF64 chunk size, whose real value sits in the ds64 chunk


def _wav_data_bytes(path: Path) -> tuple[int, int]:
    """The size its data chunk declares and the bytes the file holds after that chunk's
    header ((0, 0) where the RIFF chunks cannot be walked: the reader has judged the file)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(4)
        order = ">" if head == b"RIFX" else "<"
        offset = 12
        while offset + 8 <= size:
            f.seek(offset)
            chunk, length = struct.unpack(order + "4sI", f.read(8))
            if chunk == b"data":
                if length == _RF64_SIZE:
                    return 0, 0
                return length, size - offset - 8
            offset += 8 + length + (length & 1)
    return 0, 0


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


# ------------------------------------------------------------------------------ .csv and .txt


def _load_text(path: Path, request: _Request) -> Recording:
    _text_only(path, request)
    if request.fs is None:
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
    header = None
    if lines and not _numeric_line(lines[0], delimiter):
        header = [field.strip().strip('"') for field in lines[0].split(delimiter)]
        lines = lines[1:]
    if not lines:
        raise RecordingError(f"{path}: no numeric data")
    fields = lines[0].split(delimiter)
    names = header if header is not None and len(header) == len(fields) else None
    labels = names or [str(i) for i in range(len(fields))]
    column = _text_column(path, request.channel, fields, names, delimiter)
    try:
        table = np.loadtxt(lines, delimiter=delimiter, dtype=np.float64, ndmin=2, usecols=[column])
    except Exception as err:
        raise RecordingError(
            f"{path}: unparsable numeric column {labels[column]!r} ({err})"
        ) from err
    channel = None if len(fields) == 1 else labels[column]
    return Recording(
        signal=table[:, 0],
        fs=request.fs,
        rpm=request.rpm,
        channel=channel,
        source=str(path),
        info=_provenance(None, "given", "given" if request.rpm is not None else None, []),
    )


def _text_column(path: Path, channel, fields: list[str], names, delimiter) -> int:
    """The column a CSV/text recording's `channel` names (an index or a header name)."""
    count = len(fields)
    shown = ", ".join(f"{i} {names[i]!r}" if names else str(i) for i in range(count))
    if channel is None:
        if count == 1:
            return 0
        numeric = [i for i, field in enumerate(fields) if _numeric_line(field, delimiter)]
        if len(numeric) == 1:
            return numeric[0]
        raise RecordingError(
            f"{path}: {count} columns ({shown}): pass channel= a column index or header name"
        )
    if names is not None and isinstance(channel, str) and channel.strip() in names:
        return names.index(channel.strip())
    index = _channel_index(channel)
    if index is None or not 0 <= index < count:
        raise RecordingError(
            f"{path}: channel {channel!r} is neither a column index 0-{count - 1} nor a header "
            f"name; the file has {count} column{'s' if count > 1 else ''} ({shown})"
        )
    return index


def _numeric_line(line: str, delimiter: str | None) -> bool:
    try:
        for field in line.split(delimiter):
            float(field)
    except ValueError:
        return False
    return True


def _listed(names: list[str]) -> str:
    return ", ".join(names) if names else "none"


_LOADERS = {
    ".mat": _load_mat,
    ".npz": _load_npz,
    ".wav": _load_wav,
    ".csv": _load_text,
    ".txt": _load_text,
}
