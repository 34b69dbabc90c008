"""The env contract: spaces, checkers, determinism, vector agreement, reward, validation."""

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator

import fdd_envs
import fdd_envs.series_plant
from fdd_envs import FaultSpec
from fdd_envs.core.env import FaultEnv

from conftest import SERIES, check_env_contract, play

# Sampled plants (FaultEnv) also take a decision interval and a longer window; the intruder game does not.
SAMPLED = [i for i in fdd_envs.ENV_IDS if issubclass(load_env_creator(gym.spec(i).entry_point), FaultEnv)]


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [(i, {}) for i in fdd_envs.ENV_IDS] + [(i, {"decision_interval": 10, "window": 20}) for i in SAMPLED],
)
def test_checkers_pass(env_id, kwargs):
    check_env_contract(gym.make(env_id, **kwargs).unwrapped)


def test_schema_and_spaces(series_env):
    env = series_env.unwrapped
    assert [c.name for c in env.components] == ["tf1", "tf2"]
    assert env.components[0].modes == ("healthy", "bias", "gain")
    assert env.components[1].inputs == ("y1",) and env.components[1].outputs == ("y2",)
    assert [(s.name, s.group) for s in env.signals] == [("u", "input"), ("y1", "sensor"), ("y2", "sensor")]
    assert env.observation_space.shape == (1, 3) and env.observation_space.dtype == np.float32
    assert list(env.action_space.nvec) == [4, 4]
    assert env.schema.system_states == (
        ("", "healthy"),
        ("tf1", "bias"),
        ("tf1", "gain"),
        ("tf2", "bias"),
        ("tf2", "gain"),
    )
    assert list(env.schema.state_labels(4)) == [0, 2]
    assert env.schema.labels_state(np.array([0, 2])) == 4


def test_same_seed_same_episode_and_truth_never_in_obs():
    a = play(gym.make(SERIES), seed=11)
    b = play(gym.make(SERIES), seed=11)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[3][0]["scenario"] == b[3][0]["scenario"]
    c = play(gym.make(SERIES), seed=12)
    assert not np.array_equal(a[0], c[0])


def test_scenario_does_not_change_excitation_or_noise():
    env = gym.make(SERIES)
    healthy = play(env, seed=4, faults=[])[0]
    faulty = play(env, seed=4, faults=[FaultSpec("tf2", "bias", onset=500)])[0]
    drawn = play(env, seed=4)[0]
    np.testing.assert_array_equal(healthy[:, :2], faulty[:, :2])  # same u, same noise on y1
    np.testing.assert_array_equal(healthy[:, 0], drawn[:, 0])
    np.testing.assert_array_equal(healthy[:500], faulty[:500])


def test_random_scenarios_come_from_np_random():
    env = gym.make(SERIES, random_faults={"p_healthy": 0.0})
    scenarios = set()
    for seed in range(20):
        _, info = env.reset(seed=seed)
        (spec,) = info["scenario"]
        assert 50 <= spec.onset <= 600 and spec.duration == 400
        scenarios.add((spec.component, spec.mode))
    assert len(scenarios) == 4


@pytest.mark.parametrize("K, window", [(1, None), (5, None), (5, 12)])
def test_vector_env_agrees_with_single_envs_step_for_step(K, window):
    n, seed = 3, 21
    kwargs = {"decision_interval": K, "window": window, "episode_length": 200, "fault_onset": 60, "fault_duration": 80}
    vec = gym.make_vec(SERIES, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(SERIES, **kwargs) for _ in range(n)]
    rng = np.random.default_rng(0)
    obs_v, info_v = vec.reset(seed=seed)
    obs_s = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    done = np.zeros(n, bool)
    steps = 2 * 200 // K + 3  # two episodes and the autoreset
    for _ in range(steps):
        actions = rng.integers(0, 4, size=(n, 2))
        obs_v, r_v, te_v, tr_v, info_v = vec.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                obs, _ = env.reset()  # the NEXT_STEP autoreset: reset obs, reward 0
                r, te, tr = 0.0, False, False
            else:
                obs, r, te, tr, info = env.step(actions[i])
                np.testing.assert_array_equal(info_v["modes"][i], info["modes"])
                assert info_v["active_faults"][i] == info["active_faults"]
                np.testing.assert_array_equal(info_v["labelled"][i], info["labelled"])
            np.testing.assert_array_equal(obs_v[i], obs)
            assert r_v[i] == pytest.approx(r) and te_v[i] == te and tr_v[i] == tr
        done = te_v | tr_v


@pytest.mark.parametrize("env_id", [SERIES, "fdd_envs/AMB-v0"])
@pytest.mark.parametrize("window", [None, 15])
def test_observations_are_the_users_to_keep_and_change(env_id, window):
    """An observation stays as it was after later steps, and scribbling on it changes no later
    one (the window of K goes out without a copy; across an episode's end and autoreset too)."""
    kw = {
        "decision_interval": 5,
        "window": window,
        "episode_length": 40,
        "warmup": 5,
        "fault_onset": 10,
        "fault_duration": 20,
    }
    make = lambda: gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kw)  # noqa: E731
    clean, scribbled = make(), make()
    kept = [clean.reset(seed=3)[0]]
    obs, _ = scribbled.reset(seed=3)
    actions = np.zeros((2, len(clean.single_action_space.nvec)), np.int64)
    for _ in range(12):  # past the end of the first episode (8 steps) and its autoreset
        first = kept[-1].copy()
        kept.append(clean.step(actions)[0])
        np.testing.assert_array_equal(kept[-2], first)  # the step left the last observation alone
        obs[:] = -1.0
        obs = scribbled.step(actions)[0]
        np.testing.assert_array_equal(obs, kept[-1])


def test_vector_env_faults_per_copy():
    vec = gym.make_vec(SERIES, num_envs=2, vectorization_mode="vector_entry_point")
    _, info = vec.reset(seed=0, options={"faults": [[], [FaultSpec("tf1", "gain")]]})
    assert info["scenario"][0] == () and info["scenario"][1][0].mode == "gain"
    with pytest.raises(ValueError, match="need 2 scenarios, got 3"):
        vec.reset(options={"faults": [[], [], []]})
    with pytest.raises(ValueError, match="one per copy"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        vec.step(np.zeros(2, int))


def test_labels_are_held_and_reward_is_per_sample_agreement():
    """K=4: the decision after samples 0..3 labels 3..6; the reward counts exactly those."""
    env = gym.make(SERIES, decision_interval=4, warmup=0, faults=[FaultSpec("tf1", "bias", onset=5, duration=6)])
    _, info = env.reset(seed=0)
    assert info["t"] == 0 and info["modes"].shape == (4, 2)
    _, r, _, _, info = env.step([1, 0])  # labels samples 3..6; tf1 truth: 0 0 1 1 -> 2 of 4 right
    assert list(info["labelled"]) == [3, 7] and info["t"] == 4
    np.testing.assert_allclose(info["reward_components"], [0.5, 1.0])
    assert r == pytest.approx(0.75)
    penalised = gym.make(SERIES, decision_interval=4, warmup=0, reward={"false_alarm": 1.0, "missed": 2.0},
                         faults=[FaultSpec("tf1", "bias", onset=5, duration=6)])  # fmt: skip
    penalised.reset(seed=0)
    _, _, _, _, info = penalised.step([1, 2])  # tf1: 2 right, 2 false alarms; tf2: 4 false alarms
    np.testing.assert_allclose(info["reward_components"], [(2 - 2) / 4, -1.0])
    _, _, _, _, info = penalised.step([0, 0])  # samples 7..10: tf1 faulty all, missed 4 times
    np.testing.assert_allclose(info["reward_components"], [-2.0, 1.0])


def test_episode_end_and_warmup_scoring():
    env = gym.make(SERIES, episode_length=20, decision_interval=5, warmup=6, faults=[])
    _, info = env.reset(seed=0)
    rewards, labelled = [], []
    while True:
        _, r, te, tr, info = env.step([0, 0])
        rewards.append(r)
        labelled.append(tuple(info["labelled"]))
        if te or tr:
            break
    assert labelled == [(4, 9), (9, 14), (14, 19), (19, 20)]  # the last step labels sample 19 alone
    np.testing.assert_allclose(rewards, [3 / 5, 1.0, 1.0, 1 / 5])
    assert tr and not te
    with pytest.raises(RuntimeError, match="call reset"):
        env.step([0, 0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"snr_db": -3}, r"snr_db must be in \[0, 200\]"),
        ({"snr_db": {"amp": 3}}, "unknown noise groups"),
        ({"decision_interval": 0}, r"decision_interval must be in \[1, 1000\]"),
        ({"decision_interval": 7}, "multiple of decision_interval 7"),
        ({"window": 0}, r"window must be in \[1, 1000\]"),
        ({"warmup": -1}, "warmup"),
        ({"episode_length": 1.5}, "episode_length must be an integer"),
        ({"faults": [FaultSpec("tf3", "bias")]}, "unknown component 'tf3'"),
        ({"faults": [FaultSpec("tf1", "bias", onset=5000)]}, "onset 5000 is past the episode"),
        ({"random_faults": {"p_healthy": 2}}, r"random_faults.p_healthy must be in \[0, 1\]"),
        ({"random_faults": {"profiles": ["sudden"]}}, "random_faults.profiles must be one of"),
        ({"reward": {"missed": -1}}, r"reward.missed must be in \[0, inf\]"),
        ({"params": {"dt": -0.1}}, r"params.dt must be in \[1e-06, 1000\], got -0.1"),
        ({"params": {"k1": 1e308}}, r"params.k1 must be in \[-1e\+06, 1e\+06\], got 1e\+308"),
        ({"params": {"a1": float("inf")}}, "params.a1 must be a finite number, got inf"),
        ({"params": {"dt": float("nan")}}, "params.dt must be a finite number, got nan"),
        ({"params": {"den2": (1, -2, 3)}}, r"params.den2 \(1.0, -2.0, 3.0\) must give a stable G2"),
        ({"params": {"den2": (0, 1, 2)}}, "must give a proper G2"),
        ({"params": {"num2": (0, 0)}}, "gives G2 no DC gain"),
        ({"params": {"num2": 5}}, "params.num2 must be a list of coefficients, highest power first, got 5"),
        ({"params": {"num2": ["a"]}}, r"params.num2\[0\] must be a number, got 'a'"),
        ({"params": {"k1": 0}}, "params.k1 and the excitation range must not be 0"),
        ({"snr": 40}, "unknown SeriesPlant option 'snr'"),
    ],
)
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(SERIES, **kwargs)


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode must be one of"):
        fdd_envs.series_plant.SeriesPlantEnv(render_mode="human")


def test_bad_reset_options_and_actions(series_env):
    with pytest.raises(ValueError, match=r"unknown reset options \['fault'\]; allowed: faults"):
        series_env.reset(options={"fault": []})
    with pytest.raises(ValueError, match="magnitude nan|finite"):
        series_env.reset(options={"faults": [{"component": "tf1", "mode": "bias", "magnitude": float("nan")}]})
    with pytest.raises(ValueError, match="duration"):
        series_env.reset(options={"faults": [{"component": "tf1", "mode": "bias", "duration": -1}]})
    series_env.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"label 4 is not one of the labels of component 'tf1': 0..3 \(healthy, bias, gain, unknown\)"
    ):
        series_env.step([4, 0])
    with pytest.raises(ValueError, match="shape"):
        series_env.step([0])
    with pytest.raises(ValueError, match="integer labels"):
        series_env.step([0.5, 0])
    with pytest.raises(ValueError, match="label -1"):
        series_env.step(np.array([0, -1]))


@pytest.mark.parametrize(
    ("env_id", "kwargs", "message"),
    [
        (SERIES, {"reward": 5}, "SeriesPlant option 'reward' must be a dict of false_alarm, missed; got 5"),
        (SERIES, {"params": 5}, "SeriesPlant option 'params' must be a dict of "),
        (SERIES, {"random_faults": 5}, "SeriesPlant option 'random_faults' must be a dict of "),
        (SERIES, {"params": {"num2": 5}}, "params.num2 must be a list of coefficients"),
        (SERIES, {"faults": 5}, "faults must be a list of FaultSpecs or dicts, got 5"),
        (SERIES, {"random_faults": {"profiles": 5}}, "random_faults.profiles must be a non-empty list"),
        ("fdd_envs/AMB-v0", {"excitation": 5}, "AMB option 'excitation' must be a dict of amplitude, "),
        ("fdd_envs/AMB-v0", {"faults": 1.5}, "faults must be a list of FaultSpecs or dicts, got 1.5"),
        ("fdd_envs/IntruderWall-v0", {"reward": 5}, "IntruderWall option 'reward' must be a dict of"),
        ("fdd_envs/IntruderWall-v0", {"colours": [[1]]}, "colours must be one of 'red', 'green'"),
        ("fdd_envs/IntruderWall-v0", {"faults": True}, "faults must be a list of FaultSpecs or dicts, got True"),
    ],
)
def test_wrong_types_of_arguments_are_value_errors(env_id, kwargs, message):
    """Each was an AttributeError or a TypeError."""
    with pytest.raises(ValueError, match=re.escape(message)):
        gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", [SERIES, "fdd_envs/IntruderWall-v0"])
def test_vector_env_takes_faults_from_any_iterable_for_every_copy(env_id):
    """A generator reached copy 0 only; a numpy array of FaultSpecs failed on its truth value."""
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    spec = FaultSpec("tf1", "bias") if env_id == SERIES else FaultSpec("pos2", "object_removed")
    expected = vec.reset(seed=0, options={"faults": [spec]})[1]["scenario"]
    assert all(len(s) == 1 for s in expected)
    for given in ((s for s in [spec]), np.array([spec], dtype=object)):
        _, info = vec.reset(seed=0, options={"faults": given})
        assert list(info["scenario"]) == list(expected)
    per_copy = np.empty(3, dtype=object)
    per_copy[:] = [[spec], [], None]
    _, info = vec.reset(seed=0, options={"faults": (list(s) if s is not None else None for s in per_copy)})
    assert len(info["scenario"][0]) == 1 and info["scenario"][1] == ()
    for seed in (1.0, "1", True, [1.5, 2, 3]):
        with pytest.raises(ValueError, match=r"seed must be an int, None or 3 of them \(one per copy\), got"):
            vec.reset(seed=seed)


def test_intruder_vector_env_applies_reset_options_to_the_first_game_only():
    """As the core vector env: an autoreset draws, as a reset without options would."""
    options = {"wall": ["red square", None, "green circle"], "faults": [FaultSpec("pos1", "object_removed")]}
    vec = gym.make_vec("fdd_envs/IntruderWall-v0", num_envs=2, vectorization_mode="vector_entry_point")
    single = gym.make("fdd_envs/IntruderWall-v0")
    vec.reset(seed=5, options=options)
    zeros = np.zeros((2, 3), np.int64)
    for _ in range(2):
        vec.step(zeros)
    obs, _, _, _, infos = vec.step(zeros)  # autoreset: each copy's second game
    for i in range(2):
        single.reset(seed=5 + i, options=options)
        single.step(zeros[0])
        single.step(zeros[0])
        o, info = single.reset()
        np.testing.assert_array_equal(obs[i], o)
        assert infos["wall"][i] == info["wall"] and infos["change"][i] == info["change"] != "scripted"
