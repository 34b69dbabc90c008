"""Causal window features of a residual, for pattern-recognition diagnosers.

At every sample ``t`` the features describe the last ``L`` samples ``t-L+1 .. t`` of a
residual ``r`` and of the output ``y`` it belongs to (nothing after ``t``):

- mean, standard deviation and slope (per sample) of ``r``;
- the energies of ``r``'s wavelet sub-bands (PyWavelets ``wavedec``), which separate a step
  or drift (approximation band) from noise and transients (detail bands);
- the regression ``r = a + b y``: a bias leaves ``a``, a gain fault ``b`` (the ratio of residual
  to output).

Rows before the window fills are NaN.
"""

from __future__ import annotations

import numpy as np
import pywt
from numpy.lib.stride_tricks import sliding_window_view


def n_features(n_outputs: int, length: int, wavelet: str = "db2") -> int:
    """Width of :func:`window_features` for ``n_outputs`` residuals."""
    return n_outputs * (5 + _levels(length, wavelet) + 1)


def _levels(length: int, wavelet: str) -> int:
    return max(1, min(3, pywt.dwt_max_level(length, pywt.Wavelet(wavelet).dec_len)))


def window_features(r: np.ndarray, y: np.ndarray, length: int, wavelet: str = "db2") -> np.ndarray:
    """Features of every window of ``length`` samples, shape ``(..., T, n_features)``.

    Args:
        r: ``(..., T, n_out)`` residuals (leading axes: e.g. episodes).
        y: ``(..., T, n_out)`` the outputs they were measured on.
        length: window length ``L`` (samples).
        wavelet: PyWavelets wavelet name.
    """
    if r.shape != y.shape or r.ndim < 2:
        raise ValueError(f"r and y must both be (..., T, n_out), got {r.shape} and {y.shape}")
    if length < 4:
        raise ValueError(f"window length must be >= 4 samples, got {length}")
    *lead, T, n_out = r.shape
    out = np.full((*lead, T, n_features(n_out, length, wavelet)), np.nan)
    if length > T:
        return out
    rw = sliding_window_view(np.nan_to_num(r), length, axis=-2)  # (..., T-L+1, n_out, L)
    yw = sliding_window_view(np.nan_to_num(y), length, axis=-2)
    tau = np.arange(length) - (length - 1) / 2
    mean = rw.mean(-1)
    std = rw.std(-1)
    slope = (rw * tau).sum(-1) / (tau**2).sum()
    coeffs = pywt.wavedec(rw, wavelet, level=_levels(length, wavelet), axis=-1, mode="periodization")
    energies = [np.sqrt((c**2).mean(-1)) for c in coeffs]
    ym = yw.mean(-1, keepdims=True)
    yvar = ((yw - ym) ** 2).mean(-1)
    b = np.where(yvar > 1e-12, ((yw - ym) * (rw - mean[..., None])).mean(-1) / np.maximum(yvar, 1e-12), 0.0)
    a = mean - b * ym[..., 0]
    stacked = np.stack([mean, std, slope, *energies, a, b], axis=-1)  # (..., T-L+1, n_out, f)
    windows = out[..., length - 1 :, :]
    windows[...] = stacked.reshape(*stacked.shape[:-2], -1)
    valid = np.isfinite(r).all(-1) & np.isfinite(y).all(-1)
    bad = ~sliding_window_view(valid, length, axis=-1).all(-1)
    windows[bad] = np.nan
    return out
