"""AMB-v0's optional reference test signal (for identification-grade training runs)."""

import gymnasium as gym
import numpy as np
import pytest

from conftest import play

AMB = "fdd_envs/AMB-v0"
SHORT = {"episode_length": 9000, "decision_interval": 100}


def test_default_reference_is_the_fixed_centre_and_the_test_signal_an_aprbs():
    fixed, _, _, _ = play(gym.make(AMB, snr_db=120.0, **SHORT), seed=3)
    env = gym.make(AMB, snr_db=120.0, excitation={"amplitude": 3e-5, "hold_min": 0.005, "hold_max": 0.01}, **SHORT)
    excited, _, _, infos = play(env, seed=3)
    r0, r1 = fixed[:, 7], excited[:, 7]
    np.testing.assert_allclose(r0[5000:], 0.0, atol=1e-8)
    np.testing.assert_allclose(r1[:5000], r0[:5000], atol=1e-8)  # before its start: the same ramp
    levels = np.unique(np.round(r1[5000:], 8))
    assert 1 < len(levels) <= 4000 // 500 + 1 and np.abs(levels).max() <= 3e-5  # 5-10 ms holds within +-30 um
    assert not infos[-1]["touchdown"] >= 0  # the rotor follows it without touching down
    x_m = excited[5000:, 0]
    assert np.corrcoef(x_m[200:], r1[5000:][:-200])[0, 1] > 0.7  # and the position follows it, ~2 ms behind


@pytest.mark.parametrize(
    ("excitation", "message"),
    [
        ({"amplitude": -1e-6}, "excitation.amplitude"),
        ({"amplitude": 1.0}, "excitation.amplitude"),
        ({"hold_min": 0.0}, "excitation.hold_min"),
        ({"hold_min": 0.01, "hold_max": 0.005}, "excitation.hold_max 0.005 must be >= excitation.hold_min"),
        ({"bogus": 1.0}, "bogus"),
    ],
)
def test_bad_excitation_settings(excitation, message):
    with pytest.raises(ValueError, match=message):
        gym.make(AMB, excitation=excitation)
