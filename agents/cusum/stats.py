"""CUSUM statistics: the recursion and its threshold at a target average run length.

Siegmund's approximation of the average run length of a one-sided CUSUM with reference
``k`` and threshold ``h`` on unit-variance Gaussian data of mean ``mu``::

    ARL(mu) = (exp(-2 D b) + 2 D b - 1) / (2 D^2),   D = mu - k,  b = h + 1.166

(``b^2`` at ``D = 0``); it matches Monte Carlo to about 1%.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.optimize import brentq


def siegmund_arl(mu: float, k: float, h: float) -> float:
    """Average run length of a one-sided CUSUM on N(mu, 1) data."""
    d, b = mu - k, h + 1.166
    if abs(d) < 1e-9:
        return b * b
    return float((np.exp(min(-2 * d * b, 700.0)) + 2 * d * b - 1) / (2 * d * d))  # no overflow: ARL ~ 1e300


def cusum_threshold(k: float, arl0: float) -> float:
    """Threshold ``h`` whose in-control ARL (mu = 0) is ``arl0``."""
    if arl0 <= 1:
        raise ValueError(f"arl0 must be > 1, got {arl0}")
    return float(brentq(lambda h: siegmund_arl(0.0, k, h) - arl0, 0.0, 1e3))


def cusum_path(
    z: np.ndarray, k: float, start: np.ndarray | None = None, cap: float = np.inf
) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided CUSUM ``g+`` and ``g-`` over samples of ``z`` ``(T, m)``, capped at ``cap``.

    NaN samples leave the statistics unchanged. ``start`` is ``(2, m)``: the statistics before
    the first sample (zeros by default). Returns two ``(T, m)`` arrays.
    """
    T, m = z.shape
    gp, gm = (np.zeros(m), np.zeros(m)) if start is None else (start[0].copy(), start[1].copy())
    up, down = np.empty((T, m)), np.empty((T, m))
    _cusum(np.ascontiguousarray(z, np.float64), float(k), gp, gm, float(cap), up, down)
    return up, down


@numba.njit(cache=True)
def _cusum(z, k, gp, gm, cap, up, down):  # pragma: no cover (compiled)
    """The recursion, sample by sample (a state carried through time: no vectorising over it)."""
    for t in range(z.shape[0]):
        for j in range(z.shape[1]):
            zt = z[t, j]
            if np.isfinite(zt):
                p, q = gp[j] + zt - k, gm[j] - zt - k
                gp[j] = min(p if p > 0.0 else 0.0, cap)
                gm[j] = min(q if q > 0.0 else 0.0, cap)
            up[t, j], down[t, j] = gp[j], gm[j]
