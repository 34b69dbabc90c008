"""Alarms that start and end only once confirmed: over ``n`` decisions in a row.

A policy or classifier asked at every sample flips now and then for one decision; on a healthy
plant each flip is a false alarm. Asking for ``n`` decisions in a row that name some fault before
a component's alarm starts, and ``n`` that name none before it ends, removes single flips at a
cost of ``n - 1`` decisions of delay at each start and end. While the alarm is on, the label is
the fault the latest decision named (a decision that names none keeps the last one named).
:func:`confirmed` does it over a whole episode, :class:`Confirmer` one decision at a time, with
the same labels.
"""

from __future__ import annotations

import numpy as np


def _runs(x: np.ndarray) -> np.ndarray:
    """Per column, how many decisions in a row up to each one ``x`` has had its value."""
    t = np.arange(len(x))[:, None]
    change = np.ones(x.shape, bool)
    change[1:] = x[1:] != x[:-1]
    return t - np.maximum.accumulate(np.where(change, t, 0), axis=0) + 1


def _filled(values: np.ndarray, where: np.ndarray, first: np.ndarray | int = 0) -> np.ndarray:
    """Per column, at each decision the value at the latest decision where ``where`` (``first`` before any)."""
    t = np.arange(len(values))[:, None]
    last = np.maximum.accumulate(np.where(where, t, -1), axis=0)
    out = np.take_along_axis(values, np.maximum(last, 0), axis=0)
    return np.where(last < 0, first, out)


def confirmed(raw: np.ndarray, n: int) -> np.ndarray:
    """Per column of ``raw (decisions, C)`` (0: healthy), the labels given (see the module)."""
    raw = np.asarray(raw, np.int64)
    faulty = raw != 0
    alarm = _filled(faulty, _runs(faulty) >= n, False)
    return np.where(alarm, _filled(raw, faulty), 0)


class Confirmer:
    """:func:`confirmed` one decision at a time."""

    def __init__(self, n: int, n_components: int):
        self.n = n
        self.given = np.zeros(n_components, np.int64)
        self._named = np.zeros(n_components, np.int64)  # the last fault a decision named
        self._faulty = np.zeros(n_components, bool)  # whether the last decision named one
        self._run = np.zeros(n_components, np.int64)  # decisions in a row with that
        self._fresh = True

    def push(self, raw: np.ndarray) -> np.ndarray:
        """The labels given after a decision whose labels are ``raw (C,)``."""
        raw = np.asarray(raw, np.int64)
        faulty = raw != 0
        self._run = np.where((faulty == self._faulty) & ~self._fresh, self._run + 1, 1)
        self._fresh = False
        self._faulty = faulty
        self._named = np.where(faulty, raw, self._named)
        alarm = np.where(self._run >= self.n, faulty, self.given != 0)
        self.given = np.where(alarm, self._named, 0)
        return self.given.copy()

    def episode(self, raw: np.ndarray) -> np.ndarray:
        """The labels given after each of the decisions ``raw (decisions, C)`` from a fresh
        start, leaving the state :meth:`push` would have left."""
        if not self._fresh:
            raise RuntimeError("Confirmer.episode needs a fresh Confirmer")
        raw = np.asarray(raw, np.int64)
        out = confirmed(raw, self.n)
        if len(raw):
            faulty = raw != 0
            self._run = _runs(faulty)[-1]
            self._faulty = faulty[-1].copy()
            self._named = _filled(raw, faulty)[-1]
            self.given = out[-1].copy()
            self._fresh = False
        return out
