import numpy as np
import scipy

from fdd_envs.core import blas


def _bundled_openblas() -> int:
    """How many of numpy and scipy were built with the OpenBLAS their wheels bundle."""
    return sum(
        m.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"] == "scipy-openblas" for m in (np, scipy)
    )


def test_the_bundled_openblas_of_numpy_and_scipy_is_found():
    # A numpy or scipy built on another BLAS (MKL, a system OpenBLAS) has no such library: there
    # one_blas_thread leaves the threads alone. The wheels this project installs bundle it.
    assert len(blas._SETTERS) == _bundled_openblas()


def test_one_blas_thread_runs_this_thread_on_one_and_puts_the_count_back():
    # With another BLAS there is no setter (the test above) and the context sets nothing.
    setters = blas._SETTERS
    before = [set_threads(3) for set_threads in setters]  # each returns the count it replaces
    with blas.one_blas_thread():
        inside = [set_threads(1) for set_threads in setters]
    after = [set_threads(n) for set_threads, n in zip(setters, before, strict=True)]
    assert inside == [1] * len(setters) and after == [3] * len(setters)


def test_the_same_products_on_one_thread():
    rng = np.random.default_rng(0)
    a, b, y = rng.normal(size=(3000, 12)), rng.normal(size=(12, 8)), rng.normal(size=3000)
    many = a @ b, np.linalg.lstsq(a, y, rcond=None)[0]
    with blas.one_blas_thread():
        one = a @ b, np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_array_equal(one[0], many[0])
    np.testing.assert_allclose(one[1], many[1], rtol=1e-12)
