"""Noise set by signal-to-noise ratio, and per-copy noise streams.

``sigma = full_scale * 10**(-snr_db / 20)``: the SNR is in dB of a signal's declared full
scale, per noise group (a plant declares which group each signal belongs to).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fdd_envs.core.config import check_float
from fdd_envs.core.schema import Signal

SNR_RANGE = (0.0, 200.0)  # dB; 200 dB is far below float64 resolution of any full scale


def snr_to_sigma(full_scale: float | np.ndarray, snr_db: float | None) -> float | np.ndarray:
    """Standard deviation of white noise at ``snr_db`` against ``full_scale``; 0 for ``None``."""
    if snr_db is None:
        return 0.0 * np.asarray(full_scale)
    return full_scale * 10.0 ** (-snr_db / 20.0)


def resolve_snr(snr_db: Any, groups: Sequence[str]) -> dict[str, float | None]:
    """Per-group SNR from one number, ``None`` (noise-free) or a ``{group: dB}`` mapping.

    A mapping need not name every group; groups left out are noise-free.
    """
    if snr_db is None or isinstance(snr_db, (int, float, np.number)):
        value = None if snr_db is None else check_float("snr_db", snr_db, *SNR_RANGE)
        return {g: value for g in groups}
    if not isinstance(snr_db, Mapping):
        raise ValueError(f"snr_db must be a number (dB), None or a mapping group -> dB, got {snr_db!r}")
    unknown = set(snr_db) - set(groups)
    if unknown:
        raise ValueError(f"snr_db names unknown noise groups {sorted(unknown)}; allowed: {', '.join(groups)}")
    return {g: None if snr_db.get(g) is None else check_float(f"snr_db[{g!r}]", snr_db[g], *SNR_RANGE) for g in groups}


def signal_sigmas(signals: Sequence[Signal], snr_db: Any) -> np.ndarray:
    """Noise sigma of every signal, shape ``(n_signals,)``."""
    groups = tuple(dict.fromkeys(s.group for s in signals))
    snr = resolve_snr(snr_db, groups)
    return np.array([snr_to_sigma(s.full_scale, snr[s.group]) for s in signals], dtype=np.float64)


class NoiseStream:
    """Standard-normal draws for one env copy, taken in blocks of any size.

    Draws are made ``chunk`` rows at a time and handed out in order, so a copy sees the same
    noise whatever the decision interval or the number of copies beside it, at one
    generator call per ``chunk`` samples rather than one per step.
    """

    def __init__(self, rng: np.random.Generator, width: int, chunk: int = 4096):
        self._rng, self._width, self._chunk = rng, width, chunk
        self._buffer = np.empty((0, width))
        self._pos = 0

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` rows, shape ``(n, width)``."""
        out = np.empty((n, self._width))
        filled = 0
        while filled < n:
            if self._pos == len(self._buffer):
                self._buffer = self._rng.standard_normal((self._chunk, self._width))
                self._pos = 0
            k = min(n - filled, len(self._buffer) - self._pos)
            out[filled : filled + k] = self._buffer[self._pos : self._pos + k]
            filled += k
            self._pos += k
        return out
