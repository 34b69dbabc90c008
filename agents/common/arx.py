"""Linear ARX models of a component, fitted by least squares.

Per output ``y``: ``y[t] = sum_i a_i y[t-i] + sum_j b_j . x[t-j] + c`` with lags ``i = 1..na``
of that output and ``j = 0..nb`` of every input (lag 0 is allowed: both are measured at
sample t). The one-step residual detects; the simulated (output-error) response, which sees
only the inputs, tells how a fault changes the output.

The ``*_batch`` methods take ``(n, T, m)`` stacks of equally long windows (a vector env's
copies) and give what the per-window methods give for each, in a few numpy calls instead of
a Python loop over the copies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter, lfiltic


def lagged(signals: np.ndarray, lags: Sequence[int]) -> np.ndarray:
    """Columns ``signals[t - lag]`` for each lag (NaN before the start), shape ``(T, m * len(lags))``."""
    T, m = signals.shape
    out = np.full((T, m * len(lags)), np.nan)
    for k, lag in enumerate(lags):
        out[lag:, k * m : (k + 1) * m] = signals[: T - lag] if lag else signals
    return out


def lagged_batch(signals: np.ndarray, max_lag: int) -> np.ndarray:
    """``out[k, t, j] = signals[k, t - j]`` for lags ``j = 0..max_lag`` (NaN before the start),
    ``(n, T, max_lag + 1, m)`` from ``(n, T, m)``: the lag products of every window become one
    ``einsum``."""
    n, T, m = signals.shape
    out = np.full((n, T, max_lag + 1, m), np.nan)
    for j in range(max_lag + 1):
        out[:, j:, j] = signals[:, : T - j]
    return out


def all_pole_zi(a: np.ndarray, past: np.ndarray) -> np.ndarray:
    """``lfiltic([1.0], a, p)`` for every row ``p`` of ``past``, ``(n, len(a) - 1)``: the initial
    states with which one ``lfilter([1.0], a, x, axis=1, zi=...)`` starts every window from its own past.

    ``past``: ``(n, L)`` outputs, newest first (zeros beyond ``L``, as lfiltic pads). lfiltic's own
    sums for ``b = [1]`` and ``a[0] = 1``, ``zi[m] = -sum(a[m+1:] * y[:N-m])``, over the rows at once.
    """
    N = len(a) - 1
    y = np.zeros((len(past), N))
    y[:, : min(N, past.shape[1])] = past[:, :N]
    zi = np.zeros((len(past), N))
    for m in range(N):
        zi[:, m] -= (a[m + 1 :] * y[:, : N - m]).sum(axis=1)
    return zi


@dataclass
class ArxModel:
    """Least-squares ARX model; ``theta[:, o]``: output lags of ``o``, input lags, constant."""

    na: int
    nb: int
    theta: np.ndarray | None = field(default=None, repr=False)  # (na + (nb + 1) n_in + 1, n_out)

    @property
    def max_lag(self) -> int:
        return max(self.na, self.nb)

    def _input_part(self, inputs: np.ndarray) -> np.ndarray:
        """``sum_j b_j . x[t-j] + c`` per output, ``(T, n_out)``."""
        phi_x = np.hstack([lagged(inputs, range(self.nb + 1)), np.ones((len(inputs), 1))])
        return phi_x @ self.theta[self.na :]

    def fit(self, inputs: Sequence[np.ndarray], outputs: Sequence[np.ndarray], start: int = 0) -> ArxModel:
        """Fit on episodes (lists of ``(T, n_in)`` and ``(T, n_out)``), from sample ``start`` on."""
        n_out = outputs[0].shape[1]
        thetas = []
        for o in range(n_out):
            rows, targets = [], []
            for x, y in zip(inputs, outputs, strict=True):
                phi = np.hstack(
                    [
                        lagged(y[:, o : o + 1], range(1, self.na + 1)),
                        lagged(x, range(self.nb + 1)),
                        np.ones((len(x), 1)),
                    ]
                )
                phi, target = phi[start:], y[start:, o]
                ok = np.isfinite(phi).all(axis=1) & np.isfinite(target)
                rows.append(phi[ok])
                targets.append(target[ok])
            phi, target = np.vstack(rows), np.concatenate(targets)
            if len(phi) < 3 * phi.shape[1]:
                raise ValueError(f"ARX fit needs at least {3 * phi.shape[1]} samples, got {len(phi)}")
            # Scale columns so that the constant and small-signal lags are weighed alike.
            scale = np.maximum(np.abs(phi).max(axis=0), 1e-12)
            theta, *_ = np.linalg.lstsq(phi / scale, target, rcond=None)
            thetas.append(theta / scale)
        self.theta = np.stack(thetas, axis=1)
        return self

    def residual(self, inputs: np.ndarray, outputs: np.ndarray) -> np.ndarray:
        """One-step prediction error ``y - y_hat``, ``(T, n_out)`` (NaN until the lags fill)."""
        self._check()
        pred = self._input_part(inputs)
        for o in range(outputs.shape[1]):
            pred[:, o] += lagged(outputs[:, o : o + 1], range(1, self.na + 1)) @ self.theta[: self.na, o]
        return outputs - pred

    def simulate(self, inputs: np.ndarray, outputs: np.ndarray, start: int) -> np.ndarray:
        """The model's output from ``start`` on, driven by the inputs alone.

        Before ``start`` it is the measured output, which also gives the initial conditions.
        """
        self._check()
        drive = self._input_part(inputs)
        sim = outputs.astype(np.float64).copy()
        if start >= len(outputs):
            return sim
        for o in range(outputs.shape[1]):
            den = np.r_[1.0, -self.theta[: self.na, o]]
            past = outputs[max(0, start - self.na) : start, o][::-1]
            zi = lfiltic([1.0], den, past) if self.na else None
            u = np.nan_to_num(drive[start:, o])
            sim[start:, o] = lfilter([1.0], den, u, zi=zi)[0] if self.na else u
        return sim

    def _input_part_batch(self, inputs: np.ndarray, start: int = 0) -> np.ndarray:
        """:meth:`_input_part` of ``(n, T, n_in)`` windows from row ``start`` on, ``(n, T - start, n_out)``."""
        b = self.theta[self.na : -1].reshape(self.nb + 1, inputs.shape[2], -1)  # (lag, input, output)
        return np.einsum("ktji,jio->kto", lagged_batch(inputs, self.nb)[:, start:], b) + self.theta[-1]

    def drive_batch(self, inputs: np.ndarray) -> np.ndarray:
        """The inputs' part of the one-step prediction of ``(n, T, n_in)`` windows, ``(n, T, n_out)``:
        what a gain fault of the output scales in the one-step residual (``r = (g - 1)`` times it)."""
        self._check()
        return self._input_part_batch(inputs)

    def residual_batch(self, inputs: np.ndarray, outputs: np.ndarray, drive: np.ndarray | None = None) -> np.ndarray:
        """:meth:`residual` of ``(n, T, ·)`` windows at once, ``(n, T, n_out)`` (``drive``: their
        :meth:`drive_batch`, if already at hand)."""
        self._check()
        pred = self._input_part_batch(inputs) if drive is None else drive.copy()
        pred += np.einsum("ktjo,jo->kto", lagged_batch(outputs, self.na)[:, :, 1:], self.theta[: self.na])
        return outputs - pred

    def simulate_batch(
        self, inputs: np.ndarray, outputs: np.ndarray, start: int, drive: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`simulate` of ``(n, T, ·)`` windows at once: one ``lfilter`` per output over all of
        them (``drive``: their :meth:`drive_batch`, if already at hand)."""
        self._check()
        sim = outputs.astype(np.float64)  # a copy
        if start >= outputs.shape[1]:
            return sim
        drive = np.nan_to_num(self._input_part_batch(inputs, start) if drive is None else drive[:, start:])
        if not self.na:
            sim[:, start:] = drive
            return sim
        for o in range(outputs.shape[2]):
            den = np.concatenate([[1.0], -self.theta[: self.na, o]])
            past = outputs[:, max(0, start - self.na) : start, o][:, ::-1]
            sim[:, start:, o] = lfilter([1.0], den, drive[:, :, o], axis=1, zi=all_pole_zi(den, past))[0]
        return sim

    def _check(self) -> None:
        if self.theta is None:
            raise RuntimeError("fit the ARX model first")
