"""Causal residual processing: a sliding-window wavelet denoiser, moving means, EWMAs, trends.

All filters here are streaming: ``step(block)`` takes the next ``(B, n, ...)`` samples of
``B`` parallel streams (episodes) and carries its state, so one code path serves offline
calibration (one call over whole episodes) and online diagnosis (a call per env step), and
the output at sample t never uses a sample after t.
"""

from __future__ import annotations

import numba
import numpy as np
import pywt
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import lfilter


class WaveletDenoiser:
    """Causal wavelet shrinkage: at each sample, denoise the last ``length`` samples and keep
    the newest one.

    Soft thresholding of the detail coefficients at the universal threshold
    ``sigma * sqrt(2 ln length)``; the input is expected in noise units (``sigma`` = 1 for a
    normalised residual). Keeping only the window's last sample is what makes it causal (the
    seed filtered whole records, looking ahead); its price is a lag, see :func:`step_lag`.
    """

    def __init__(self, length: int = 32, wavelet: str = "db4", level: int = 2, sigma: float = 1.0):
        if not isinstance(length, int) or length < 4:
            raise ValueError(f"wavelet window length must be an integer >= 4, got {length!r}")
        if wavelet not in pywt.wavelist(kind="discrete"):
            raise ValueError(f"unknown discrete wavelet {wavelet!r}; e.g. haar, db2, db4, sym4")
        max_level = int(np.log2(length))
        if not isinstance(level, int) or not 1 <= level <= max(1, max_level):
            raise ValueError(f"wavelet level must be in [1, {max(1, max_level)}] for length {length}, got {level!r}")
        self.length, self.wavelet, self.level, self.sigma = length, wavelet, level, sigma
        self.threshold = sigma * np.sqrt(2 * np.log(length))
        self._buffer: np.ndarray | None = None

    def reset(self) -> None:
        self._buffer = None

    def step(self, x: np.ndarray) -> np.ndarray:
        """Denoise the next samples ``x`` of shape ``(B, n, ...)``; same shape out."""
        if self._buffer is None:
            self._buffer = np.zeros((x.shape[0], self.length - 1, *x.shape[2:]))
        data = np.concatenate([self._buffer, x], axis=1)
        self._buffer = data[:, -(self.length - 1) :]
        if self.wavelet == "haar" and self.length % 2**self.level == 0:
            return self._haar_last(data, x.shape[1])
        windows = sliding_window_view(data, self.length, axis=1)  # (B, n, ..., length)
        coeffs = pywt.wavedec(windows, self.wavelet, mode="smooth", level=self.level, axis=-1)
        coeffs[1:] = [pywt.threshold(c, self.threshold, mode="soft") for c in coeffs[1:]]
        return pywt.waverec(coeffs, self.wavelet, mode="smooth", axis=-1)[..., self.length - 1]

    def _haar_last(self, data: np.ndarray, n: int) -> np.ndarray:
        """The same newest sample in closed form. With Haar and a window a multiple of
        ``2**level`` long, it depends on the last ``2**level`` samples only: their mean minus
        each level's shrunk detail of its last block, ``T(d_l) / 2**(l/2)`` with ``d_l`` the
        difference of the block's half sums over ``2**(l/2)``. Compiled, summing each block
        afresh: a sample's output depends on those samples alone, not on where a block of
        samples began (tested equal to the full decomposition)."""
        flat = np.ascontiguousarray(data.reshape(data.shape[0], data.shape[1], -1), dtype=np.float64)
        out = np.empty((flat.shape[0], n, flat.shape[2]))
        _haar_newest(flat, n, self.level, float(self.threshold), out)
        return out.reshape(data.shape[0], n, *data.shape[2:])


@numba.njit(cache=True)
def _haar_newest(data, n, level, threshold, out):  # pragma: no cover (compiled)
    """:meth:`WaveletDenoiser._haar_last` over ``data (B, m, C)``: the last ``n`` samples' outputs
    into ``out (B, n, C)``."""
    B, m, C = data.shape
    top = 2**level
    inv = np.array([2 ** (-lev / 2) for lev in range(level + 1)])  # 1 / 2**(l/2)
    # The channels innermost, where the rows are contiguous; each channel's sums still add its
    # samples in the same order (newest first), so every output keeps its bits.
    y, new, old = np.empty(C), np.empty(C), np.empty(C)
    for b in range(B):
        for j in range(n):
            t = m - n + j  # the sample
            y[:] = 0.0
            for k in range(top):
                for c in range(C):
                    y[c] += data[b, t - k, c]
            for c in range(C):
                y[c] *= 1.0 / top
            half = 1
            for lev in range(1, level + 1):
                new[:] = 0.0
                old[:] = 0.0
                for k in range(half):
                    for c in range(C):
                        new[c] += data[b, t - k, c]
                        old[c] += data[b, t - half - k, c]
                for c in range(C):
                    d = (old[c] - new[c]) * inv[lev]
                    shrunk = max(abs(d) - threshold, 0.0)
                    y[c] -= (shrunk if d > 0 else -shrunk) * inv[lev]
                half *= 2
            for c in range(C):
                out[b, j, c] = y[c]


class Ewma:
    """Exponentially weighted moving average with time constant ``span`` samples (streaming)."""

    def __init__(self, span: float):
        if not span >= 1:
            raise ValueError(f"EWMA span must be >= 1 sample, got {span!r}")
        self.alpha = 1.0 / span
        self._zi: np.ndarray | None = None

    def reset(self) -> None:
        self._zi = None

    def step(self, x: np.ndarray) -> np.ndarray:
        """Filter ``(B, n, ...)`` along axis 1."""
        if self._zi is None:
            self._zi = np.zeros((x.shape[0], 1, *x.shape[2:]))
        out, self._zi = lfilter([self.alpha], [1.0, self.alpha - 1.0], x, axis=1, zi=self._zi)
        return out


class MovingMean:
    """Mean over the last ``length`` samples (streaming; zeros before the first sample).

    Unlike an EWMA it forgets exactly: ``length`` samples after a change nothing from before
    it is left, which is what isolation after a fault onset needs (an EWMA needs
    ``span * ln(ratio)`` samples to forget a residual ``ratio`` times its noise level).
    """

    def __init__(self, length: int):
        if not isinstance(length, int) or length < 1:
            raise ValueError(f"moving-mean length must be an integer >= 1, got {length!r}")
        self.length = length
        self._buffer: np.ndarray | None = None
        self._count: np.ndarray | None = None  # samples since the (re)start, per stream and channel

    def reset(self) -> None:
        self._buffer = self._count = None

    def restart(self, where: np.ndarray) -> None:
        """Forget the past of the channels ``where`` (a bool mask over the trailing shape):
        their mean then runs over the samples since, up to ``length``."""
        if self._buffer is not None:
            self._buffer[:, :, where] = 0.0
            self._count[:, where] = 0

    def step(self, x: np.ndarray, at: np.ndarray | None = None) -> np.ndarray:
        """Feed ``x (B, n, ...)``; the means after each new sample, or after the samples ``at``
        (indices into the ``n``) only: ``(B, len(at), ...)``."""
        if self._buffer is None:
            self._buffer = np.zeros((x.shape[0], self.length - 1, *x.shape[2:]))
            self._count = np.full((x.shape[0], *x.shape[2:]), self.length, np.int64)
        n, L = x.shape[1], self.length
        data = np.concatenate([self._buffer, x], axis=1)
        self._buffer = data[:, data.shape[1] - (L - 1) :]
        full = self._count.min() >= L - 1  # every window full: the count is L throughout
        if at is None and full and n:
            # The general path's arithmetic on slices (views, not gathers): sum(data[:L + j])
            # less sum(data[:j]), the first less 0.
            csum = np.cumsum(data, axis=1)
            out = csum[:, L - 1 : L - 1 + n].copy()
            out[:, 1:] -= csum[:, : n - 1]
            self._count = np.minimum(self._count + n, L)
            return out / L
        csum = np.concatenate([np.zeros_like(data[:, :1]), np.cumsum(data, axis=1)], axis=1)
        j = np.arange(n) if at is None else np.asarray(at)
        ahead = (j + 1).reshape(1, len(j), *([1] * (x.ndim - 2)))
        count = np.clip(self._count[:, None] + ahead, 1, L)
        self._count = np.minimum(self._count + n, L)
        return (csum[:, L + j] - csum[:, j]) / count


class Trend:
    """Slope of a positive signal on a log2 scale, per ``span`` samples (-1: halving per span),
    over the last ``span`` samples, from its values every ``gap`` samples (the bank's
    decisions: the energies are only needed there); 0 until there is a value that old."""

    def __init__(self, span: int, gap: int = 1, floor: float = 1e-3):
        if not isinstance(span, int) or not isinstance(gap, int) or span < 1 or gap < 1:
            raise ValueError(f"trend span and gap must be integers >= 1, got {span!r}, {gap!r}")
        self.span, self.gap, self.floor = span, gap, floor
        self.lag = max(1, round(span / gap))  # values back to the one ~span samples ago
        self._history: np.ndarray | None = None

    def reset(self) -> None:
        self._history = None

    def step(self, x: np.ndarray) -> np.ndarray:
        """The slopes at the next values ``x (B, m, ...)`` (``gap`` samples apart)."""
        log = np.log2(np.maximum(x, self.floor))
        if self._history is None:
            self._history = np.repeat(log[:, :1], self.lag, axis=1)
        values = np.concatenate([self._history, log], axis=1)
        self._history = values[:, -self.lag :]
        return self.span / (self.lag * self.gap) * (values[:, self.lag :] - values[:, : -self.lag])


def step_lag(filt: WaveletDenoiser | Ewma, height: float = 10.0, length: int = 200) -> int:
    """Samples from a step of ``height`` (noise units) until the filter output passes half of it."""
    filt.reset()
    x = np.zeros((1, length, 1))
    x[:, length // 2 :] = height
    y = filt.step(x)[0, length // 2 :, 0]
    filt.reset()
    above = np.flatnonzero(y >= height / 2)
    return int(above[0]) if len(above) else length


def noise_gain(filt: WaveletDenoiser | Ewma, samples: int = 20000, seed: int = 0) -> float:
    """Output std of the filter for unit white Gaussian noise (1 = no reduction)."""
    filt.reset()
    x = np.random.default_rng(seed).standard_normal((1, samples, 1))
    y = filt.step(x)[0, 100:, 0]
    filt.reset()
    return float(y.std())
