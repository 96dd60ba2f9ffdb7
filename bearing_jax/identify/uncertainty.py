"""How well the fit determines its estimate: standard deviations, box edges.

Two estimates of the std, chosen by an object on `IdentifyOptions.std`:

- `LaplaceStd` (the default): the Gauss-Newton covariance s^2 (J^T J)^-1 at the optimum, s^2
  the residual variance per degree of freedom (so a misfit widens it). It assumes residuals
  linear in the parameters and features unbiased by noise; at 10 and 3 dB the fits' d_r errors
  are often several times it (identify/README.md, `coverage`).
- `BootstrapStd`: a parametric bootstrap. The model at the estimate is simulated for the
  recording's whole length, scaled by the fitted gain, and `draws` times given fresh
  white noise at the fitted noise level; each draw's features are read as the recording's, and
  one Gauss-Newton step from the estimate (the model's Jacobian there, computed once) says
  where the fit of that draw would land. The rms offset of those landings from the estimate
  carries the features' noise bias and the scatter the noise causes at that noise level; the
  reported std is the larger of it and the Laplace one (which carries the misfit), and inf
  where the Laplace one is.
"""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np

from ..defects import defect_type
from ..simulate import simulate
from .parameters import Bounds, to_physical
from .transfer_path import apply_path

# J^T J's eigen-directions with an eigenvalue below this fraction of the largest carry no
# curvature: the loss does not determine them.
DETERMINED_EIGENVALUE = 1e-10
# A parameter with a larger share (eigenvector component) in an undetermined direction is
# undetermined itself.
UNDETERMINED_SHARE = 1e-3
# An estimate within this fraction of its box's log range of either edge sits on the edge.
EDGE_FRACTION = 0.01


def laplace_std(J: np.ndarray, r: np.ndarray, u: np.ndarray, bounds: Bounds) -> tuple[float, float]:
    """Laplace standard deviations of width and depth (m), from J^T J at the optimum.

    J^T J is inverted on its well-determined eigen-directions only: a parameter that moves the
    loss along a direction with no curvature (d_r beyond the ball's reach, say) is reported
    as inf, while one that lies in the determined directions keeps a finite std.
    """
    m, n = J.shape
    # The residuals are already divided by their expected errors (with the group weights
    # spread over the entries), so sum(r^2) per degree of freedom is the misfit variance;
    # never below 1 / m, the variance of a fit to within the expected errors.
    s2 = max(float(np.sum(r**2)) / max(m - n, 1), 1.0 / m)
    jtj = J.T @ J
    if not np.all(np.isfinite(jtj)):
        return math.inf, math.inf
    eigval, eigvec = np.linalg.eigh(jtj)
    determined = eigval > DETERMINED_EIGENVALUE * max(float(eigval.max()), 1e-300)
    cov = (eigvec[:, determined] / eigval[determined]) @ eigvec[:, determined].T * s2
    undetermined = np.any(np.abs(eigvec[:, ~determined]) > UNDETERMINED_SHARE, axis=1)
    dp = dphysical_du(u, bounds)[:, 1]
    out = []
    for i in range(2):
        var = cov[i, i]
        out.append(math.inf if undetermined[i] or var < 0 else float(math.sqrt(var) * dp[i]))
    return out[0], out[1]


def at_bound(u: np.ndarray) -> tuple[bool, bool]:
    """Whether the width and the depth of unconstrained estimate `u` sit on their box's edge."""
    # u maps to the box through a sigmoid of the log range (`parameters.to_physical`).
    s = 1.0 / (1.0 + np.exp(-np.asarray(u[:2], dtype=float)))
    edge = (s < EDGE_FRACTION) | (s > 1.0 - EDGE_FRACTION)
    return bool(edge[0]), bool(edge[1])


class LaplaceStd(eqx.Module):
    """The std from the curvature at the optimum alone (`laplace_std`): no extra cost."""

    name = "laplace"


class BootstrapStd(eqx.Module):
    """The parametric bootstrap std (module docstring), never below the Laplace one.

    Attributes:
        draws: noise draws read (each costs a feature read-out of the recording's length and
            one Gauss-Newton step, no solver run; the model's recording is one forward run).
        seed: the first draw's seed (draw k uses seed + k), so a fit's std is reproducible.
    """

    draws: int = eqx.field(static=True, default=16)
    seed: int = eqx.field(static=True, default=0)
    name = "bootstrap"


STD_METHODS = {"laplace": LaplaceStd(), "bootstrap": BootstrapStd()}
"""The std methods by name, with their default settings (the CLI's `--std`)."""


def dphysical_du(u: np.ndarray, bounds: Bounds) -> np.ndarray:
    """d(width, depth) / d(u[0], u[1]) for p = lo (hi / lo)^sigmoid(u), and (width, depth)."""
    out = []
    for i, (lo, hi) in enumerate((bounds.width, bounds.depth)):
        sgm = 1.0 / (1.0 + math.exp(-float(u[i])))
        p = lo * (hi / lo) ** sgm
        out.append((p, p * math.log(hi / lo) * sgm * (1.0 - sgm)))
    return np.asarray(out)


@eqx.filter_jit
def model_recording(u, problem, n_samples: int):
    """The model's sensor signal at u, `n_samples` long (the recording's length rather than
    the fit's window): the defect simulated after the settling time, through the path at u
    where the problem has one (filtered from rest, the settling time dropped)."""
    p = to_physical(u, problem.bounds, problem.rpm)
    defect = defect_type(problem.fault)(width=p.width, depth=p.depth, profile=problem.profile)
    settle = problem.n_settle if problem.has_path else 0
    n = settle + n_samples
    solver = dict(step_deg=problem.step_deg, step_rpm=problem.step_rpm, throw=False, checks=False)
    sim = simulate(
        defect,
        rpm=p.rpm,
        bearing_name=problem.geometry,
        params=problem.params,
        duration=n / problem.fs,
        fs=problem.fs,
        settle=0.0 if problem.has_path else problem.settle,
        **solver,
    ).signal[:n]
    if problem.has_path:
        sim = apply_path(sim, problem.fs, problem.path(u))
    return sim[settle:]


def noise_draws(clean, gain, noise_psd, fs: float, draws: int, seed: int) -> np.ndarray:
    """`draws` recordings `sqrt(gain) clean` plus white noise of one-sided PSD `noise_psd`
    (variance noise_psd fs / 2, the features' PSD convention), draw k from seed + k."""
    clean = math.sqrt(max(float(gain), 0.0)) * np.asarray(clean, dtype=np.float64)
    rms = math.sqrt(max(float(noise_psd), 0.0) * fs / 2.0)
    white = [np.random.default_rng(seed + k).standard_normal(clean.size) for k in range(draws)]
    return clean[None, :] + rms * np.stack(white)


def bootstrap_std(landings: np.ndarray, u: np.ndarray, bounds: Bounds, laplace) -> tuple:
    """The (width, depth) std (m) from `bootstrap_landings` around estimate u (the defect's
    columns first): the rms of the landings' physical offsets, never below `laplace` (the
    Laplace std, which carries the misfit) and inf where it is inf or a landing is not
    finite."""
    p0 = dphysical_du(u, bounds)[:, 0]
    out = []
    for i, lap in enumerate(laplace):
        col = landings[:, i]
        if not (math.isfinite(lap) and np.all(np.isfinite(col))):
            out.append(math.inf)
            continue
        lo, hi = (bounds.width, bounds.depth)[i]
        p = lo * (hi / lo) ** (1.0 / (1.0 + np.exp(-col)))
        out.append(max(float(np.sqrt(np.mean((p - p0[i]) ** 2))), lap))
    return out[0], out[1]
