"""The ramps a fault's size may rise along, for the diagnosers that fit a fault's onset.

An incipient fault's size rises from nothing over samples no diagnoser is told; fitted at one
size while its ramp lasts, no mode fits it, and the mode whose signature happens to grow with the
ramp is named. Fitting each mode along the best of these ramps as well (1 sample: an abrupt
fault) takes that away. Shared by CUSUM's isolation and the bank's band decisions.
"""

from __future__ import annotations

import numpy as np

#: Rises [samples], 1 to 256 in steps of 1.41x (steps of 2x named short ramps worse, of 1.19x no better).
RISES = 2.0 ** (np.arange(17) / 2)


def ramp_weights(age: np.ndarray) -> np.ndarray:
    """``w = min(1, age / rise)`` for each of :data:`RISES`, ``(*age.shape, len(RISES))``: the size's
    share reached ``age`` samples into the fault (1 at its first sample)."""
    return np.minimum(1.0, np.asarray(age, dtype=np.float64)[..., None] / RISES)
