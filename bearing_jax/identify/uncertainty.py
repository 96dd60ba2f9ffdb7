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
- `ProfileStd`: the loss read along each of width and d_r from the estimate out to the search
  box's edges: along the width at each point the lowest loss over d_r (a profile of the loss:
  d_r trades against the width, and held at the estimate it narrows the width's interval),
  along d_r the width held (the loss determines it sharply; a coarse grid of widths adds
  nothing); the other parameters held at the estimate. The 2-std interval is where the
  loss stays within 4 s^2 of its value at the estimate (s^2 the Laplace one, so a misfit widens
  it); half the farthest reach of that interval from the estimate is the std, never below the
  Laplace one (nor the bootstrap's, with `bootstrap`). Where the loss stays within the interval
  up to the box's edge, the recording does not determine the parameter on that side (d_r past
  the depth at which a ball leaves a wide spall's floor unloaded; d_r whose lines sink into
  sensor noise): the std is inf, and `Identification.warnings` says so.
"""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np

from .parameters import Bounds
from .transfer_path import apply_path

# J^T J's eigen-directions with an eigenvalue below this fraction of the largest carry no
# curvature: the loss does not determine them.
DETERMINED_EIGENVALUE = 1e-10
# A parameter with a larger share (eigenvector component) in an undetermined direction is
# undetermined itself.
UNDETERMINED_SHARE = 1e-3
# An estimate within this fraction of its box's log range of either edge sits on the edge.
EDGE_FRACTION = 0.01
# The profile's interval is the 2-std one (a loss rise of PROFILE_SIGMAS^2 s^2, s^2 the
# Laplace residual variance): the truth within it is within PROFILE_SIGMAS std.
PROFILE_SIGMAS = 2.0
# Its outermost points sit this fraction of the box's log range inside each edge (the
# sigmoid parameterisation reaches the edge only at infinity).
PROFILE_EDGE = 0.002
# The width's profile reads d_r up to this multiple of the depth a ball reaches at each width
# (`defects.max_drop`), or to the estimate's d_r where that is deeper. Deeper, the ball profile
# changes nothing but the contact's softplus smoothing, and the flat one lifts the ball off the
# race across the whole pit: a state no pit that narrow allows, which the loss can still find
# within its noise (measured: `identify/coverage.py` 12 kHz case 32, a 0.22 mm flat defect at
# 20 dB, whose loss at 0.18 mm and d_r 146 um lies 0.001 above the estimate's, against a 2-std
# rise of 0.057).
PROFILE_DEPTH_REACH = 2.0


def laplace_std(J: np.ndarray, r: np.ndarray, u: np.ndarray, bounds: Bounds) -> tuple[float, float]:
    """Laplace standard deviations of width and depth (m), from J^T J at the optimum.

    J^T J is inverted on its well-determined eigen-directions only: a parameter that moves the
    loss along a direction with no curvature (d_r beyond the ball's reach, say) is reported
    as inf, while one that lies in the determined directions keeps a finite std.
    """
    m, n = J.shape
    s2 = residual_variance(r, n)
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


def joint_laplace_std(
    J: np.ndarray, r: np.ndarray, groups, u: np.ndarray, bounds: Bounds
) -> list[tuple[float, float]]:
    """Laplace std of width and depth (m) of each recording of a joint fit, each the marginal
    over every other column (the shared path's and the other recordings' defects).

    `groups[k]` is recording k's (rows, columns): its residuals' rows of J and its defect's
    columns (width and d_r first). Each recording's rows are weighted by its own misfit
    variance (`residual_variance` of its residuals, its defect and its share of the shared
    columns counted as its parameters), so a recording the model misfits gets the wider std
    and moves the shared path less. Rows whose residual or Jacobian is not finite carry no
    information and are left out, so one recording's non-finite Jacobian leaves the others'
    std finite. The marginal precision of recording k's columns M is the Schur complement
    A_MM - A_MO A_OO^+ A_OM of A = J^T J (columns scaled to unit norm, so the eigenvalue
    cut-off `DETERMINED_EIGENVALUE` is free of their units), A_OO^+ its inverse on its
    determined eigen-directions; a parameter with a share above `UNDETERMINED_SHARE` in an
    undetermined direction of that complement, or whose column is zero (d_r beyond the
    ball's reach), is inf.
    """
    J, r, u = (np.asarray(a, dtype=float) for a in (J, r, u))
    finite = np.all(np.isfinite(J), axis=1) & np.isfinite(r)
    n_shared = J.shape[1] - sum(len(columns) for _, columns in groups)
    weight = np.zeros(r.size)
    for rows, columns in groups:
        mine = np.zeros(r.size, dtype=bool)
        mine[rows] = True
        mine &= finite
        m = int(mine.sum())
        if m:
            dof = max(m - len(columns) - n_shared * m / max(int(finite.sum()), 1), 1.0)
            s2 = max(float(np.sum(r[mine] ** 2)) / dof, 1.0 / m)
            weight[mine] = 1.0 / math.sqrt(s2)
    Jw = np.where(finite[:, None], J, 0.0) * weight[:, None]
    scale = np.linalg.norm(Jw, axis=0)
    live = scale > 0
    Jn = np.where(live, Jw / np.where(live, scale, 1.0), 0.0)
    A = Jn.T @ Jn
    out = []
    for _, columns in groups:
        cols = np.asarray(columns)
        others = np.setdiff1d(np.flatnonzero(live), cols)
        a_oo = A[np.ix_(others, others)]
        a_mo = A[np.ix_(cols, others)]
        schur = A[np.ix_(cols, cols)] - a_mo @ _determined_inverse(a_oo) @ a_mo.T
        eigval, eigvec = np.linalg.eigh(schur)
        determined = eigval > DETERMINED_EIGENVALUE  # A's diagonal is 1
        cov = (eigvec[:, determined] / eigval[determined]) @ eigvec[:, determined].T
        undetermined = np.any(np.abs(eigvec[:, ~determined]) > UNDETERMINED_SHARE, axis=1)
        dp = dphysical_du(u[cols], bounds)[:, 1]
        std = []
        for i in range(2):
            dead = not live[cols[i]] or undetermined[i] or cov[i, i] <= 0
            std.append(math.inf if dead else float(math.sqrt(cov[i, i]) / scale[cols[i]] * dp[i]))
        out.append((std[0], std[1]))
    return out


def _determined_inverse(a: np.ndarray) -> np.ndarray:
    """The inverse of symmetric `a` on its determined eigen-directions (`laplace_std`'s)."""
    if a.size == 0:
        return a
    eigval, eigvec = np.linalg.eigh(a)
    keep = eigval > DETERMINED_EIGENVALUE * max(float(eigval.max()), 1e-300)
    return (eigvec[:, keep] / eigval[keep]) @ eigvec[:, keep].T


def residual_variance(r: np.ndarray, n_params: int) -> float:
    """The Laplace std's s^2: the residuals are already divided by their expected errors (with
    the group weights spread over the entries), so sum(r^2) per degree of freedom is the
    misfit variance; never below 1 / m, the variance of a fit to within the expected errors."""
    m = np.size(r)
    return max(float(np.sum(np.asarray(r) ** 2)) / max(m - n_params, 1), 1.0 / m)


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


class ProfileStd(eqx.Module):
    """The std from the loss along each parameter out to the box's edges (module docstring):
    never below the Laplace one, inf where the loss stays within the noise up to an edge.

    Attributes:
        points: loss evaluations on each side of the estimate per parameter (width and d_r),
            log-spaced from 2 Laplace std out to the box's edge (forward runs, no Jacobian,
            evaluated in the fit's vmapped batches of starts).
        depths: d_r values at each of the width's points, log-spaced from the box's bottom
            to `PROFILE_DEPTH_REACH` times the depth a ball reaches at that width (or the
            estimate's d_r, where deeper), then one at the vertex of a parabola through the
            lowest three: the width's profile takes the lowest loss of them and d_r at the
            estimate (`profile_depth_rows`, `parabola_vertices`); 0 holds d_r at the estimate.
        bootstrap: also the parametric bootstrap (`BootstrapStd`), the std the larger of the
            three; None: Laplace and profile only.
    """

    points: int = eqx.field(static=True, default=5)
    depths: int = eqx.field(static=True, default=16)
    bootstrap: BootstrapStd | None = None
    name = "profile"


STD_METHODS = {"laplace": LaplaceStd(), "bootstrap": BootstrapStd(), "profile": ProfileStd()}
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
    sim = problem.housing_signal(u, n_samples)
    if not problem.has_path:
        return sim
    return apply_path(sim, problem.fs, problem.path(u))[problem.n_settle :]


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


def bootstrap_method(method) -> BootstrapStd | None:
    """The bootstrap that std method `method` runs: itself, a `ProfileStd`'s, or None."""
    if isinstance(method, BootstrapStd):
        return method
    return getattr(method, "bootstrap", None)


def largest(parts: dict) -> tuple[float, float]:
    """The reported (width, depth) std: the largest of the methods' in `parts`."""
    return tuple(max(float(v[i]) for v in parts.values()) for i in range(2))


def profile_offsets(u: np.ndarray, i: int, laplace: float, bounds: Bounds, points: int):
    """The log offsets (from the estimate, in ln of parameter i: 0 width, 1 d_r) at which the
    profile reads the loss, below (negative, nearest first) and above, and the rows of u with
    parameter i moved there. Each side runs log-spaced from 2 Laplace std (or the edge, if
    nearer) to `PROFILE_EDGE` inside the box's edge; a side with no room has no points."""
    lo, hi = (bounds.width, bounds.depth)[i]
    span = math.log(hi / lo)
    s0 = 1.0 / (1.0 + math.exp(-float(u[i])))
    p0 = lo * (hi / lo) ** s0
    first = PROFILE_SIGMAS * laplace / p0 if math.isfinite(laplace) and laplace > 0 else 1e-3
    sides = []
    for reach in (-(s0 - PROFILE_EDGE) * span, (1.0 - PROFILE_EDGE - s0) * span):
        if abs(reach) <= 0:
            sides.append(np.zeros(0))
            continue
        start = min(first, abs(reach))
        sides.append(np.sign(reach) * np.geomspace(start, abs(reach), points))
    offsets = np.concatenate(sides)
    s = s0 + offsets / span
    rows = np.repeat(np.asarray(u, dtype=float)[None, :], offsets.size, axis=0)
    rows[:, i] = np.log(s / (1.0 - s))
    return offsets, rows


def profile_depth_rows(
    rows: np.ndarray, bounds: Bounds, count: int, reaches: np.ndarray, depth: float
) -> tuple[np.ndarray, np.ndarray]:
    """The width's profile rows over d_r: for each of `rows` (unconstrained, the width moved),
    `count` copies with d_r at box fractions (log d_r) evenly from `PROFILE_EDGE` to the
    fraction of `PROFILE_DEPTH_REACH` times its `reaches` entry (the depth a ball reaches at
    its width) or of `depth` (the estimate's d_r, m), the deeper, at most `PROFILE_EDGE`
    inside the box's top. Returns the fractions (rows x count) and the rows (rows x count,
    parameters)."""
    lo, hi = bounds.depth
    span = math.log(hi / lo)
    deepest = np.maximum(PROFILE_DEPTH_REACH * np.asarray(reaches, dtype=float), depth)
    reach = np.log(np.maximum(deepest, lo) / lo) / span
    top = np.clip(reach, 2.0 * PROFILE_EDGE, 1.0 - PROFILE_EDGE)
    fractions = PROFILE_EDGE + (top - PROFILE_EDGE)[:, None] * np.linspace(0.0, 1.0, count)
    out = np.repeat(np.asarray(rows, dtype=float)[:, None, :], count, axis=1)
    out[:, :, 1] = np.log(fractions / (1.0 - fractions))
    return fractions, out


def parabola_vertices(fractions: np.ndarray, losses: np.ndarray) -> np.ndarray:
    """Per row of evenly spaced `fractions` and their `losses`: the vertex of the parabola
    through the lowest loss and its two neighbours, within them; nan where the lowest is at
    either end or the three do not curve upwards."""
    out = np.full(len(fractions), np.nan)
    for j, (f, loss) in enumerate(zip(fractions, losses, strict=True)):
        k = int(np.argmin(np.where(np.isfinite(loss), loss, np.inf)))
        if not 0 < k < len(f) - 1:
            continue
        left, mid, right = loss[k - 1 : k + 2]
        curve = left - 2.0 * mid + right
        if not (np.isfinite(curve) and curve > 0):
            continue
        step = f[k + 1] - f[k]
        out[j] = np.clip(f[k] + 0.5 * step * (left - right) / curve, f[k - 1], f[k + 1])
    return out


def profile_reach(offsets: np.ndarray, rises: np.ndarray, threshold: float) -> float:
    """How far (|log offset|) from the estimate the loss stays within `threshold` of its value
    there, on the side of `offsets` (one sign, nearest first; `rises` the loss above the
    estimate's at each): the farthest point within it, extended towards the next point by a
    quadratic rise; inf where the farthest point within it is the last (the box's edge)."""
    c = np.abs(np.asarray(offsets, dtype=float))
    rises = np.where(np.isfinite(rises), rises, np.inf)
    inside = np.flatnonzero(rises <= threshold)
    if c.size == 0:
        return 0.0
    if inside.size and inside[-1] == c.size - 1:
        return math.inf
    j = inside[-1] if inside.size else -1
    near = c[j] if j >= 0 else 0.0
    far = c[j + 1]
    return float(np.clip(far * math.sqrt(threshold / rises[j + 1]), near, far))


def profile_std(p0: float, below: float, above: float) -> float:
    """The std (parameter units) that puts the 2-std interval's farther end, `below` and `above`
    (|log offsets| from estimate p0, `profile_reach`), within PROFILE_SIGMAS std; inf where
    either is."""
    if not (math.isfinite(below) and math.isfinite(above)):
        return math.inf
    return p0 * max(math.expm1(above), -math.expm1(-below)) / PROFILE_SIGMAS
