import numpy as np
import pytest

from agents import ENTRY_POINT_GROUP, available, diagnoser_class, make_diagnoser
from agents.baselines import AlwaysHealthy, RandomDiagnoser
from agents.cusum import CusumDiagnoser

from conftest import SERIES


def test_short_names_and_module_paths():
    assert diagnoser_class("cusum") is CusumDiagnoser
    assert diagnoser_class("agents.baselines:AlwaysHealthy") is AlwaysHealthy
    assert isinstance(make_diagnoser("random", seed=3), RandomDiagnoser)
    assert {"always-healthy", "random", "cusum"} <= set(available())
    assert ENTRY_POINT_GROUP == "fdd_bench.diagnosers"


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("nope", "unknown diagnoser 'nope'; known: always-healthy, random, cusum"),
        ("no_such_module:X", "cannot import module 'no_such_module'"),
        ("agents.baselines:Nope", "has no 'Nope'"),
        ("agents.baselines:np", "is not a class"),
        ("agents.base:Budget", "is not a diagnoser: it has no fit"),
    ],
)
def test_lookup_errors(name, message):
    with pytest.raises(ValueError, match=message):
        diagnoser_class(name)


def test_bad_params():
    with pytest.raises(ValueError, match="does not take these parameters"):
        make_diagnoser("cusum", windoww=3)


def test_random_is_uniform_and_reproducible():
    d = RandomDiagnoser(seed=1).fit(SERIES)
    d.reset()
    a = np.array([d.predict(None) for _ in range(3000)])
    d2 = RandomDiagnoser(seed=1).fit(SERIES)
    d2.reset()
    np.testing.assert_array_equal(a[:50], np.array([d2.predict(None) for _ in range(50)]))
    counts = np.bincount(a[:, 0], minlength=3) / 3000
    np.testing.assert_allclose(counts, 1 / 3, atol=0.04)
    assert a.max() <= 2  # never 'unknown'
    healthy = AlwaysHealthy().fit(SERIES)
    assert list(healthy.predict(None)) == [0, 0]
    assert healthy.confidence()[0].tolist() == [1.0, 0.0, 0.0, 0.0]
