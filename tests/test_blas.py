import numpy as np
import pytest

from fdd_envs.core import blas


@pytest.fixture
def setters():
    if not blas._SETTERS:
        pytest.skip("no OpenBLAS of numpy's or scipy's found here")
    return blas._SETTERS


def test_one_blas_thread_runs_this_thread_on_one_and_puts_the_count_back(setters):
    before = [set_threads(3) for set_threads in setters]  # each returns the count it replaces
    with blas.one_blas_thread():
        inside = [set_threads(1) for set_threads in setters]
    after = [set_threads(n) for set_threads, n in zip(setters, before, strict=True)]
    assert inside == [1] * len(setters) and after == [3] * len(setters)


def test_the_same_products_on_one_thread(setters):
    rng = np.random.default_rng(0)
    a, b, y = rng.normal(size=(3000, 12)), rng.normal(size=(12, 8)), rng.normal(size=3000)
    many = a @ b, np.linalg.lstsq(a, y, rcond=None)[0]
    with blas.one_blas_thread():
        one = a @ b, np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_array_equal(one[0], many[0])
    np.testing.assert_allclose(one[1], many[1], rtol=1e-12)
