"""`SweepResult`: the features of every configuration of a sweep."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jax.typing import ArrayLike


class SweepResult(eqx.Module):
    """Features of every configuration of a sweep (numpy arrays, configurations first).

    Configuration `i` is (`widths[i]`, `depths[i]`, `rpms[i]`). For a grid the configurations
    run in C order over (width, depth, speed), so `gridded(x)` reshapes a per-configuration
    array `x` to `shape + x.shape[1:]`, indexed `[width][depth][speed]`.

    Attributes:
        fault: "outer", "inner" or "ball".
        bearing: name of the geometry.
        shape: (n_widths, n_depths, n_rpms) for a grid, (n_configs,) for a list.
        grid: whether the configurations are a grid.
        duration: signal length (s). fs: sample rate (Hz).
        step_deg: solver step at `step_rpm` (deg). step_rpm: the sweep's fastest speed (rpm),
            which fixes the solver step (s) for every configuration.
        widths, depths: defect width and depth (m), shape (n_configs,).
        rpms: shaft speed (rev/min), shape (n_configs,).
        fault_hz: the fault frequency (BPFO, BPFI or 2 BSF, Hz), shape (n_configs,).
        line_hz: refined frequency (Hz) of the envelope-spectrum line at `k * fault_hz`,
            k = 1..n_harmonics, shape (n_configs, n_harmonics).
        line_amplitude: its amplitude (m/s^2; Hann-windowed envelope spectrum of the whole
            band, scalloping corrected), shape (n_configs, n_harmonics).
        line_prominence_db: its amplitude over the local median of the spectrum (dB).
        rms: signal RMS (m/s^2). kurtosis: signal kurtosis (-, 3 for Gaussian noise).
        crest_factor: peak over RMS (-).
        finite: whether the simulation stayed finite (features are NaN where not).
        signal: the signals (m/s^2, float32), shape (n_configs, n_samples), or None.
    """

    fault: str = eqx.field(static=True)
    bearing: str = eqx.field(static=True)
    shape: tuple[int, ...] = eqx.field(static=True)
    grid: bool = eqx.field(static=True)
    duration: float = eqx.field(static=True)
    fs: float = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    step_rpm: float = eqx.field(static=True)
    widths: np.ndarray
    depths: np.ndarray
    rpms: np.ndarray
    fault_hz: np.ndarray
    line_hz: np.ndarray
    line_amplitude: np.ndarray
    line_prominence_db: np.ndarray
    rms: np.ndarray
    kurtosis: np.ndarray
    crest_factor: np.ndarray
    finite: np.ndarray
    signal: np.ndarray | None = None

    @property
    def n_configs(self) -> int:
        return int(self.widths.shape[0])

    @property
    def n_harmonics(self) -> int:
        return int(self.line_amplitude.shape[1])

    @property
    def configs(self) -> np.ndarray:
        """The configurations, shape (n_configs, 3): width (m), depth (m), speed (rpm)."""
        return np.stack([self.widths, self.depths, self.rpms], axis=1)

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The grid's axes: widths (m), depths (m), speeds (rpm). Grids only."""
        if not self.grid:
            raise ValueError("axes: this sweep is a list of configurations, not a grid")
        w, d = self.widths.reshape(self.shape), self.depths.reshape(self.shape)
        return w[:, 0, 0], d[0, :, 0], self.rpms[: self.shape[2]]

    def gridded(self, values: ArrayLike) -> np.ndarray:
        """A per-configuration array reshaped to `shape + values.shape[1:]`."""
        values = np.asarray(values)
        if values.shape[:1] != (self.n_configs,):
            raise ValueError(
                f"gridded: expected {self.n_configs} configurations first, got {values.shape}"
            )
        return values.reshape(self.shape + values.shape[1:])
