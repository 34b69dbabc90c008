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


@pytest.mark.parametrize(("p_healthy", "env"), [(None, SERIES), (0.9, SERIES), (None, "fdd_envs/AMB-v0")])
def test_random_predict_episode_gives_the_step_by_step_labels(p_healthy, env):
    """Episode after episode (each reseeds it), with K = 1 and K = 10 and five components."""
    d = RandomDiagnoser(seed=4, p_healthy=p_healthy).fit(env)
    twin = RandomDiagnoser(seed=4, p_healthy=p_healthy).fit(env)
    for episode in range(2):
        signals = np.zeros((d.schema.episode_length, len(d.schema.signals)))
        batch = d.predict_episode(signals)
        twin.reset()
        K = d.schema.decision_interval
        step = np.array([twin.predict(signals[: (n + 1) * K]) for n in range(len(signals) // K)])
        np.testing.assert_array_equal(batch, step, err_msg=f"episode {episode}")
        assert batch.shape == (len(signals) // K, d.n_components) and len(np.unique(batch)) > 1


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
    skewed = RandomDiagnoser(seed=2, p_healthy=0.7).fit(SERIES)
    skewed.reset()
    b = np.array([skewed.predict(None) for _ in range(4000)])
    np.testing.assert_allclose(np.bincount(b.ravel(), minlength=3) / b.size, [0.7, 0.15, 0.15], atol=0.02)
    healthy = AlwaysHealthy().fit(SERIES)
    assert list(healthy.predict(None)) == [0, 0]
    assert healthy.confidence()[0].tolist() == [1.0, 0.0, 0.0, 0.0]
