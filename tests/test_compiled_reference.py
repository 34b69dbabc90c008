"""The diagnosers' compiled and sliced per-sample code against the numpy it replaced
(tests/numpy_reference.py): the same bits on random streams fed in blocks."""

import itertools
from types import SimpleNamespace

import numpy as np
import numpy_reference as ref
import pytest

from agents.bank.bands import BandFilter
from agents.common.residuals import MovingMean, WaveletDenoiser
from agents.cusum.stats import cusum_path


def test_the_compiled_cusum_gives_the_numpy_recursions_bits():
    rng = np.random.default_rng(0)
    z = rng.normal(0.3, 1.5, (500, 3))
    z[rng.random(z.shape) < 0.1] = np.nan  # missing samples leave the statistics as they were
    start = np.abs(rng.normal(size=(2, 3)))
    for kwargs in ({}, {"start": start}, {"start": start, "cap": 4.0}):
        got, want = cusum_path(z, 0.5, **kwargs), ref.cusum_path(z, 0.5, **kwargs)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    assert not (start == 0).any()  # the start is not written to


def _filter(rng, U=4):
    models = [np.arange(m) for m in rng.integers(2, 5, U)]
    return SimpleNamespace(
        models=models,
        began=np.full(U, -1),
        quiet=np.zeros(U, np.int64),
        t_first=0,
        last=np.zeros(U, np.int64),
        since=np.zeros(U, np.int64),
        s=SimpleNamespace(explain_away=2.0, hold=3, memory=15),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_explain_away_and_hold_give_the_numpy_loops_labels(seed):
    """Random runs of labels on several units at once (unknowns among them), in blocks of
    uneven lengths: the state carried between blocks must come out the same too."""
    rng = np.random.default_rng(seed)
    fast, slow = _filter(rng), _filter(np.random.default_rng(seed))
    U, T = len(fast.models), 3000
    unknown = np.array([len(m) for m in fast.models])
    runs = np.repeat(rng.random((T // 20, U)) < 0.4, 20, axis=0)  # alarms lasting a while
    labels = np.where(runs, rng.integers(1, 6, (T, U)), 0)
    labels = np.where(labels == 5, unknown, np.minimum(labels, unknown))
    labels[rng.random(labels.shape) < 0.05] = 0  # gaps the hold bridges
    evidence = rng.exponential(1.0, (T, U))
    evidence[rng.random(evidence.shape) < 0.02] = np.nan
    cuts = np.unique(np.r_[0, rng.integers(0, T, 12), T])
    got, want = [], []
    for a, b in itertools.pairwise(cuts):
        fast.t_first = slow.t_first = a
        got.append(BandFilter._hold(fast, BandFilter._explain_away(fast, labels[a:b], evidence[a:b])))
        want.append(ref.hold(slow, ref.explain_away(slow, labels[a:b], evidence[a:b])))
    got, want = np.concatenate(got), np.concatenate(want)
    np.testing.assert_array_equal(got, want)
    assert (got != labels).any() and (labels != 0).sum(axis=1).max() >= 2  # both rules acted
    for name in ("began", "quiet", "last", "since"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))


@pytest.mark.parametrize("length", [1, 7, 64])
def test_the_moving_mean_on_slices_gives_the_gathered_means_bits(length):
    rng = np.random.default_rng(length)
    x = rng.normal(size=(3, 400, 2, 2))
    fast, slow = MovingMean(length), MovingMean(length)
    cuts = [0, 1, 5, 90, 91, 300, 400]
    for a, b in itertools.pairwise(cuts):
        np.testing.assert_array_equal(fast.step(x[:, a:b]), ref.moving_mean_step(slow, x[:, a:b]))
        if a == 90:  # a restart: the general path again until the window refills
            where = np.array([[True, False], [False, False]])
            fast.restart(where)
            slow.restart(where)


def test_the_haar_denoiser_on_slices_gives_the_gathered_bits():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((2, 300, 3)) * 2
    x[:, 150:] += 5.0
    fast, slow = WaveletDenoiser(16, "haar", 2), WaveletDenoiser(16, "haar", 2)
    for a, b in ((0, 1), (1, 100), (100, 300)):
        data = np.concatenate([np.zeros((2, 15, 3)), x[:, :b]], axis=1)
        np.testing.assert_array_equal(fast._haar_last(data, b - a), ref.haar_last(slow, data, b - a))
