"""A bias's and a gain fault's fits to a residual from their best onset: a fault's evidence summed
since it began, as features a learnt decision reads (the RL policies' observation,
:meth:`agents.rl.residual_models.ArxResiduals.evidence_batch`)."""

from __future__ import annotations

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
    n, T = e.shape
    if T == 0:
        raise ValueError("onset_fits needs at least one sample, got none")
    ok = np.isfinite(e) & np.isfinite(p)
    e, p = np.where(ok, e, 0.0), np.where(ok, p, 0.0)
    rows = np.arange(n)
    out = []
    for v in (ok.astype(np.float64), p):
        fit = np.cumsum((e * v)[:, ::-1], axis=1)  # [:, j]: the sums from onset T - 1 - j to the end
        power = np.cumsum((v * v)[:, ::-1], axis=1)
        ratio = np.abs(fit) / np.sqrt(np.where(power > 0, power, np.inf))
        best = np.argmax(ratio, axis=1)
        size = fit[rows, best] / np.where(power[rows, best] > 0, power[rows, best], 1.0)
        out += [ratio[rows, best], size, (best + 1) / T]
    out.append((out[0] - out[3]) / (out[0] + out[3] + 1.0))
    return np.stack(out, axis=1)


def compress(evidence: np.ndarray) -> np.ndarray:
    """:func:`onset_fits` columns ``(..., k * len(EVIDENCE))`` as a network reads them: the fits
    and sizes span decades (``arcsinh / 3``: the sign kept, 2 at 4 sigma, 6 at 200 sigma), the
    ages and the contrast are shares already; NaN -> 0."""
    out = np.array(evidence, np.float64)
    scaled = np.tile([name.endswith(("_fit", "_size")) for name in EVIDENCE], out.shape[-1] // len(EVIDENCE))
    out[..., scaled] = np.arcsinh(out[..., scaled]) / 3.0
    return np.nan_to_num(out)
