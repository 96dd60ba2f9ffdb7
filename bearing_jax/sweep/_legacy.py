"""Reading the old store format, `bearing_jax.sweep/1`: a directory of `manifest.json`,
`configs.npy` and one `chunk_XXXXX.npz` per finished chunk (`chunk_size` consecutive
configurations each). `load_sweep` still reads it; `sweep` does not resume it."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ._errors import SweepStoreError
from ._features import FEATURES

LEGACY_FORMAT = "bearing_jax.sweep/1"
MANIFEST = "manifest.json"
CONFIGS = "configs.npy"
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)  # a chunk that won't load
_LINE_FEATURES = ("line_hz", "line_amplitude", "line_prominence_db")  # (n_harmonics,) each


def read_manifest(store: Path) -> dict | None:
    """The old store's manifest, or None where it has none (SweepStoreError if unreadable)."""
    path = store / MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepStoreError(f"{path}: not a readable sweep manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != LEGACY_FORMAT:
        raise SweepStoreError(
            f"{path}: store format {manifest.get('format')!r}, expected {LEGACY_FORMAT!r}"
        )
    return manifest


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
        raise SweepStoreError(f"{chunk}: damaged ({exc})") from None
    if not np.array_equal(index, np.arange(lo, hi)):
        raise SweepStoreError(f"{chunk}: holds other configurations than chunk {k}")
    return piece


def load_legacy(path: Path, manifest: dict, *, signals: bool, partial: bool) -> tuple:
    """The configurations and per-configuration arrays of an old store."""
    n, chunk_size = int(manifest["n_configs"]), int(manifest["chunk_size"])
    keep_signals = signals and bool(manifest["signals"])
    n_samples = max(1, round(float(manifest["duration"]) * float(manifest["fs"])))
    keys = FEATURES + (("signal",) if keep_signals else ())
    pieces, missing = [], []
    for k in range(int(manifest["n_chunks"])):
        lo, hi = k * chunk_size, min((k + 1) * chunk_size, n)
        chunk = path / f"chunk_{k:05d}.npz"
        if chunk.is_file():
            pieces.append(_read_chunk(chunk, k, lo, hi, keys))
            continue
        missing.append(k)
        n_h = int(manifest["n_harmonics"])
        pieces.append(_missing_piece(hi - lo, n_h, n_samples if keep_signals else None))
    if missing and not partial:
        raise SweepStoreError(
            f"store {os.fspath(path)!r} (old .npz format) is incomplete: {len(missing)} of "
            f"{manifest['n_chunks']} chunks missing; pass partial=True to read the rest"
        )
    configs = np.load(path / CONFIGS, allow_pickle=False)
    values = {key: np.concatenate([p[key] for p in pieces], axis=0) for key in keys}
    return configs, values
