"""The compiled held-label reward against the array form it replaced in the env's step."""

import numpy as np
import pytest

from fdd_envs.core.reward import held_reward, label_reward


@pytest.mark.parametrize("weights", [{"false_alarm": 0.0, "missed": 0.0}, {"false_alarm": 0.5, "missed": 2.0}])
def test_held_reward_equals_label_reward_of_the_held_truth(weights):
    rng = np.random.default_rng(0)
    B, K, C, warmup, end = 40, 10, 3, 25, 95
    labels, last = rng.integers(0, 4, (B, C)), rng.integers(0, 3, (B, C))
    modes = rng.integers(0, 3, (B, K, C)) * (rng.random((B, K, C)) < 0.5)
    first = rng.integers(0, 100, B)  # some copies before the warm-up's end, some past the episode
    rows = np.flatnonzero(rng.random(B) < 0.7)
    held = np.concatenate([last[:, None, :], modes[:, : K - 1]], axis=1)
    sample = first[:, None] + np.arange(K)[None, :]
    scored = (sample >= warmup) & (sample < end)
    want = label_reward(labels[rows], held[rows], scored[rows], weights, K)
    got = held_reward(labels, last, modes, rows, first, warmup, end, weights)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.abs(want).sum() > 0  # not vacuous


def test_held_reward_by_hand():
    """K = 4, one component, label 1, false alarms weigh 0.5: right on the last sample seen (9)
    and on sample 11, a false alarm on 10 and 12; with the warm-up ending at 10, 9 scores 0."""
    labels, last, modes = np.array([[1]]), np.array([[1]]), np.array([[[0], [1], [0], [9]]])
    weights = {"false_alarm": 0.5, "missed": 0.0}
    for warmup, want in ((9, (1.0 - 0.5 + 1.0 - 0.5) / 4), (10, (-0.5 + 1.0 - 0.5) / 4)):
        got = held_reward(labels, last, modes, np.array([0]), np.array([9]), warmup, 100, weights)
        assert got[0, 0] == pytest.approx(want)
