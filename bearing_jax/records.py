"""One simulation as a file: the `.npz` record `bearing-jax simulate` writes.

The record holds plain numpy arrays and scalars only (it loads with `allow_pickle=False`, and
`bearing_jax.data.load_recording` reads it back): `signal` (m/s^2, with sensor noise if asked),
`accel_x`, `accel_y` (m/s^2, noise-free), `fs` (Hz), `rpm`, `duration` (s), `fault` ("none",
"outer", "inner", "ball"), `width_m`, `depth_m` (m; 0 for "none"), `bearing` (the geometry's
name) with `balls`, `ball_diameter_m`, `pitch_diameter_m` and `contact_angle_rad`, `step_deg`,
`noise_snr_db` (dB) and `noise_rms` (m/s^2) as requested (NaN when not), `seed` (of the noise)
and `version`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .defects import AbstractDefect, NoDefect, defect_type
from .geometry import BearingGeometry
from .geometry import bearing as _geometry

__all__ = ["NO_NOISE", "SensorNoise", "make_defect", "save_record", "simulate_record"]


class SensorNoise(NamedTuple):
    """White sensor noise to add (`add_sensor_noise`): at `snr_db` (dB) or of `rms` (m/s^2),
    at most one of them, drawn from `seed`."""

    snr_db: float | None = None
    rms: float | None = None
    seed: int = 0


NO_NOISE = SensorNoise()


def make_defect(fault: str, width: float, depth: float) -> AbstractDefect:
    """The defect of a fault name ("none", "outer", "inner", "ball") with that width and
    depth (m); a healthy bearing ignores both."""
    cls = defect_type(fault)
    return NoDefect() if cls is NoDefect else cls(width, depth)


def simulate_record(
    defect: AbstractDefect,
    *,
    rpm: float,
    duration: float,
    fs: float,
    bearing: str | BearingGeometry,
    step_deg: float,
    noise: SensorNoise = NO_NOISE,
    progress: Callable[[float], None] | None = None,
) -> tuple[dict, np.ndarray]:
    """Simulate `defect` and add `noise`: the record (module docstring) and the noise-free
    signal.

    `progress` is passed to `simulate`; every call it gets has arrived when this returns.
    """
    import jax

    from . import __version__
    from .noise import add_sensor_noise
    from .simulate import simulate

    geometry = _geometry(bearing)
    sim = simulate(
        defect,
        rpm=rpm,
        duration=duration,
        fs=fs,
        step_deg=step_deg,
        bearing=geometry,
        progress=progress,
    )
    clean = np.asarray(sim.signal)  # blocks until the run is done
    if progress is not None:
        jax.effects_barrier()  # and every progress callback has been delivered
    signal = clean
    if noise.snr_db is not None or noise.rms is not None:
        signal = np.asarray(
            add_sensor_noise(clean, snr_db=noise.snr_db, rms=noise.rms, seed=noise.seed)
        )

    def optional(value: float | None) -> np.float64:
        return np.float64(math.nan if value is None else value)

    record = {
        "signal": signal,
        "accel_x": np.asarray(sim.accel_x),
        "accel_y": np.asarray(sim.accel_y),
        "fs": np.float64(fs),
        "rpm": np.float64(rpm),
        "duration": np.float64(duration),
        "fault": np.str_(defect_type(defect).fault),
        "width_m": np.float64(defect.width),
        "depth_m": np.float64(defect.depth),
        "bearing": np.str_(geometry.name),
        "balls": np.int64(geometry.n_balls),
        "ball_diameter_m": np.float64(geometry.ball_diameter),
        "pitch_diameter_m": np.float64(geometry.pitch_diameter),
        "contact_angle_rad": np.float64(geometry.contact_angle),
        "step_deg": np.float64(step_deg),
        "noise_snr_db": optional(noise.snr_db),
        "noise_rms": optional(noise.rms),
        "seed": np.int64(noise.seed),
        "version": np.str_(__version__),
    }
    return record, clean


def save_record(path: str | Path, record: dict) -> Path:
    """Write the record to exactly `path` (np.savez would append .npz to other names)."""
    path = Path(path)
    with open(path, "wb") as f:
        np.savez(f, **record)
    return path
