"""The diagnosers' per-sample code as plain numpy ran it before it was compiled or sliced
(kept here verbatim, apart from the names): the tests hold the compiled paths to these bits.

``numpy_paths(monkeypatch)`` swaps them in for the band bank and the CUSUM, so a test can run a
diagnoser step by step the way it ran before and compare its labels with the compiled one's.
"""

from __future__ import annotations

import numpy as np
import pywt

from agents.bank import bands
from agents.common import residuals
from agents.cusum import diagnoser as cusum


def cusum_path(z, k, start=None, cap=np.inf):
    T, m = z.shape
    gp, gm = (np.zeros(m), np.zeros(m)) if start is None else (start[0].copy(), start[1].copy())
    up, down = np.empty((T, m)), np.empty((T, m))
    for t in range(T):
        zt = z[t]
        ok = np.isfinite(zt)
        gp = np.where(ok, np.minimum(np.maximum(0.0, gp + zt - k), cap), gp)
        gm = np.where(ok, np.minimum(np.maximum(0.0, gm - zt - k), cap), gm)
        up[t], down[t] = gp, gm
    return up, down


def explain_away(self, labels, evidence):
    out = labels.copy()
    unknown = np.array([len(m) for m in self.models])
    for i in range(len(labels)):
        on = labels[i] != 0
        self.quiet = np.where(on, 0, self.quiet + 1)
        gone = ~on & (self.quiet >= self.s.memory)  # an alarm's start is kept through shorter gaps
        self.began = np.where(
            on, np.where(self.began < 0, self.t_first + i, self.began), np.where(gone, -1, self.began)
        )
        if on.sum() < 2:
            continue
        earlier = on[None, :] & (self.began[None, :] < self.began[:, None])  # [u, w]: w began before u
        strong = evidence[i][None, :] >= self.s.explain_away * evidence[i][:, None]
        hidden = on & (earlier & (strong | (labels[i] == unknown)[:, None])).any(axis=1)
        out[i] = np.where(hidden, 0, labels[i])
    return out


def hold(self, raw_labels):
    out = raw_labels.copy()
    for i in range(len(raw_labels)):
        row = raw_labels[i]
        holding = (row == 0) & (self.last != 0) & (self.since < self.s.hold)
        out[i] = np.where(holding, self.last, row)
        self.since = np.where(holding, self.since + 1, 0)
        self.last = np.where(holding, self.last, row)
    return out


def moving_mean_step(self, x, at=None):
    if self._buffer is None:
        self._buffer = np.zeros((x.shape[0], self.length - 1, *x.shape[2:]))
        self._count = np.full((x.shape[0], *x.shape[2:]), self.length, np.int64)
    n, L = x.shape[1], self.length
    data = np.concatenate([self._buffer, x], axis=1)
    self._buffer = data[:, data.shape[1] - (L - 1) :]
    csum = np.concatenate([np.zeros_like(data[:, :1]), np.cumsum(data, axis=1)], axis=1)
    j = np.arange(n) if at is None else np.asarray(at)
    ahead = (j + 1).reshape(1, len(j), *([1] * (x.ndim - 2)))
    count = np.clip(self._count[:, None] + ahead, 1, L)
    self._count = np.minimum(self._count + n, L)
    return (csum[:, L + j] - csum[:, j]) / count


def haar_last(self, data, n):
    c = np.concatenate([np.zeros_like(data[:, :1]), np.cumsum(data, axis=1)], axis=1)
    end = np.arange(data.shape[1] - n + 1, data.shape[1] + 1)  # cumsum index after each new sample

    def block_sum(width, back):
        return c[:, end - back] - c[:, end - back - width]

    top = 2**self.level
    out = block_sum(top, 0) / top
    for level in range(1, self.level + 1):
        half = 2 ** (level - 1)
        d = (block_sum(half, half) - block_sum(half, 0)) / 2 ** (level / 2)
        out = out - pywt.threshold(d, self.threshold, mode="soft") / 2 ** (level / 2)
    return out


def numpy_paths(monkeypatch) -> None:
    """The numpy code above in place of the compiled or sliced code, until ``monkeypatch`` undoes it."""
    monkeypatch.setattr(bands.BandFilter, "_explain_away", explain_away)
    monkeypatch.setattr(bands.BandFilter, "_hold", hold)
    monkeypatch.setattr(residuals.MovingMean, "step", moving_mean_step)
    monkeypatch.setattr(residuals.WaveletDenoiser, "_haar_last", haar_last)
    monkeypatch.setattr(cusum, "cusum_path", cusum_path)
