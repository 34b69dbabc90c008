"""The counter-based normal streams of fdd_envs.core.rng: distribution, independence, agreement."""

import numba
import numpy as np
import pytest
import scipy.stats

from fdd_envs.core.rng import NormalStreams, normal, normal_fast, normals_numpy


@numba.njit(cache=True)
def compiled(ctr, n):
    """``n`` normals of each stream in ``ctr`` ``(batch, S)`` by the scalar form, in the plant
    loop's order (sample, then signal), advancing the counters."""
    out = np.empty((ctr.shape[0], n, ctr.shape[1]))
    for b in range(ctr.shape[0]):
        for j in range(n):
            for k in range(ctr.shape[1]):
                out[b, j, k], ctr[b, k] = normal(ctr[b, k])
    return out


@numba.njit(cache=True)
def compiled_fast_first(ctr, n):
    """As :func:`compiled`, by the plant loop's route: the branch-free try, else the full draw."""
    out = np.empty((ctr.shape[0], n, ctr.shape[1]))
    for b in range(ctr.shape[0]):
        for j in range(n):
            for k in range(ctr.shape[1]):
                x, c, ok = normal_fast(ctr[b, k])
                if not ok:
                    x, c = normal(ctr[b, k])
                out[b, j, k], ctr[b, k] = x, c
    return out


def counters(seed, batch=4, width=8):
    return np.random.default_rng(seed).integers(0, 2**64, size=(batch, width), dtype=np.uint64)


@pytest.fixture(scope="module")
def draws():
    return compiled(counters(0), 25_000)  # 8e5 normals: ~200 from the tail, ~6000 from the wedges


def test_compiled_and_numpy_forms_agree_draw_for_draw(draws):
    ctr_a, ctr_b = counters(0), counters(0)
    a, b = compiled(ctr_a, 25_000), normals_numpy(ctr_b, np.ones(8), 25_000)
    np.testing.assert_array_equal(ctr_a, ctr_b)  # the same number of draws, rejections included
    np.testing.assert_array_equal(a[np.abs(a) < 3.6], b[np.abs(a) < 3.6])
    np.testing.assert_allclose(a, b, rtol=1e-14)  # the tail: log1p may differ in its last bit
    np.testing.assert_array_equal(a, draws)
    ctr_c = counters(0)
    np.testing.assert_array_equal(compiled_fast_first(ctr_c, 25_000), draws)
    np.testing.assert_array_equal(ctr_c, ctr_a)


def test_standard_normal_moments_and_shape(draws):
    x = draws.ravel()
    n = len(x)
    assert abs(x.mean()) < 5 / np.sqrt(n)
    assert abs(x.var() - 1) < 5 * np.sqrt(2 / n)
    assert abs(scipy.stats.skew(x)) < 5 * np.sqrt(6 / n)
    assert abs(scipy.stats.kurtosis(x)) < 5 * np.sqrt(24 / n)
    assert scipy.stats.kstest(x, "norm").pvalue > 1e-3
    for edge in (2.0, 3.0, 3.6541528853610088, 4.0):  # the tail beyond the base layer too
        p = 2 * scipy.stats.norm.sf(edge)
        assert abs((np.abs(x) > edge).mean() - p) < 5 * np.sqrt(p / n)


def test_streams_are_independent(draws):
    """No correlation between any two streams (copies or signals), nor within a stream at lag 1."""
    flat = draws.transpose(0, 2, 1).reshape(-1, draws.shape[1])  # (streams, draws)
    r = np.corrcoef(flat)
    off = r[~np.eye(len(r), dtype=bool)]
    assert np.abs(off).max() < 5 / np.sqrt(flat.shape[1])
    lag = [np.corrcoef(s[:-1], s[1:])[0, 1] for s in flat]
    assert np.abs(lag).max() < 5 / np.sqrt(flat.shape[1])


def test_same_counters_same_draws_however_cut():
    whole = compiled(counters(3), 300)
    ctr = counters(3)
    parts = np.concatenate([compiled(ctr, n) for n in (1, 99, 200)], axis=1)
    np.testing.assert_array_equal(whole, parts)
    assert not np.array_equal(whole, compiled(counters(4), 300))


def test_restart_seeds_each_copy_from_its_seed_and_a_quiet_signal_holds():
    sigma = np.array([1.0, 0.0, 2.0])
    a, b = NormalStreams.empty(3, sigma), NormalStreams.empty(3, sigma)
    a.restart(np.arange(3), [5, 6, 7])
    b.restart(np.array([1]), [6])
    np.testing.assert_array_equal(a.counters[1], b.counters[1])
    assert len(np.unique(a.counters)) == a.counters.size
    # the seeded generator's first draws, as before the raw PCG64 shortcut: the same episodes
    want = np.random.default_rng(7).integers(0, 2**64, size=3, dtype=np.uint64)
    np.testing.assert_array_equal(a.counters[2], want)
    before = a.counters.copy()
    w = normals_numpy(a.counters, sigma, 50)
    assert (w[:, :, 1] == 0).all() and (a.counters[:, 1] == before[:, 1]).all()
    assert (a.counters[:, [0, 2]] != before[:, [0, 2]]).all()
    unit = normals_numpy(before, np.ones(3), 50)
    np.testing.assert_array_equal(w[:, :, 2], 2.0 * unit[:, :, 2])  # scaled by its sigma
