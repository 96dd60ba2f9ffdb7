"""How well the fit determines its estimate: Laplace standard deviations, box edges."""

from __future__ import annotations

import math

import numpy as np

from .parameters import Bounds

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
    out = []
    for i, (lo, hi) in enumerate((bounds.width, bounds.depth)):
        # d physical / d u for p = lo (hi / lo)^sigmoid(u).
        sgm = 1.0 / (1.0 + math.exp(-float(u[i])))
        p = lo * (hi / lo) ** sgm
        dp = p * math.log(hi / lo) * sgm * (1.0 - sgm)
        var = cov[i, i]
        out.append(math.inf if undetermined[i] or var < 0 else math.sqrt(var) * dp)
    return out[0], out[1]


def at_bound(u: np.ndarray) -> tuple[bool, bool]:
    """Whether the width and the depth of unconstrained estimate `u` sit on their box's edge."""
    # u maps to the box through a sigmoid of the log range (`parameters.to_physical`).
    s = 1.0 / (1.0 + np.exp(-np.asarray(u[:2], dtype=float)))
    edge = (s < EDGE_FRACTION) | (s > 1.0 - EDGE_FRACTION)
    return bool(edge[0]), bool(edge[1])
