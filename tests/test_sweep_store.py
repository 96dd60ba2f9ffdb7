"""The sweep store: a Zarr v3 group that xarray opens, one writer at a time (the lock), every
chunk verified on a resume (a damaged one is computed again), nothing written by a refused
sweep, and the old `.npz` format still read.

One tiny grid (2 widths x 2 depths x 2 speeds, 0.05 s at 8 kHz, chunks of 4: two blocks of
1 x 2 x 2) is run once per module; every other run here shares its compiled chunk.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import warnings

import numpy as np
import pytest
import xarray as xr
import zarr

from bearing_jax.sweep import (
    FEATURES,
    SweepStoreError,
    SweepStoreWarning,
    load_sweep,
    sweep,
)
from bearing_jax.sweep._features import MIN_FAULT_PERIODS, check_record, fault_hz
from bearing_jax.sweep._layout import Layout, block_shape
from bearing_jax.sweep._lock import LOCK_NAME

WIDTHS = [0.2e-3, 0.4e-3]  # m
DEPTHS = [1e-6, 5e-6]  # m
RPMS = [1730.0, 1797.0]
RUN = dict(duration=0.05, fs=8_000.0, chunk_size=4, signals=True)
N = 8


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted sweep, in memory and in a store."""
    in_memory = sweep("outer", WIDTHS, DEPTHS, RPMS, **RUN)
    store = tmp_path_factory.mktemp("sweep") / "store"
    return in_memory, sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN), store


def assert_bitwise_equal(a, b):
    for key in (*FEATURES, "signal", "widths", "depths", "rpms"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def chunk_files(store):
    """Every chunk file of the store's arrays (relative path: (size, inode, mtime))."""
    out = {}
    for root, _, files in os.walk(store):
        for name in files:
            path = os.path.join(root, name)
            if f"{os.sep}c{os.sep}" in path:
                st = os.stat(path)
                out[os.path.relpath(path, store)] = (st.st_size, st.st_ino, st.st_mtime_ns)
    return out


# ---------------------------------------------------------------------------------------------
# Layout
# ---------------------------------------------------------------------------------------------


def test_blocks_cover_the_grid_once():
    assert block_shape((2, 3, 2), 4) == (1, 2, 2)
    assert block_shape((11, 15, 4), 8) == (1, 2, 4)
    assert block_shape((3, 2, 2), 64) == (3, 2, 2)
    assert block_shape((7,), 4) == (4,)
    layout = Layout.of((2, 3, 5), 4)
    seen = np.concatenate([layout.indices(k) for k in range(layout.n_blocks)])
    np.testing.assert_array_equal(np.sort(seen), np.arange(30))
    assert max(layout.indices(k).size for k in range(layout.n_blocks)) <= 4


# ---------------------------------------------------------------------------------------------
# The Zarr group, read by xarray
# ---------------------------------------------------------------------------------------------


def test_store_equals_the_in_memory_sweep(reference):
    in_memory, stored, store = reference
    assert_bitwise_equal(stored, in_memory)
    assert_bitwise_equal(load_sweep(store), in_memory)
    assert load_sweep(store, signals=False).signal is None
    assert not (store / LOCK_NAME).exists()  # released


def test_xarray_opens_a_labelled_grid(reference):
    in_memory, _, store = reference
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # consolidated metadata: no fallback warning
        ds = xr.open_zarr(store)
    assert ds["line_amplitude"].dims == ("width", "depth", "rpm", "harmonic")
    assert ds["rms"].dims == ("width", "depth", "rpm")
    assert ds["signal"].dims == ("width", "depth", "rpm", "time")
    np.testing.assert_array_equal(ds["width"], WIDTHS)
    np.testing.assert_array_equal(ds["depth"], DEPTHS)
    np.testing.assert_array_equal(ds["rpm"], RPMS)
    np.testing.assert_array_equal(ds["harmonic"], [1, 2, 3])
    np.testing.assert_allclose(ds["time"], np.arange(400) / 8000.0)
    assert ds["width"].attrs["units"] == "m" and ds["depth"].attrs["units"] == "m"
    assert ds["rpm"].attrs["units"] == "rev/min" and ds["time"].attrs["units"] == "s"
    assert ds["rpm"].attrs["long_name"] == "shaft speed"
    assert ds["line_amplitude"].attrs["units"] == "m/s^2"
    for key in FEATURES:
        np.testing.assert_array_equal(
            ds[key].values, in_memory.gridded(getattr(in_memory, key)), err_msg=key
        )
    assert ds["finite"].dtype == bool
    # Labelled selection: the fault line at one width, depth and speed.
    one = ds["line_amplitude"].sel(width=0.4e-3, depth=5e-6, rpm=1730.0, harmonic=1)
    i = np.flatnonzero((in_memory.configs == [0.4e-3, 5e-6, 1730.0]).all(axis=1))[0]
    assert float(one) == in_memory.line_amplitude[i, 0]
    attrs = ds.attrs
    assert attrs["format"] == "bearing_jax.sweep/2" and attrs["fault"] == "outer"
    assert attrs["bearing"] == "6205" and attrs["duration"] == 0.05 and attrs["fs"] == 8000.0
    assert attrs["step_rpm"] == 1797.0 and attrs["n_harmonics"] == 3
    assert attrs["chunk_size"] == 4 and attrs["chunk_shape"] == [1, 2, 2]
    assert attrs["units"]["fs"] == "Hz" and attrs["dtype"] == "float64"
    assert {"configs_sha256", "params_sha256", "bearing_sha256", "version"} <= set(attrs)
    # One Zarr chunk per block, checksummed.
    array = zarr.open_group(store, mode="r")["rms"]
    assert array.chunks == (1, 2, 2)
    assert array.metadata.dimension_names == ("width", "depth", "rpm")
    assert any(type(c).__name__ == "Crc32cCodec" for c in array.metadata.codecs)


def test_xarray_opens_a_list_along_config(reference, tmp_path):
    in_memory, _, _ = reference
    rows = in_memory.configs[[0, 3, 5, 7]]
    store = tmp_path / "list"
    result = sweep("outer", *rows.T, grid=False, store=store, **RUN)
    for key in FEATURES:
        np.testing.assert_array_equal(
            getattr(result, key), getattr(in_memory, key)[[0, 3, 5, 7]], err_msg=key
        )
    ds = xr.open_zarr(store)
    assert ds["line_hz"].dims == ("config", "harmonic")
    assert ds["signal"].dims == ("config", "time")
    for name, column in zip(("width", "depth", "rpm"), rows.T, strict=True):
        assert ds[name].dims == ("config",) and name in ds.coords
        np.testing.assert_array_equal(ds[name], column)
    np.testing.assert_array_equal(ds["kurtosis"], result.kurtosis)


# ---------------------------------------------------------------------------------------------
# Resume: bit-exact, and every chunk verified
# ---------------------------------------------------------------------------------------------


class Killed(Exception):
    pass


def test_interrupted_sweep_resumes_bit_for_bit(reference, tmp_path):
    in_memory, _, _ = reference
    store = tmp_path / "store"

    def kill_after_first_chunk(fraction):
        raise Killed(fraction)

    with pytest.raises(Killed):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, progress=kill_after_first_chunk, **RUN)
    assert not (store / LOCK_NAME).exists()  # released on the way out
    with pytest.raises(SweepStoreError, match="incomplete: 1 of 2 chunks missing"):
        load_sweep(store)
    partial = load_sweep(store, partial=True)
    assert partial.finite.tolist() == [True] * 4 + [False] * 4
    assert np.isnan(partial.line_amplitude[4:]).all()
    first = chunk_files(store)
    # A write that a kill cut short leaves zarr's temporary file: removed on the next start.
    tmp = store / "rms" / "c" / "1" / "0" / f"0.{'ab' * 16}.partial"
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_bytes(b"half")

    seen = []
    resumed = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, progress=seen.append, **RUN)
    assert seen == [0.5, 1.0]
    again = chunk_files(store)
    assert all(again[name] == first[name] for name in first)  # the finished chunk is kept
    assert not list(store.rglob("*.partial"))
    assert_bitwise_equal(resumed, in_memory)


def flip_one_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "chunk",
    ["signal/c/1/0/0/0", "line_amplitude/c/1/0/0/0", "rms/c/1/0/0", "chunks_done/sha256/c/1/0"],
)
def test_damaged_chunk_is_computed_again(reference, tmp_path, chunk):
    """One byte flipped in one file of block 1 (its signals, a feature, its record)."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    flip_one_byte(store / chunk)
    with pytest.raises(SweepStoreError, match=r"damaged, first chunk 1 .*run the same sweep again"):
        load_sweep(store)
    with pytest.warns(SweepStoreWarning, match="chunk 1 .* is damaged .* computing it again"):
        resumed = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    assert_bitwise_equal(resumed, in_memory)
    assert_bitwise_equal(load_sweep(store), in_memory)


def test_data_that_disagree_with_their_record_are_computed_again(reference, tmp_path):
    """A chunk file that reads (its CRC holds) but is not what the record says."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    zarr.open_group(store, mode="r+")["rms"][0, 0, 0] = 1.0
    with pytest.raises(SweepStoreError, match="do not match its SHA-256 record"):
        load_sweep(store)
    with pytest.warns(SweepStoreWarning, match="chunk 0"):
        resumed = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    assert_bitwise_equal(resumed, in_memory)


def test_damaged_coordinates_are_repaired(reference, tmp_path):
    in_memory, _, _ = reference
    store = tmp_path / "store"
    sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    flip_one_byte(store / "width" / "c" / "0")
    with pytest.raises(SweepStoreError, match="coordinate arrays are damaged.*run the same sweep"):
        load_sweep(store)
    assert_bitwise_equal(sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN), in_memory)


def test_a_creation_cut_short_is_completed(reference, tmp_path):
    """A store whose metadata was never consolidated (killed while creating its arrays) is
    created again, the attributes kept."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    node = json.loads((store / "zarr.json").read_text())
    del node["consolidated_metadata"]
    (store / "zarr.json").write_text(json.dumps(node))
    shutil.rmtree(store / "rms")
    assert_bitwise_equal(sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN), in_memory)
    assert_bitwise_equal(load_sweep(store), in_memory)


# ---------------------------------------------------------------------------------------------
# The lock
# ---------------------------------------------------------------------------------------------


def write_lock(store, pid, host=None):
    store.mkdir(parents=True, exist_ok=True)
    holder = {"pid": pid, "host": host or socket.gethostname(), "since": "2000-01-01T00:00:00"}
    (store / LOCK_NAME).write_text(json.dumps({**holder, "token": "x"}))


def test_a_second_writer_is_refused_at_once(tmp_path):
    """A store locked by a running process: refused before anything is written."""
    store = tmp_path / "store"
    with subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]) as holder:
        try:
            write_lock(store, holder.pid)
            message = rf"pid {holder.pid} on host '{socket.gethostname()}', since 2000-01-01"
            with pytest.raises(SweepStoreError, match=message):
                sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
        finally:
            holder.kill()
    assert sorted(p.name for p in store.iterdir()) == [LOCK_NAME]  # nothing else written
    assert json.loads((store / LOCK_NAME).read_text())["pid"] == holder.pid  # left alone


def test_a_lock_held_on_another_host_is_refused(tmp_path):
    store = tmp_path / "store"
    write_lock(store, 1, host="elsewhere.example")
    with pytest.raises(SweepStoreError, match="another sweep .*'elsewhere.example'.* delete"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)


def test_a_stale_lock_is_taken_over(reference, tmp_path):
    """The lock of a killed sweep (same host, its pid gone) does not block the resume."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    write_lock(store, gone.pid)
    with pytest.warns(SweepStoreWarning, match=rf"took over the lock .*pid {gone.pid}"):
        result = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    assert_bitwise_equal(result, in_memory)
    assert not (store / LOCK_NAME).exists()


def test_an_unreadable_lock_is_refused(tmp_path):
    store = tmp_path / "store"
    store.mkdir()
    (store / LOCK_NAME).write_text("")
    with pytest.raises(SweepStoreError, match="unreadable lock file"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="process start times: Linux")
def test_a_lock_whose_pid_was_reused_is_stale(reference, tmp_path):
    """The pid runs again, but as a process started after the lock was taken."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    write_lock(store, os.getpid())
    holder = json.loads((store / LOCK_NAME).read_text())
    (store / LOCK_NAME).write_text(json.dumps({**holder, "start_ticks": 1}))
    with pytest.warns(SweepStoreWarning, match="took over the lock"):
        result = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    assert_bitwise_equal(result, in_memory)


# ---------------------------------------------------------------------------------------------
# Refusals write nothing
# ---------------------------------------------------------------------------------------------


def test_a_refused_sweep_leaves_no_store(reference, tmp_path):
    """The simulator's own checks (here fs above the solver rate) run before the store is
    created, so the corrected sweep then writes there."""
    in_memory, _, _ = reference
    store = tmp_path / "store"
    with pytest.raises(ValueError, match="above the solver rate"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **dict(RUN, fs=2e6))
    assert not store.exists()
    store.mkdir()
    with pytest.raises(ValueError, match="defect depth must be at most the ball radius"):
        sweep("outer", WIDTHS, [5e-3], RPMS, store=store, **RUN)
    assert not any(store.iterdir())
    assert_bitwise_equal(sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN), in_memory)


def test_a_directory_that_is_not_a_store_is_left_alone(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SweepStoreError, match=r"not empty \(notes.txt\) and is not a sweep store"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=tmp_path, **RUN)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    with pytest.raises(SweepStoreError, match="exists and is not a directory"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=tmp_path / "notes.txt", **RUN)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_store_of_another_sweep_is_refused(reference):
    _, _, store = reference
    with pytest.raises(SweepStoreError, match="different sweep .*step_deg: store 0.01, now 0.005"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, step_deg=0.005, **RUN)
    assert not (store / LOCK_NAME).exists()


# ---------------------------------------------------------------------------------------------
# Records too short, or sampled too slowly, for the features
# ---------------------------------------------------------------------------------------------


def test_too_short_a_duration_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"duration = 1e-09 s is too short.*duration >= 0.0484 s"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=tmp_path / "s", **dict(RUN, duration=1e-9))
    assert not (tmp_path / "s").exists()
    # The minimum quoted is enough; just below it is not.
    shortest = MIN_FAULT_PERIODS / float(fault_hz("outer", _geometry(), 1730.0))
    check_record("outer", _geometry(), RPMS, 0.0484, 8000.0, 3)
    with pytest.raises(ValueError, match="5 periods of the slowest fault frequency"):
        check_record("outer", _geometry(), RPMS, 0.99 * shortest, 8000.0, 3)
    # At a high rate the anti-aliasing filter's samples are the minimum.
    with pytest.raises(ValueError, match=r"49 samples at fs = 8000 Hz: give duration >= 0.006"):
        check_record("outer", _geometry(), [60_000.0], 0.005, 8000.0, 3)


def test_too_low_a_rate_for_the_harmonics_is_refused():
    with pytest.raises(ValueError, match=r"fs = 600 Hz is too low for 3 harmonic\(s\).*fs >= "):
        sweep("inner", WIDTHS, DEPTHS, RPMS, duration=0.1, fs=600.0)
    check_record("inner", _geometry(), RPMS, 0.1, 1200.0, 3)


def _geometry():
    import bearing_jax as bj

    return bj.bearing("6205")


# ---------------------------------------------------------------------------------------------
# The old .npz format
# ---------------------------------------------------------------------------------------------


def write_legacy_store(path, result, chunk_size=4):
    """A store as the `.npz` format wrote it."""
    path.mkdir()
    manifest = {
        "format": "bearing_jax.sweep/1", "fault": result.fault, "bearing": result.bearing,
        "duration": result.duration, "fs": result.fs, "step_deg": result.step_deg,
        "step_rpm": result.step_rpm, "n_harmonics": 3, "signals": True, "dtype": "float64",
        "chunk_size": chunk_size, "n_configs": result.n_configs,
        "n_chunks": -(-result.n_configs // chunk_size), "shape": list(result.shape),
        "grid": result.grid,
    }  # fmt: skip
    (path / "manifest.json").write_text(json.dumps(manifest))
    np.save(path / "configs.npy", result.configs)
    for k in range(manifest["n_chunks"]):
        lo, hi = k * chunk_size, min((k + 1) * chunk_size, result.n_configs)
        piece = {key: getattr(result, key)[lo:hi] for key in (*FEATURES, "signal")}
        np.savez(path / f"chunk_{k:05d}.npz", index=np.arange(lo, hi), **piece)


def test_old_format_is_read_and_not_resumed(reference, tmp_path):
    in_memory, _, _ = reference
    old = tmp_path / "old"
    write_legacy_store(old, in_memory)
    assert_bitwise_equal(load_sweep(old), in_memory)
    with pytest.raises(SweepStoreError, match="old .npz format .*load_sweep.*new directory"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=old, **RUN)
    names = ["chunk_00000.npz", "chunk_00001.npz", "configs.npy", "manifest.json"]
    assert sorted(p.name for p in old.iterdir()) == names  # untouched
