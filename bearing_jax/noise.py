"""Sensor noise: white Gaussian noise added to a simulated measurement.

A simulation is noise-free; a real accelerometer channel is not (the healthy record 97 of the CWRU
bearing data center carries about 0.07 g rms of background; docs/model.md). `add_sensor_noise` adds
seeded white Gaussian noise, either at a signal-to-noise ratio relative to the signal's own rms or
at an absolute rms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._precision import float64_by_default


def _concrete(x) -> np.ndarray | None:
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x, dtype=float)


def _safe_sqrt(s: Array) -> Array:
    # Double where: a silent signal has a finite (zero) gradient, not 0/0.
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


@float64_by_default(strict=False)
def add_sensor_noise(
    signal: ArrayLike,
    *,
    snr_db: ArrayLike | None = None,
    rms: ArrayLike | None = None,
    seed: int | Array = 0,
) -> Array:
    """Add white Gaussian sensor noise to `signal`.

    Give exactly one of:

    - `snr_db`: signal-to-noise power ratio in dB, `10 log10(mean(signal**2) / noise_rms**2)`,
      relative to the signal's own rms (mean not removed), taken along the last axis;
    - `rms`: the noise rms in the signal's units (m/s^2 for an acceleration).

    Args:
        signal: the clean signal, samples along the last axis (any leading batch axes each get
            their own noise level when `snr_db` is used).
        snr_db: SNR in dB (may be traced).
        rms: absolute noise rms, >= 0 (may be traced).
        seed: an int seed (may be traced) or a `jax.random` key. The same seed gives the same noise.

    Returns:
        `signal + noise`, same shape, in a floating dtype. The noise is drawn as standard normal
        samples scaled to the target rms, so its sample rms differs from the target by about
        `1 / sqrt(2 n)` relative, for `n` samples.

    Jit-, vmap- and grad-safe: which of `snr_db` and `rms` is given is static (a Python
    choice); their values, the seed and the signal may be traced. Concrete values are checked
    here (ValueError naming the parameter); traced ones are not.
    """
    if (snr_db is None) == (rms is None):
        raise ValueError("give exactly one of snr_db (dB) and rms (signal units) for the noise")
    x = jnp.asarray(signal)
    x = x.astype(jnp.result_type(x.dtype, float))
    if snr_db is not None:
        v = _concrete(snr_db)
        if v is not None and not np.all(np.isfinite(v)):
            raise ValueError(f"snr_db must be a finite number of dB, got {snr_db!r}")
        signal_rms = _safe_sqrt(jnp.mean(jnp.square(x), axis=-1, keepdims=True))
        noise_rms = signal_rms * 10.0 ** (-jnp.asarray(snr_db, x.dtype) / 20.0)
    else:
        v = _concrete(rms)
        if v is not None and not np.all(np.isfinite(v) & (v >= 0)):
            raise ValueError(f"noise rms must be finite and non-negative, got {rms!r}")
        noise_rms = jnp.asarray(rms, x.dtype)
    if isinstance(seed, Array) and jnp.issubdtype(seed.dtype, jax.dtypes.prng_key):
        key = seed
    elif isinstance(seed, Array) and seed.dtype == jnp.uint32 and seed.shape == (2,):
        key = jax.random.wrap_key_data(seed)  # a legacy `jax.random.PRNGKey`
    else:
        key = jax.random.key(seed)
    return x + noise_rms * jax.random.normal(key, x.shape, x.dtype)
