import numpy as np
import pytest

from agents.common.confirm import Confirmer, confirmed


def test_an_alarm_starts_and_ends_after_n_decisions_in_a_row():
    raw = np.array([0, 1, 0, 1, 2, 0, 1, 0, 0, 0])[:, None]
    # 1 alone is a flip; 1, 2 start the alarm on the latest fault named (2); one healthy decision
    # keeps it, and the next fault named (1) is given at once; two healthy decisions end it.
    np.testing.assert_array_equal(confirmed(raw, 2)[:, 0], [0, 0, 0, 0, 2, 2, 1, 1, 0, 0])
    np.testing.assert_array_equal(confirmed(raw, 3)[:, 0], [0] * 10)
    np.testing.assert_array_equal(confirmed(raw, 1), raw)


def test_columns_are_confirmed_apart():
    raw = np.array([[1, 0], [1, 2], [0, 2], [0, 2]])
    np.testing.assert_array_equal(confirmed(raw, 2), [[0, 0], [1, 0], [1, 2], [0, 2]])


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_one_decision_at_a_time_gives_the_episode_labels_and_state(n):
    rng = np.random.default_rng(n)
    for _ in range(100):
        raw = rng.integers(0, 3, (int(rng.integers(0, 40)), 2)) * (rng.random((1, 2)) < 0.7)
        step, batch = Confirmer(n, 2), Confirmer(n, 2)
        stepped = np.array([step.push(r) for r in raw]).reshape(-1, 2)
        np.testing.assert_array_equal(batch.episode(raw), stepped)
        for r in rng.integers(0, 3, (8, 2)):  # and both go on alike
            np.testing.assert_array_equal(batch.push(r), step.push(r))


def test_an_episode_needs_a_fresh_confirmer():
    c = Confirmer(2, 1)
    c.push(np.array([1]))
    with pytest.raises(RuntimeError, match="needs a fresh Confirmer"):
        c.episode(np.zeros((3, 1), np.int64))
