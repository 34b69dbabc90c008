"""Counter-based normal streams for noise drawn inside a compiled plant loop.

Each (copy, signal) pair owns one stream: a 64-bit counter stepped by the golden gamma and
hashed by SplitMix64's finaliser (a counter-based generator; it passes BigCrush), turned into
standard normals by the 256-layer ziggurat (Marsaglia and Tsang 2000, the layout numpy uses).

Why not numpy's generators: a compiled loop cannot step 1024 numpy ``Generator`` objects at
one call per block, and drawing the normals with numpy first cost more than the plant itself,
where draws inside the plant's loop overlap its latency-bound chain. No new dependency: numba
was one.

A stream is a function of its counter alone, so a copy's noise does not depend on the copies
beside it, on the block size, on the fault scenario or on other signals' SNR. Counters start
at random 64-bit values: two streams overlap within 1e8 draws with odds ~1e-11 per pair.

:func:`normal` (with :func:`normal_fast`, its branch-free first try) is the scalar form for
compiled loops; :func:`normals_numpy` the same algorithm vectorised over streams, for the
plain-numpy backend (they agree draw for draw).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

try:
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover

    def register_jitable(fn=None, **_):
        return fn if fn is not None else (lambda f: f)


GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S8, _S11, _S27, _S30, _S31 = (np.uint64(k) for k in (8, 11, 27, 30, 31))
_LOW8, _ONE, _MASK52 = np.uint64(0xFF), np.uint64(1), np.uint64((1 << 52) - 1)
_ZIG_R = 3.6541528853610088  # right edge of the base layer
_ZIG_V = 0.00492867323399  # area of each layer
_INV_R = 1.0 / _ZIG_R
_TO_UNIT = 2.0**-53


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ki`` (52-bit thresholds), ``wi`` (x per 52-bit unit), ``fi`` (density) of the 256 layers."""
    m1 = 2.0**52
    ki, wi, fi = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    dn = tn = _ZIG_R
    q = _ZIG_V / np.exp(-0.5 * dn * dn)
    ki[0], wi[0], wi[255] = np.uint64(dn / q * m1), q / m1, dn / m1
    fi[0], fi[255] = 1.0, np.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = np.sqrt(-2.0 * np.log(_ZIG_V / dn + np.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64(dn / tn * m1)
        tn = dn
        fi[i], wi[i] = np.exp(-0.5 * dn * dn), dn / m1
    return ki, wi, fi


KI, WI, FI = _ziggurat_tables()


@register_jitable(inline="always")
def mix64(z):
    """SplitMix64's finaliser: a bijective 64-bit hash (scalar or array of uint64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@register_jitable
def normal_fast(c):
    """The next draw's fast path without a branch: ``(x, advanced counter, ok)``; where not
    ``ok`` (0.7% of draws), :func:`normal` from the same counter gives the draw. Compiled code
    then checks 8 signals' draws with one branch, not 8 loops."""
    c = c + GAMMA
    r = mix64(c)
    idx = np.intp(r & _LOW8)
    r = r >> _S8
    rabs = np.int64((r >> _ONE) & _MASK52)
    x = rabs * WI[idx]
    x = -x if r & _ONE else x
    return x, c, rabs < np.int64(KI[idx])


@register_jitable
def normal(c):
    """The next standard normal of the stream at counter ``c``, and the advanced counter.

    For compiled code (scalars in registers); :func:`normals_numpy` is the array form.
    """
    while True:
        c += GAMMA
        r = mix64(c)
        idx = np.intp(r & _LOW8)
        r = r >> _S8
        rabs = np.int64((r >> _ONE) & _MASK52)  # < 2**52: exact in a float64
        x = rabs * WI[idx]
        if r & _ONE:
            x = -x
        if rabs < np.int64(KI[idx]):  # 99.3% of draws end here
            break
        if idx == 0:  # the tail beyond the base layer
            while True:
                c += GAMMA
                xx = -_INV_R * np.log1p(-np.float64(mix64(c) >> _S11) * _TO_UNIT)
                c += GAMMA
                yy = -np.log1p(-np.float64(mix64(c) >> _S11) * _TO_UNIT)
                if yy + yy > xx * xx:
                    break
            x = -(_ZIG_R + xx) if (rabs >> 8) & 1 else _ZIG_R + xx
            break
        c += GAMMA
        u = np.float64(mix64(c) >> _S11) * _TO_UNIT
        if (FI[idx - 1] - FI[idx]) * u + FI[idx] < np.exp(-0.5 * (x * x)):
            break
    return x, c


def _unit(c: np.ndarray) -> np.ndarray:
    return (mix64(c) >> _S11).astype(np.float64) * _TO_UNIT


def _normals_once(c: np.ndarray) -> np.ndarray:
    """One normal from each stream in the 1-d counter array ``c`` (advanced in place)."""
    out = np.empty(len(c))
    todo = np.arange(len(c))
    while len(todo):
        cc = c[todo] + GAMMA
        r = mix64(cc)
        idx = (r & _LOW8).astype(np.intp)
        r = r >> _S8
        rabs = ((r >> _ONE) & _MASK52).astype(np.int64)
        x = rabs * WI[idx]
        x = np.where((r & _ONE).astype(bool), -x, x)
        done = rabs < KI[idx].astype(np.int64)
        tail, wedge = ~done & (idx == 0), np.flatnonzero(~done & (idx > 0))
        if len(wedge):
            cc[wedge] += GAMMA
            i = idx[wedge]
            done[wedge] = (FI[i - 1] - FI[i]) * _unit(cc[wedge]) + FI[i] < np.exp(-0.5 * (x[wedge] * x[wedge]))
        for t in np.flatnonzero(tail):  # ~1 in 4000 draws: one stream at a time
            ct = cc[t : t + 1]
            while True:
                ct += GAMMA
                xx = -_INV_R * np.log1p(-_unit(ct))
                ct += GAMMA
                yy = -np.log1p(-_unit(ct))
                if (yy + yy > xx * xx)[0]:
                    break
            cc[t] = ct[0]
            x[t] = -(_ZIG_R + xx[0]) if (rabs[t] >> 8) & 1 else _ZIG_R + xx[0]
            done[t] = True
        c[todo] = cc
        out[todo[done]] = x[done]
        todo = todo[~done]
    return out


def normals_numpy(ctr: np.ndarray, sigma: np.ndarray, n: int) -> np.ndarray:
    """``n`` samples of scaled noise ``(batch, n, S)`` from counters ``ctr`` ``(batch, S)``,
    advanced in place; streams of a signal with ``sigma == 0`` are neither drawn nor advanced."""
    out = np.zeros((ctr.shape[0], n, ctr.shape[1]))
    keep = np.flatnonzero(sigma > 0)
    c = ctr[:, keep].reshape(-1)
    for j in range(n):
        out[:, j, keep] = _normals_once(c).reshape(len(ctr), len(keep)) * sigma[keep]
    ctr[:, keep] = c.reshape(len(ctr), len(keep))
    return out


@dataclass
class NormalStreams:
    """Counters of the noise streams of a batch: ``(batch, n_signals)`` uint64, and the sigmas."""

    counters: np.ndarray
    sigma: np.ndarray

    @classmethod
    def empty(cls, batch: int, sigma: np.ndarray) -> NormalStreams:
        return cls(np.zeros((batch, len(sigma)), np.uint64), np.ascontiguousarray(sigma, np.float64))

    def restart(self, idx: np.ndarray, seeds: Sequence[int]) -> None:
        """New streams for copies ``idx``, their counters the first raw draws of a PCG64 seeded
        ``seeds`` (one per copy; what ``default_rng(seed).integers(0, 2**64, n, uint64)`` gives,
        without the generator's set-up: half the cost of a restart's noise)."""
        n = self.counters.shape[1]
        for i, seed in zip(idx, seeds, strict=True):
            self.counters[i] = np.random.PCG64(seed).random_raw(n)

    def select(self, idx: np.ndarray | slice) -> NormalStreams:
        """The streams of copies ``idx``: a view for a slice (advanced in place), else a copy."""
        return NormalStreams(np.ascontiguousarray(self.counters[idx]), self.sigma)
