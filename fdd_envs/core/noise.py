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


class NoiseBank:
    """Standard-normal noise for a batch of copies, each from its own generator.

    Each copy draws ``chunk`` rows at a time into one shared buffer, and blocks are taken from
    it in order. A generator's normals do not depend on how the draws are split, so a copy
    sees the same noise whatever the chunk, the decision interval or the copies beside it;
    the chunk is a multiple of the block size, so a block never straddles two draws, and one
    draw per copy serves many steps.
    """

    def __init__(self, batch: int, width: int, block: int, rows: int = 1024):
        self.block, self.chunk = block, block * -(-rows // block)
        self.buffer = np.zeros((batch, self.chunk, width))
        self.pos = np.full(batch, self.chunk)  # rows used; == chunk: empty
        self.rngs: list[np.random.Generator | None] = [None] * batch

    def restart(self, idx: np.ndarray, seeds: Sequence[int]) -> None:
        """New generators for copies ``idx``, seeded ``seeds``, their buffers emptied."""
        for i, seed in zip(idx, seeds, strict=True):
            self.rngs[i] = np.random.default_rng(seed)
        self.pos[idx] = self.chunk

    def take(self, idx: np.ndarray | slice, scale: np.ndarray | float = 1.0) -> np.ndarray:
        """The next ``block`` rows of copies ``idx`` times ``scale``, a new ``(b, block, width)`` array."""
        pos = self.pos[idx]
        for i in np.arange(len(self.pos))[idx][pos >= self.chunk]:
            self.buffer[i] = self.rngs[i].standard_normal(self.buffer.shape[1:])
            self.pos[i] = 0
        pos = self.pos[idx].copy()  # a slice would give a view that the next line moves
        self.pos[idx] = pos + self.block
        p = int(pos[0])
        if (pos == p).all():
            return self.buffer[idx, p : p + self.block] * scale
        rows = pos[:, None] + np.arange(self.block)[None, :]
        return self.buffer[np.arange(len(self.pos))[idx][:, None], rows] * scale

    def draw(self, i: int, n: int, scale: np.ndarray | float = 1.0) -> np.ndarray:
        """The next ``n`` rows of copy ``i`` times ``scale``, ``(n, width)``, any ``n``: what
        blocks taken in turn would give (the buffer refills at the same rows either way)."""
        parts = [np.zeros((0, self.buffer.shape[2]))]
        while n > 0:
            if self.pos[i] >= self.chunk:
                self.buffer[i] = self.rngs[i].standard_normal(self.buffer.shape[1:])
                self.pos[i] = 0
            p = int(self.pos[i])
            m = min(n, self.chunk - p)
            parts.append(self.buffer[i, p : p + m] * scale)  # a copy: a refill overwrites the buffer
            self.pos[i] = p + m
            n -= m
        return parts[-1] if len(parts) == 2 else np.concatenate(parts)
