"""The fault model bank's evidence as a policy's observation (agents.rl.bank_evidence), and a
policy that reads it."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from agents import EnvMaker
from agents.bank.diagnoser import ModelBankDiagnoser
from agents.common.rollout import collect
from agents.rl.bank_evidence import PER_MODEL, PER_UNIT, BankEvidence
from agents.rl.sb3 import EncodedObservation, PPODiagnoser, WindowEncoder, load_policy
from agents.rl.vec_env import EncodedVecEnv
from fdd_envs import FaultSpec, schema_of

from conftest import SERIES


@pytest.fixture(scope="module")
def bank():
    return ModelBankDiagnoser().fit(SERIES)


@pytest.fixture(scope="module")
def evidence(bank):
    return BankEvidence(bank)


@pytest.fixture(scope="module")
def episodes():
    """A healthy run, then a tf2 bias and a tf1 gain fault over samples 400-799 (other seeds than training)."""
    faults = [[], [FaultSpec("tf2", "bias", onset=400)], [FaultSpec("tf1", "gain", onset=400)]]
    return collect(EnvMaker(SERIES), range(3_000_000, 3_000_003), faults)


def _feature(evidence, name, unit, model=0):
    """The column of one feature of a unit (a fault model's, or the unit's own)."""
    F = evidence.valid.shape[1]
    per_unit = len(PER_MODEL) * F + len(PER_UNIT)
    if name in PER_UNIT:
        return unit * per_unit + len(PER_MODEL) * F + PER_UNIT.index(name)
    return unit * per_unit + model * len(PER_MODEL) + PER_MODEL.index(name)


def test_streamed_in_blocks_equals_the_whole_episode(evidence, episodes):
    """Pushed 1, 7 or 10 samples at a time, the features after each block are the whole
    episode's rows at that sample; before any sample, all zero."""
    for signals in episodes.signals:
        whole = evidence.stream().episode(signals)
        assert whole.shape == (len(signals), evidence.n_evidence) and np.isfinite(whole).all()
        for k in (1, 7, 10):
            stream = evidence.stream()
            assert not stream.push(signals[:0]).any()
            rows = [stream.push(signals[i : i + k]) for i in range(0, len(signals), k)]
            ends = np.minimum(np.arange(k, len(signals) + k, k), len(signals)) - 1
            np.testing.assert_array_equal(np.array(rows), whole[ends])


def test_a_fault_moves_its_own_units_evidence_beyond_the_band(evidence, episodes):
    """Healthy: no fault model's size beyond its band (log1p(1) = 0.69) for long; a tf2 bias:
    tf2's bias model far beyond it after the onset, tf1's within it; a tf1 gain fault: tf1 active."""
    healthy, bias, gain = (evidence.stream().episode(s) for s in episodes.signals)
    beyond = np.log1p(1.0)
    tf2_bias = _feature(evidence, "size_long", unit=1, model=0)
    assert (healthy[:, tf2_bias] > beyond).mean() < 0.01
    assert (bias[500:800, tf2_bias] > beyond).mean() > 0.9
    assert bias[:400, tf2_bias].max() <= beyond < bias[500:800, tf2_bias].min()
    assert (bias[500:800, _feature(evidence, "size_long", unit=0, model=0)] <= beyond).mean() > 0.9
    # Which fault explains it best: the bias model leaves least (worse 0), the gain model more.
    bias_worse, gain_worse = (bias[500:800, _feature(evidence, "worse_long", 1, m)] for m in (0, 1))
    assert (bias_worse == 0).mean() > 0.9 and (gain_worse > 0).mean() > 0.9
    active = _feature(evidence, "active", unit=0)
    assert healthy[:, active].mean() < 0.05 and gain[450:800, active].mean() > 0.5


def test_it_refuses_a_fuzzy_bank():
    fuzzy = ModelBankDiagnoser(decision="fuzzy", horizon=5, in_taps=6, out_taps=3, hidden=10).fit(SERIES)
    with pytest.raises(ValueError, match="decision 'band'"):
        BankEvidence(fuzzy)


def test_a_vec_env_restarts_each_copys_stream_with_its_episode(evidence):
    """Copies ending apart (episodes of 300, 500 and 1000 samples) through EncodedVecEnv give
    what a per-copy wrapper with its own encoder gives, terminal windows included."""
    schema = schema_of(gym.make(SERIES))
    lengths = (300, 500, 1000)

    def env(n):
        return gym.make(SERIES, episode_length=n, decision_interval=10, window=20)

    per_copy = DummyVecEnv(
        [lambda n=n: EncodedObservation(env(n), WindowEncoder(schema, 20, bank=evidence, new=10)) for n in lengths]
    )
    encoder = WindowEncoder(schema, 20, bank=evidence, new=10)
    batched = EncodedVecEnv(DummyVecEnv([lambda n=n: env(n) for n in lengths]), encoder, encoder.space)
    for vec in (per_copy, batched):
        vec.seed(5)
    np.testing.assert_array_equal(per_copy.reset(), batched.reset())
    ended = 0
    for _ in range(120):
        a = np.zeros((3, 2), np.int64)
        o1, _, d1, i1 = per_copy.step(a)
        o2, _, _, i2 = batched.step(a)
        np.testing.assert_array_equal(o1, o2)
        for k in np.flatnonzero(d1):
            ended += 1
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
    assert ended == 4 + 2 + 1
    check_env(EncodedObservation(env(300), WindowEncoder(schema, 20, bank=evidence, new=10)))
    per_copy.close()
    batched.close()


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """PPO on residuals and the bank's evidence after a tiny budget, saved."""
    d = PPODiagnoser(
        observation="residuals", bank_evidence={}, timesteps=2048, n_envs=4, residual_episodes=5, confirm=3
    ).fit(SERIES)
    return d, d.save(tmp_path_factory.mktemp("ppo-bank"))


@pytest.mark.parametrize("K", [1, 10])
def test_a_policy_on_the_evidence_labels_an_episode_as_step_by_step(policy, episodes, K):
    """predict_episode, predict a decision at a time, and the policy read back from disk agree,
    at the training interval and at every sample."""
    d, path = policy
    env = gym.make(SERIES, decision_interval=K)
    loaded = load_policy(path)
    for diagnoser in (d, loaded):
        diagnoser.attach(schema_of(env))
    signals = episodes.signals[1]
    whole = d.predict_episode(signals)
    d.reset()
    steps = np.array([d.predict(signals[b * K : (b + 1) * K]) for b in range(len(signals) // K)])
    np.testing.assert_array_equal(whole, steps)
    np.testing.assert_array_equal(loaded.predict_episode(signals), whole)
    assert d.encoder().space.shape[0] == loaded.encoder().space.shape[0] > d.bank.n_evidence


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([1, 2], "bank_evidence must be a dict"),
        ({"decision": "fuzzy"}, "decision 'band'"),
    ],
)
def test_bad_bank_evidence_is_refused(value, match):
    with pytest.raises(ValueError, match=match):
        PPODiagnoser(bank_evidence=value)


def test_bank_evidence_of_unknown_settings_is_refused():
    with pytest.raises(ValueError, match="not the bank's settings"):
        PPODiagnoser(bank_evidence={"no_such_setting": 1})
