"""The sweep store: a manifest, the configurations and one `.npz` file per finished chunk,
each written atomically (format: the package docstring)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import zipfile
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from ._features import FEATURES
from ._result import SweepResult

STORE_FORMAT = "bearing_jax.sweep/1"
MANIFEST = "manifest.json"
CONFIGS = "configs.npy"
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)  # a chunk that won't load
_CHUNK_RE = re.compile(r"^chunk_(\d{5,})\.npz$")
_LINE_FEATURES = ("line_hz", "line_amplitude", "line_prominence_db")  # (n_harmonics,) each


class SweepStoreError(ValueError):
    """A sweep store that does not match the sweep asked for, or is incomplete or damaged."""


def sha256_tree(tree) -> str:
    """SHA-256 of a pytree's structure and of every leaf's dtype, shape and bytes."""
    h = hashlib.sha256(str(jax.tree.structure(tree)).encode())
    for leaf in jax.tree.leaves(tree):
        a = np.asarray(leaf)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def chunk_path(store: Path, k: int) -> Path:
    return store / f"chunk_{k:05d}.npz"


def chunk_bounds(k: int, chunk_size: int, n: int) -> tuple[int, int]:
    """The configurations `lo:hi` of chunk `k`."""
    return k * chunk_size, min((k + 1) * chunk_size, n)


def write_atomic(path: Path, write: Callable) -> None:
    """Write through `write(file)` to a temporary name, fsync, then rename over `path`."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass  # not every platform can fsync a directory


def write_chunk(store: Path, k: int, piece: dict) -> None:
    write_atomic(chunk_path(store, k), lambda f: np.savez(f, **piece))


def read_manifest(store: Path) -> dict | None:
    """The store's manifest, or None where it has none (SweepStoreError if unreadable)."""
    path = store / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepStoreError(f"{path}: not a readable sweep manifest ({exc})") from None


def open_store(store: Path, manifest: dict, configs: np.ndarray) -> None:
    """Create the store, or check that the one there is this sweep (else SweepStoreError)."""
    if store.exists() and not store.is_dir():
        raise SweepStoreError(f"store {os.fspath(store)!r} exists and is not a directory")
    store.mkdir(parents=True, exist_ok=True)
    old = read_manifest(store)
    if old is None:
        if any(_CHUNK_RE.match(p.name) for p in store.iterdir()):
            raise SweepStoreError(
                f"store {os.fspath(store)!r} holds chunk files but no {MANIFEST}: "
                "not a sweep store, or a damaged one; use an empty directory"
            )
        write_atomic(store / CONFIGS, lambda f: np.save(f, configs, allow_pickle=False))
        text = json.dumps(manifest, indent=2, sort_keys=True)
        write_atomic(store / MANIFEST, lambda f: f.write(text.encode()))
        return
    differ = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
    if differ:
        details = "; ".join(f"{k}: store {old.get(k)!r}, now {manifest.get(k)!r}" for k in differ)
        raise SweepStoreError(
            f"store {os.fspath(store)!r} holds a different sweep ({details}); resume it with "
            "the same arguments or use another directory"
        )
    for tmp in store.glob(".chunk_*.tmp"):  # left by a killed writer
        tmp.unlink(missing_ok=True)


def chunks_done(store: Path, manifest: dict) -> np.ndarray:
    """Which chunks of the store are complete, each holding exactly its configurations (a
    damaged one counts as not done: it is computed again and replaced)."""
    n, chunk_size = int(manifest["n_configs"]), int(manifest["chunk_size"])
    done = np.zeros(int(manifest["n_chunks"]), dtype=bool)
    for k in range(done.size):
        path = chunk_path(store, k)
        if not path.is_file():
            continue
        lo, hi = chunk_bounds(k, chunk_size, n)
        try:
            with np.load(path, allow_pickle=False) as z:
                done[k] = np.array_equal(z["index"], np.arange(lo, hi)) and all(
                    key in z.files for key in FEATURES
                )
        except _DAMAGED:
            done[k] = False
    return done


def _missing_piece(m: int, n_harmonics: int, n_samples: int | None) -> dict:
    """NaN features (and signals) of `m` configurations whose chunk is not on disk."""
    nan1, nan2 = np.full(m, np.nan), np.full((m, n_harmonics), np.nan)
    piece = {key: (nan2 if key in _LINE_FEATURES else nan1) for key in FEATURES}
    piece["finite"] = np.zeros(m, dtype=bool)
    if n_samples is not None:
        piece["signal"] = np.full((m, n_samples), np.nan, np.float32)
    return piece


def _read_chunk(chunk: Path, k: int, lo: int, hi: int, keys: tuple[str, ...]) -> dict:
    try:
        with np.load(chunk, allow_pickle=False) as z:
            index = z["index"]
            piece = {key: z[key] for key in keys}
    except _DAMAGED as exc:
        raise SweepStoreError(
            f"{chunk}: damaged ({exc}); run the same sweep again to compute it anew"
        ) from None
    if not np.array_equal(index, np.arange(lo, hi)):
        raise SweepStoreError(f"{chunk}: holds other configurations than chunk {k}")
    return piece


def read_pieces(path: Path, manifest: dict, *, signals: bool, partial: bool) -> list[dict]:
    """Every chunk's features (and signals), in order; missing chunks are NaN with `partial`,
    else a SweepStoreError."""
    n, chunk_size = int(manifest["n_configs"]), int(manifest["chunk_size"])
    keep_signals = signals and bool(manifest["signals"])
    n_samples = max(1, round(float(manifest["duration"]) * float(manifest["fs"])))
    keys = FEATURES + (("signal",) if keep_signals else ())
    pieces, missing = [], []
    for k in range(int(manifest["n_chunks"])):
        lo, hi = chunk_bounds(k, chunk_size, n)
        chunk = chunk_path(path, k)
        if chunk.is_file():
            pieces.append(_read_chunk(chunk, k, lo, hi, keys))
            continue
        missing.append(k)
        if partial:
            n_h = int(manifest["n_harmonics"])
            pieces.append(_missing_piece(hi - lo, n_h, n_samples if keep_signals else None))
    if missing and not partial:
        shown = ", ".join(str(k) for k in missing[:10]) + (", ..." if len(missing) > 10 else "")
        raise SweepStoreError(
            f"store {os.fspath(path)!r} is incomplete: {len(missing)} of "
            f"{manifest['n_chunks']} chunks missing ({shown}); run the same sweep again to "
            "finish it, or pass partial=True"
        )
    return pieces


def assemble(manifest: dict, configs: np.ndarray, pieces: list[dict]) -> SweepResult:
    """The `SweepResult` of the chunks' features `pieces`, in order."""

    def cat(key):
        return np.concatenate([p[key] for p in pieces], axis=0)

    signal = cat("signal") if pieces and "signal" in pieces[0] else None
    return SweepResult(
        fault=manifest["fault"],
        bearing=manifest["bearing"],
        shape=tuple(int(s) for s in manifest["shape"]),
        grid=bool(manifest["grid"]),
        duration=float(manifest["duration"]),
        fs=float(manifest["fs"]),
        step_deg=float(manifest["step_deg"]),
        step_rpm=float(manifest["step_rpm"]),
        widths=configs[:, 0],
        depths=configs[:, 1],
        rpms=configs[:, 2],
        signal=signal,
        **{key: cat(key) for key in FEATURES},
    )
