"""The sweep store: a Zarr v3 group with one array per feature, coordinate arrays, the run's
parameters as attributes and a checksum record per finished chunk (format: the package
docstring)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from pathlib import Path

import jax
import numpy as np
import zarr
from zarr.codecs import Crc32cCodec
from zarr.errors import ZarrUserWarning

from ._errors import SweepStoreError
from ._features import FEATURES
from ._grid import configurations
from ._layout import Layout
from ._legacy import MANIFEST
from ._lock import is_lock_file
from ._result import SweepResult

STORE_FORMAT = "bearing_jax.sweep/2"
GROUP_META = "zarr.json"
DONE = "chunks_done/sha256"  # (n_chunks, 32) uint8: each finished chunk's SHA-256, else zeros
GRID_DIMS = ("width", "depth", "rpm")
LIST_DIM = "config"
SIGNAL = "signal"
# zarr's LocalStore writes each file under `<name>.<32 hex>.partial` and renames it.
_PARTIAL = re.compile(r"\.[0-9a-f]{32}\.partial$")
_SHA_BYTES = 32

COORDINATES = {  # name: (units, long name)
    "width": ("m", "defect width"),
    "depth": ("m", "defect depth (extra radial clearance)"),
    "rpm": ("rev/min", "shaft speed"),
    "harmonic": ("1", "multiple of the fault frequency"),
    "time": ("s", "time from the first sample"),
}
VARIABLES = {  # name: (units, long name, trailing dimension)
    "fault_hz": ("Hz", "fault frequency (BPFO, BPFI or 2 BSF)", None),
    "line_hz": ("Hz", "refined frequency of the envelope line", "harmonic"),
    "line_amplitude": ("m/s^2", "envelope line amplitude (Hann, scalloping corrected)", "harmonic"),
    "line_prominence_db": ("dB", "envelope line over the local median", "harmonic"),
    "rms": ("m/s^2", "signal RMS", None),
    "kurtosis": ("1", "signal kurtosis (3 for Gaussian noise)", None),
    "crest_factor": ("1", "peak over RMS", None),
    "finite": (None, "the simulation stayed finite (features NaN where not)", None),
    SIGNAL: ("m/s^2", "simulated signal", "time"),
}
ATTRIBUTE_UNITS = {"duration": "s", "fs": "Hz", "step_deg": "deg", "step_rpm": "rev/min"}


def sha256_tree(tree) -> str:
    """SHA-256 of a pytree's structure and of every leaf's dtype, shape and bytes."""
    h = hashlib.sha256(str(jax.tree.structure(tree)).encode())
    for leaf in jax.tree.leaves(tree):
        a = np.asarray(leaf)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def n_samples(meta: dict) -> int:
    """Samples per signal (as `simulate` rounds them)."""
    return max(1, round(float(meta["duration"]) * float(meta["fs"])))


def stored_keys(meta: dict) -> tuple[str, ...]:
    return FEATURES + ((SIGNAL,) if meta["signals"] else ())


def _dims(meta: dict) -> tuple[str, ...]:
    return GRID_DIMS if meta["grid"] else (LIST_DIM,)


def _trailing(meta: dict, dim: str | None) -> tuple[int, ...]:
    sizes = {None: (), "harmonic": (int(meta["n_harmonics"]),), "time": (n_samples(meta),)}
    return sizes[dim]


def _attrs(units: str | None, long_name: str, **more) -> dict:
    return {"long_name": long_name, **({} if units is None else {"units": units}), **more}


def _coordinates(meta: dict, configs: np.ndarray) -> dict:
    """name: (dimension names, values, attributes) of every coordinate array."""
    if meta["grid"]:
        c = configs.reshape(tuple(meta["shape"]) + (3,))
        axes = (c[:, 0, 0, 0], c[0, :, 0, 1], c[0, 0, :, 2])
        out = {name: ((name,), axis) for name, axis in zip(GRID_DIMS, axes, strict=True)}
    else:
        out = {name: ((LIST_DIM,), configs[:, j]) for j, name in enumerate(GRID_DIMS)}
    out["harmonic"] = (("harmonic",), np.arange(1, int(meta["n_harmonics"]) + 1))
    if meta["signals"]:
        out["time"] = (("time",), np.arange(n_samples(meta)) / float(meta["fs"]))
    return {name: (dims, v, _attrs(*COORDINATES[name])) for name, (dims, v) in out.items()}


def _create(path: Path, meta: dict, configs: np.ndarray) -> None:
    """Write the group, its (empty) arrays and coordinates, and consolidate its metadata,
    which marks the creation as complete. Arrays there from an interrupted creation are
    replaced; nothing else in the directory is touched."""
    # A copy: zarr keeps the dict it is given as the group's attributes. An interrupted
    # creation left the same attributes (they were compared).
    group = zarr.open_group(path, mode="a", zarr_format=3, attributes=dict(meta))
    checked = dict(compressors=[Crc32cCodec()], config={"write_empty_chunks": True})
    shape, block, dims = tuple(meta["shape"]), tuple(meta["chunk_shape"]), _dims(meta)
    for key in stored_keys(meta):
        units, long_name, dim = VARIABLES[key]
        trailing = _trailing(meta, dim)
        dtype = {"finite": "bool", SIGNAL: "float32"}.get(key, meta["dtype"])
        extra = {} if meta["grid"] else {"coordinates": " ".join(GRID_DIMS)}
        group.create_array(
            key,
            shape=shape + trailing,
            chunks=block + trailing,
            dtype=dtype,
            fill_value=False if key == "finite" else np.nan,
            dimension_names=dims + ((dim,) if dim else ()),
            attributes=_attrs(units, long_name, **extra),
            overwrite=True,
            **checked,
        )
    _write_coordinates(group, meta, configs, create=True)
    n_chunks = int(meta["n_chunks"])
    group.require_group(DONE.split("/")[0]).create_array(
        DONE.split("/")[1],
        shape=(n_chunks, _SHA_BYTES),
        chunks=(1, _SHA_BYTES),
        dtype="uint8",
        fill_value=0,
        dimension_names=("chunk", "byte"),
        attributes={"long_name": "SHA-256 of each finished chunk's data (zeros: not done)"},
        overwrite=True,
        **checked,
    )
    with warnings.catch_warnings():
        # Consolidated metadata (read by xarray.open_zarr) is zarr-python's extension of v3;
        # the lock file and a CLI's plot beside the arrays are not Zarr nodes.
        warnings.simplefilter("ignore", ZarrUserWarning)
        zarr.consolidate_metadata(path)


def _write_coordinates(group: zarr.Group, meta: dict, configs: np.ndarray, *, create=False):
    for name, (dims, values, attrs) in _coordinates(meta, configs).items():
        if create:
            group.create_array(
                name,
                shape=values.shape,
                dtype=values.dtype,
                dimension_names=dims,
                attributes=attrs,
                overwrite=True,
                compressors=[Crc32cCodec()],
            )
        group[name][...] = values


def _configs_of(group: zarr.Group, meta: dict) -> np.ndarray:
    """The configurations from the coordinate arrays, checked against the SHA-256 in the
    attributes (SweepStoreError where they are damaged)."""
    try:
        axes = [np.asarray(group[name][...]) for name in GRID_DIMS]
    except Exception as exc:  # any failure to decode is damage
        raise SweepStoreError(f"its coordinate arrays are damaged ({exc})") from None
    configs, _ = configurations(*axes, grid=bool(meta["grid"]))
    if sha256_tree(configs) != meta["configs_sha256"]:
        raise SweepStoreError("its coordinate arrays do not match its configs_sha256")
    return configs


def read_attributes(path: Path) -> tuple[dict, bool] | None:
    """The store's attributes and whether its creation completed, None where `path` has no
    group (SweepStoreError where it is unreadable or not a sweep store)."""
    meta_path = path / GROUP_META
    if not meta_path.is_file():
        return None
    try:
        node = json.loads(meta_path.read_text())
        attrs = node.get("attributes", {})
        complete = node.get("consolidated_metadata") is not None
    except (OSError, ValueError, AttributeError) as exc:
        raise SweepStoreError(
            f"{os.fspath(meta_path)}: not a readable Zarr group ({exc})"
        ) from None
    if not isinstance(attrs, dict) or attrs.get("format") != STORE_FORMAT:
        found = attrs.get("format") if isinstance(attrs, dict) else None
        raise SweepStoreError(
            f"{os.fspath(path)!r} is a Zarr group but not a sweep store of this version "
            f"(format {found!r}, expected {STORE_FORMAT!r}); use another directory"
        )
    return attrs, complete


def legacy_refusal(path: Path) -> SweepStoreError:
    return SweepStoreError(
        f"store {os.fspath(path)!r} is a sweep store of the old .npz format "
        f"({MANIFEST}, configs.npy, chunk_XXXXX.npz); this version writes Zarr stores and "
        "cannot resume it: load it with load_sweep (which still reads it), and run the sweep "
        "into a new directory"
    )


def _block_sha(data: dict) -> np.ndarray:
    h = hashlib.sha256()
    for key in sorted(data):
        a = np.ascontiguousarray(data[key])
        h.update(key.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return np.frombuffer(h.digest(), np.uint8)


class Store:
    """An open sweep store: its attributes, layout and arrays."""

    def __init__(self, path: Path, meta: dict, *, writable: bool):
        self.path, self.meta = path, meta
        self.layout = Layout(tuple(meta["shape"]), tuple(meta["chunk_shape"]))
        self.keys = stored_keys(meta)
        mode = "r+" if writable else "r"
        try:
            self.group = zarr.open_group(path, mode=mode, zarr_format=3)
            self.arrays = {key: self.group[key] for key in self.keys}
            self.record = self.group[DONE]
        except Exception as exc:  # any failure to decode is damage
            raise SweepStoreError(
                f"store {os.fspath(path)!r}: its array metadata is damaged ({exc}); it cannot "
                "be repaired: run the sweep into a new directory"
            ) from None

    def configs(self) -> np.ndarray:
        try:
            return _configs_of(self.group, self.meta)
        except SweepStoreError as exc:
            raise SweepStoreError(
                f"store {os.fspath(self.path)!r}: {exc}; run the same sweep again to repair it"
            ) from None

    def describe(self, k: int) -> str:
        lo = ", ".join(f"{s.start}:{s.stop}" for s in self.layout.slices(k))
        return f"chunk {k} ([{lo}] of {'x'.join(map(str, self.layout.shape))})"

    def write(self, k: int, piece: dict) -> None:
        """Write block `k`'s per-configuration rows `piece`, then its checksum record."""
        slices, extent = self.layout.slices(k), self.layout.extent(k)
        data = {}
        for key, array in self.arrays.items():
            trailing = array.shape[len(extent) :]
            data[key] = np.asarray(piece[key], array.dtype).reshape(extent + trailing)
            array[slices] = data[key]
        self.record[k] = _block_sha(data)

    def check(self, k: int) -> tuple[dict | None, str | None]:
        """Block `k`'s data if it is finished and intact; else None and why not (None for a
        block never finished)."""
        try:
            record = np.asarray(self.record[k])
            if not record.any():
                return None, None
            slices = self.layout.slices(k)
            data = {key: np.asarray(array[slices]) for key, array in self.arrays.items()}
        except Exception as exc:  # any failure to decode (a checksum, a short file) is damage
            return None, f"unreadable: {exc}"
        if not np.array_equal(_block_sha(data), record):
            return None, "its data do not match its SHA-256 record"
        return data, None


def open_for_writing(path: Path, meta: dict, configs: np.ndarray) -> Store:
    """Create the store, or check that the one there is this sweep and repair its
    coordinates (SweepStoreError where it is another sweep, an old one or not a store)."""
    if path.exists() and not path.is_dir():
        raise SweepStoreError(f"store {os.fspath(path)!r} exists and is not a directory")
    found = read_attributes(path)
    if found is None:
        if (path / MANIFEST).is_file():
            raise legacy_refusal(path)
        others = sorted(p.name for p in path.iterdir() if not is_lock_file(p.name))
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            raise SweepStoreError(
                f"store {os.fspath(path)!r} is not empty ({shown}) and is not a sweep store: "
                "give a new or empty directory"
            )
        _create(path, meta, configs)
        return Store(path, meta, writable=True)
    old, complete = found
    differ = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
    if differ:
        details = "; ".join(f"{k}: store {old.get(k)!r}, now {meta.get(k)!r}" for k in differ)
        raise SweepStoreError(
            f"store {os.fspath(path)!r} holds a different sweep ({details}); resume it with "
            "the same arguments or use another directory"
        )
    if not complete:  # created up to a kill: no chunk can have been written yet
        _create(path, meta, configs)
    for tmp in path.rglob("*.partial"):  # left by a write that a kill cut short
        if _PARTIAL.search(tmp.name):
            tmp.unlink(missing_ok=True)
    store = Store(path, meta, writable=True)
    try:
        _configs_of(store.group, meta)
    except SweepStoreError:
        _write_coordinates(store.group, meta, configs)
    return store


def open_for_reading(path: Path) -> Store:
    found = read_attributes(path)
    if found is None:
        raise SweepStoreError(f"{os.fspath(path)!r} is not a sweep store (no {GROUP_META})")
    meta, complete = found
    if not complete:
        raise SweepStoreError(
            f"store {os.fspath(path)!r} was not fully created; run the same sweep again"
        )
    return Store(path, meta, writable=False)


def make_result(meta: dict, configs: np.ndarray, values: dict) -> SweepResult:
    """The `SweepResult` of per-configuration arrays `values` (configurations first)."""
    return SweepResult(
        fault=meta["fault"],
        bearing=meta["bearing"],
        shape=tuple(int(s) for s in meta["shape"]),
        grid=bool(meta["grid"]),
        duration=float(meta["duration"]),
        fs=float(meta["fs"]),
        step_deg=float(meta["step_deg"]),
        step_rpm=float(meta["step_rpm"]),
        widths=configs[:, 0],
        depths=configs[:, 1],
        rpms=configs[:, 2],
        signal=values.get(SIGNAL),
        **{key: values[key] for key in FEATURES},
    )


def load(path: Path, *, signals: bool, partial: bool) -> SweepResult:
    """Read and check every chunk of the store at `path` (see `load_sweep`)."""
    store = open_for_reading(path)
    configs = store.configs()
    keys = [k for k in store.keys if signals or k != SIGNAL]
    full = {}
    for key in keys:
        a = store.arrays[key]
        full[key] = np.full(a.shape, False if key == "finite" else np.nan, a.dtype)
    missing, damaged = [], []
    for k in range(store.layout.n_blocks):
        data, problem = store.check(k)
        if data is not None:
            for key in keys:
                full[key][store.layout.slices(k)] = data[key]
        elif problem is None:
            missing.append(k)
        else:
            damaged.append((k, problem))
    if damaged and not partial:
        k, problem = damaged[0]
        raise SweepStoreError(
            f"store {os.fspath(path)!r}: {len(damaged)} chunk(s) damaged, first {store.describe(k)}"
            f" ({problem}); run the same sweep again: it computes them anew"
        )
    if missing and not partial:
        shown = ", ".join(str(k) for k in missing[:10]) + (", ..." if len(missing) > 10 else "")
        raise SweepStoreError(
            f"store {os.fspath(path)!r} is incomplete: {len(missing)} of "
            f"{store.layout.n_blocks} chunks missing ({shown}); run the same sweep again to "
            "finish it, or pass partial=True"
        )
    n = configs.shape[0]
    values = {key: v.reshape((n,) + v.shape[len(store.layout.shape) :]) for key, v in full.items()}
    return make_result(store.meta, configs, values)
