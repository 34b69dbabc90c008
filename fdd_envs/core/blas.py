"""OpenBLAS on one thread, for the small linear algebra of a plant step or a diagnosis.

numpy and scipy each ship their own OpenBLAS, which by default wakes a worker thread per core for
every call, however small. For the matrices here (a 5x5 ``expm``, a few thousand rows of a dozen
columns) that costs more than it saves, and the woken threads then spin on the other cores: CPU
time that a second worker process or the env itself would have used.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Callable, Iterator

import numpy
import scipy


def _local_setters() -> list[Callable[[int], int]]:
    """``openblas_set_num_threads_local`` of numpy's and scipy's OpenBLAS, those found: each sets
    the calling thread's count and returns the one before."""
    found = []
    for package in (numpy, scipy):
        libs = os.path.join(os.path.dirname(os.path.dirname(package.__file__)), f"{package.__name__}.libs")
        for path in glob.glob(os.path.join(libs, "libscipy_openblas*.so*")):
            try:
                fn = ctypes.CDLL(path).openblas_set_num_threads_local
            except (OSError, AttributeError):
                continue
            fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
            found.append(fn)
    return found


_SETTERS = _local_setters()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run numpy's and scipy's OpenBLAS on this thread alone (this thread's setting only, put back
    after)."""
    previous = [set_threads(1) for set_threads in _SETTERS]
    try:
        yield
    finally:
        for set_threads, n in zip(_SETTERS, previous, strict=True):
            set_threads(n)


def use_one_blas_thread() -> None:
    """One OpenBLAS thread for the calling thread from now on (a worker process of a sweep)."""
    for set_threads in _SETTERS:
        set_threads(1)
