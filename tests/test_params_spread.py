"""``params_spread``: every episode another unit of the plant, drawn from its seed."""

import gymnasium as gym
import numpy as np
import pytest

import fdd_envs  # noqa: F401
from fdd_envs import FaultSpec
from fdd_envs.amb.env import AMB
from fdd_envs.amb.physics import AMBParams
from fdd_envs.series_plant import SeriesPlant, SeriesPlantParams

from conftest import SERIES, play

AMB_ID = "fdd_envs/AMB-v0"


def _flat(params, names):
    return np.array([v for n in names for v in np.atleast_1d(params[n])], float)


@pytest.mark.parametrize(
    ("env_id", "plant", "nominal"), [(SERIES, SeriesPlant, SeriesPlantParams()), (AMB_ID, AMB, AMBParams())]
)
def test_each_episode_draws_its_unit_within_the_tolerance(env_id, plant, nominal):
    env = gym.make(env_id, params_spread=0.05)
    names = plant.spread_params
    nominal = vars(nominal)
    base = _flat(nominal, names)
    drawn = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        params = info["params"]
        assert {k: v for k, v in params.items() if k not in names} == {
            k: v for k, v in nominal.items() if k not in names
        }
        drawn.append(_flat(params, names) / base - 1)
    drawn = np.array(drawn)
    assert np.abs(drawn).max() <= 0.05
    assert np.abs(drawn).max(axis=0).min() > 0.03  # every parameter moves, towards both ends
    assert (drawn.min(axis=0) < 0).all() and (drawn.max(axis=0) > 0).all()


def test_no_spread_is_the_nominal_plant_as_before():
    signals, *_ = play(gym.make(SERIES), seed=4)
    same, *_ = play(gym.make(SERIES, params_spread=0.0), seed=4)
    np.testing.assert_array_equal(signals, same)
    _, info = gym.make(SERIES).reset(seed=4)
    assert "params" not in info


def test_an_episode_of_a_drawn_unit_is_that_unit_run_nominally():
    """The spread changes the plant's physics and nothing else: the same seed's excitation, and
    the noise of the nominal signals' full scales (a drawn unit's own would differ)."""
    fault = [FaultSpec("tf2", "gain", onset=300)]
    env = gym.make(SERIES, params_spread=0.1, snr_db=None)
    _, info = env.reset(seed=7)
    spread, *_ = play(env, seed=7, faults=fault)
    params = {k: list(v) if isinstance(v, tuple) else v for k, v in info["params"].items()}
    fixed, *_ = play(gym.make(SERIES, params=params, snr_db=None), seed=7, faults=fault)
    np.testing.assert_array_equal(spread, fixed)
    noisy, *_ = play(gym.make(SERIES, params_spread=0.1), seed=7, faults=fault)
    quiet_nominal, *_ = play(gym.make(SERIES, snr_db=None), seed=7, faults=fault)
    noisy_nominal, *_ = play(gym.make(SERIES), seed=7, faults=fault)
    np.testing.assert_allclose(noisy - spread, noisy_nominal - quiet_nominal, rtol=0, atol=1e-6)  # the same noise
    nominal = quiet_nominal
    assert np.abs(spread[:, 1:] - nominal[:, 1:]).max() > 1e-2
    np.testing.assert_array_equal(spread[:, 0], nominal[:, 0])  # the same excitation


def test_same_seed_same_unit_whatever_the_scenario():
    env = gym.make(SERIES, params_spread=0.05)
    _, healthy = env.reset(seed=11, options={"faults": []})
    _, faulty = env.reset(seed=11, options={"faults": [FaultSpec("tf1", "bias")]})
    _, other = env.reset(seed=12, options={"faults": []})
    assert healthy["params"] == faulty["params"] != other["params"]


@pytest.mark.parametrize("env_id", [SERIES, AMB_ID])
def test_vector_env_copies_are_the_single_envs_units(env_id):
    kwargs = {"params_spread": 0.05, "episode_length": 200 if env_id == SERIES else 6000}
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    obs_v, info_v = vec.reset(seed=5)
    labels = np.zeros((3, len(vec.unwrapped.schema.components)), np.int64)
    rows_v = [obs_v]
    for _ in range(10):
        rows_v.append(vec.step(labels)[0])
    for i in range(3):
        env = gym.make(env_id, **kwargs)
        obs, info = env.reset(seed=5 + i)
        assert info["params"] == info_v["params"][i]
        rows = [obs] + [env.step(labels[i])[0] for _ in range(10)]
        np.testing.assert_array_equal(np.stack(rows), np.stack([r[i] for r in rows_v]))


def test_the_bearing_levitates_every_unit_within_five_percent():
    env = gym.make(AMB_ID, params_spread=0.05, snr_db=None)
    for seed in range(12):
        signals, _, _, infos = play(env, seed=seed, faults=[])
        assert infos[-1]["touchdown"] == -1 and len(signals) == 15000
        assert np.abs(signals[5000:, 0]).max() < 5e-6  # settled near the reference by the warm-up's end


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (-0.1, r"params_spread must be in \[0, 0.5\]"),
        (0.6, r"params_spread must be in \[0, 0.5\]"),
        ("lots", "params_spread must be a number"),
        ({"dt": 0.1}, "params_spread names \\['dt'\\], which SeriesPlant does not vary; allowed: k1, a1, num2, den2"),
        ({"k1": 2.0}, r"params_spread\['k1'\] must be in \[0, 0.5\]"),
    ],
)
def test_bad_spreads(value, message):
    with pytest.raises(ValueError, match=message):
        gym.make(SERIES, params_spread=value)


def test_vector_autoreset_reports_each_restarted_copys_new_unit():
    kwargs = {"params_spread": 0.05, "episode_length": 100}
    vec = gym.make_vec(SERIES, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    _, first = vec.reset(seed=3)
    labels = np.zeros((2, 2), np.int64)
    done = np.zeros(2, bool)
    while not done.all():
        _, _, terminated, truncated, info = vec.step(labels)
        assert "params" not in info
        done = terminated | truncated
    _, _, _, _, info = vec.step(labels)  # the autoreset step
    assert info["_params"].all()
    for i in range(2):
        env = gym.make(SERIES, **kwargs)
        env.reset(seed=3 + i)
        _, second = env.reset()  # the next episode of the same stream
        assert info["params"][i] == second["params"] != first["params"][i]
