"""A bias's and a gain fault's fits to a residual from their best onset: a fault's evidence summed
since it began, as features a learnt decision reads (the RL policies' observation,
:meth:`agents.rl.residual_models.ArxResiduals.evidence_batch`)."""

from __future__ import annotations

import numba
import numpy as np

#: The columns of :func:`onset_fits`, per residual.
EVIDENCE = ("bias_fit", "bias_size", "bias_age", "gain_fit", "gain_size", "gain_age", "contrast")


def onset_fits(e: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A bias and a gain fault fitted to ``e`` from their best onset on, ``(n, T)`` -> ``(n, 7)``.

    ``e`` is a residual in noise units and ``p`` what a gain fault scales in it (NaN in either:
    the sample counts for neither fit).
    For each onset ``tau`` the fit ``e[tau:] = alpha`` (a bias) and ``e[tau:] = beta p[tau:]``
    (a gain fault) leave ``|sum e v| / sqrt(sum v^2)`` of likelihood ratio (``v = 1`` or ``p``):
    the generalised likelihood ratio of a change at an unknown time, one cumulative sum per fault
    over the onsets. Columns: per fault the best onset's ratio, its size (``alpha``, ``beta``) and
    its age (samples since the onset over ``T``), and how much better the bias fits than the gain,
    ``(b - g) / (b + g + 1)`` of their ratios, in (-1, 1): both grow with a fault's size and time,
    and which is larger names the fault.
    """
    e, p = (np.ascontiguousarray(a, np.float64) for a in (e, p))
    if e.shape != p.shape or e.ndim != 2:
        raise ValueError(f"onset_fits needs e and p of one shape (n, T), got {e.shape} and {p.shape}")
    if e.shape[1] == 0:
        raise ValueError("onset_fits needs at least one sample, got none")
    out = np.empty((len(e), len(EVIDENCE)))
    _fits(e, p, out)
    return out


@numba.njit(cache=True)
def _fits(e: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """:func:`onset_fits` into ``out``: per row and fault, the sums from each onset to the end
    taken from the last sample back, the first best onset kept (small windows, called per
    decision: one pass, no temporaries)."""
    n, T = e.shape
    for i in range(n):
        for k in range(2):  # 0: a bias (v = 1), 1: a gain fault (v = p)
            fit = power = 0.0
            best, best_fit, best_power, best_j = 0.0, 0.0, 0.0, 0
            for j in range(T):
                t = T - 1 - j
                if np.isfinite(e[i, t]) and np.isfinite(p[i, t]):
                    v = 1.0 if k == 0 else p[i, t]
                    fit += e[i, t] * v
                    power += v * v
                ratio = abs(fit) / np.sqrt(power) if power > 0 else 0.0
                if j == 0 or ratio > best:
                    best, best_fit, best_power, best_j = ratio, fit, power, j
            out[i, 3 * k] = best
            out[i, 3 * k + 1] = best_fit / best_power if best_power > 0 else best_fit
            out[i, 3 * k + 2] = (best_j + 1) / T
        out[i, 6] = (out[i, 0] - out[i, 3]) / (out[i, 0] + out[i, 3] + 1.0)


def compress(evidence: np.ndarray) -> np.ndarray:
    """:func:`onset_fits` columns ``(..., k * len(EVIDENCE))`` as a network reads them: the fits
    and sizes span decades (``arcsinh / 3``: the sign kept, 2 at 4 sigma, 6 at 200 sigma), the
    ages and the contrast are shares already; NaN -> 0."""
    out = np.array(evidence, np.float64)
    scaled = np.tile([name.endswith(("_fit", "_size")) for name in EVIDENCE], out.shape[-1] // len(EVIDENCE))
    out[..., scaled] = np.arcsinh(out[..., scaled]) / 3.0
    return np.nan_to_num(out)
