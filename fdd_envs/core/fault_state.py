"""The true modes and effective magnitudes of a block of samples, from a fault table's arrays.

A compiled loop over each copy's fault slots and only the samples each covers: the vector env
has a fault on in most copies for a third of an episode, and a numpy pass over
``(batch, n, slots)`` builds temporaries of that size at every step. The arithmetic is that of
the profiles in :mod:`fdd_envs.core.faults`.
"""

from __future__ import annotations

import numba
import numpy as np

INCIPIENT, INTERMITTENT = 1, 2  # indices into faults.PROFILES


@numba.njit(cache=True)
def fill_state(
    t0: np.ndarray,
    component: np.ndarray,
    mode: np.ndarray,
    onset: np.ndarray,
    end: np.ndarray,
    profile: np.ndarray,
    rise: np.ndarray,
    period: np.ndarray,
    on_samples: np.ndarray,
    magnitude: np.ndarray,
    neutral: np.ndarray,
    modes: np.ndarray,
    values: np.ndarray,
    on: np.ndarray,
) -> None:  # pragma: no cover (compiled)
    """Write the block's modes and magnitudes ``(batch, n, C)`` and which slots are on at some
    sample ``(batch, slots)`` (all three zeroed by the caller); slots with mode 0 are unused."""
    n = modes.shape[1]
    for b in range(mode.shape[0]):
        start = t0[b]
        for k in range(mode.shape[1]):
            if mode[b, k] == 0:
                continue
            c = component[b, k]
            for t in range(max(onset[b, k], start), min(end[b, k], start + n)):
                since = t - onset[b, k]
                if profile[b, k] == INTERMITTENT and since % period[b, k] >= on_samples[b, k]:
                    continue  # off for the rest of each period: healthy truth
                severity = min(max((since + 1) / rise[b, k], 0.0), 1.0) if profile[b, k] == INCIPIENT else 1.0
                modes[b, t - start, c] = mode[b, k]
                values[b, t - start, c] = neutral[b, k] + severity * (magnitude[b, k] - neutral[b, k])
                on[b, k] = True


@numba.njit(cache=True)
def fill_slots_on(
    t0: int,
    block: int,
    mode: np.ndarray,
    onset: np.ndarray,
    end: np.ndarray,
    profile: np.ndarray,
    period: np.ndarray,
    on_samples: np.ndarray,
    on: np.ndarray,
) -> None:  # pragma: no cover (compiled)
    """Which slots of copy 0 are on at some sample of each block of ``block`` samples from
    ``t0``: ``on`` ``(n_blocks, slots)``, zeroed by the caller. :func:`fill_state`'s ``on``
    block by block, for the single env, which simulates many blocks ahead in one call."""
    n = on.shape[0] * block
    for k in range(mode.shape[1]):
        if mode[0, k] == 0:
            continue
        for t in range(max(onset[0, k], t0), min(end[0, k], t0 + n)):
            since = t - onset[0, k]
            if profile[0, k] == INTERMITTENT and since % period[0, k] >= on_samples[0, k]:
                continue
            on[(t - t0) // block, k] = True
