import base64
import io
import json
import pickle
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.env_checker import check_env

from agents import Budget, EnvMaker, make_diagnoser
from agents.baselines import AlwaysHealthy
from agents.common.confirm import confirmed
from agents.common.onset_fits import EVIDENCE, onset_fits
from agents.presets import preset
from agents.rl.residual_models import ArxResiduals, ResidualModel
from agents.rl.sb3 import (
    VALIDATION_SEED_BASE,
    EncodedObservation,
    PPODiagnoser,
    Sb3Diagnoser,
    SystemStateActions,
    WindowEncoder,
    load_policy,
)
from agents.rl.vec_env import EncodedVecEnv
from benchmarks.cli import main
from benchmarks.runner import evaluate, run_episode
from benchmarks.table import fault_row
from fdd_envs import FaultSpec, schema_of

from conftest import SERIES

SCENARIOS = [[], *([FaultSpec(c, m)] for c, m in (("tf1", "bias"), ("tf1", "gain"), ("tf2", "bias"), ("tf2", "gain")))]


@pytest.fixture(scope="module")
def schema():
    env = gym.make(SERIES)
    yield schema_of(env)
    env.close()


@pytest.fixture(scope="module")
def arx(schema):
    return ArxResiduals(schema).fit(EnvMaker(SERIES), range(2_000_000, 2_000_010))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A PPO policy on residuals after a tiny budget, saved: the env's own scenarios (default
    sizes, the nominal plant), which so few timesteps can learn."""
    d = PPODiagnoser(
        observation="residuals", timesteps=4096, n_envs=4, residual_episodes=5, train_faults={}, train_spread=0.0
    ).fit(SERIES)
    path = d.save(tmp_path_factory.mktemp("ppo"))
    return d, path


def test_arx_residuals_are_unit_noise_and_isolate(schema, arx):
    assert isinstance(arx, ResidualModel) and arx.n_residuals == 4
    env = gym.make(SERIES, decision_interval=1000, window=1000)
    healthy, _ = env.reset(seed=7, options={"faults": []})
    r = arx.residuals(healthy)[60:]
    np.testing.assert_allclose(np.nanstd(r[:, :2], axis=0), 1.0, atol=0.15)  # held-out run, noise units
    faulty, _ = env.reset(seed=7, options={"faults": [FaultSpec("tf1", "bias", onset=400, duration=400)]})
    r = arx.residuals(faulty)
    # A bias b on y1 leaves (1 - a) b in tf1's one-step residual; tf2 sees the faulty y1 it is driven by.
    a = arx.models[0].theta[:2, 0].sum()
    expected = (1 - a) * 0.4 / arx.sigma[0][0]
    assert abs(np.mean(r[403:800, 0]) - expected) < 0.3 * expected
    assert expected > 3
    assert abs(np.mean(r[403:800, 1])) < 0.5
    # Output error over a window: tf1's model driven by u alone misses the whole bias (its
    # step response from the window start); tf2's stays at the noise.
    w = arx.residuals(faulty[500:540])
    assert np.nanmean(w[-10:, 2]) > 0.8 * 0.4 / arx.sigma[0][0] * (1 - np.exp(-0.5 * 3))
    assert np.nanmean(np.abs(w[:, 3])) < 5
    env.close()


def test_encoder_scales_by_full_scale(schema, arx):
    window = np.tile(np.array([1.0, 4.0, -5.333]), (40, 1))
    raw = WindowEncoder(schema, 40)
    x = raw(window)
    assert x.dtype == np.float32 and x.shape == raw.space.shape == (120,)
    np.testing.assert_allclose(x.reshape(40, 3), np.tile([1.0, 1.0, -1.0], (40, 1)), atol=1e-3)
    res = WindowEncoder(schema, 40, arx)
    x = res(window).reshape(40, 7)
    assert res.space.shape == (280,)
    assert np.all(np.isfinite(x)) and np.all(x[:2, :4] == 0)  # no residual before the lags fill
    np.testing.assert_allclose(x[:, 4:], raw(window).reshape(40, 3))
    r = np.nan_to_num(arx.residuals(window))
    np.testing.assert_allclose(x[:, :4], np.arcsinh(r) / 3, rtol=1e-5)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_onset_fits_find_a_bias_and_a_gain_fault_where_they_start(sign):
    """Hand-made residuals, no noise: a change at sample 120 of 200, fitted from every onset."""
    T, onset = 200, 120
    p = np.where(np.arange(T) // 20 % 2, 1.0, -1.0) + 0.5  # an input that changes sign, mean 0.5
    bias = np.where(np.arange(T) >= onset, 3.0 * sign, 0.0)
    gain = np.where(np.arange(T) >= onset, 2.0 * sign * p, 0.0)
    fits = dict(zip(EVIDENCE, onset_fits(np.stack([bias, gain]), np.stack([p, p])).T, strict=True))
    n = T - onset
    # The bias: best fitted from its onset, alpha = 3, ratio 3 sqrt(n); the gain fault's fit is less.
    assert fits["bias_fit"][0] == pytest.approx(3.0 * np.sqrt(n))
    assert fits["bias_size"][0] == pytest.approx(3.0 * sign)
    assert fits["bias_age"][0] == pytest.approx(n / T)
    b, g = fits["bias_fit"][0], fits["gain_fit"][0]
    assert g < b and fits["contrast"][0] == pytest.approx((b - g) / (b + g + 1))
    # The gain fault: beta = 2 from its onset, ratio 2 sqrt(sum p^2), and the bias fits worse.
    assert fits["gain_fit"][1] == pytest.approx(2.0 * np.sqrt(np.sum(p[onset:] ** 2)))
    assert fits["gain_size"][1] == pytest.approx(2.0 * sign)
    assert fits["gain_age"][1] == pytest.approx(n / T)
    b, g = fits["bias_fit"][1], fits["gain_fit"][1]
    assert b < g and fits["contrast"][1] == pytest.approx((b - g) / (b + g + 1))


def test_onset_fits_skip_missing_samples_and_a_silent_regressor():
    e = np.ones((1, 50))
    e[0, 10:15] = np.nan  # a gap: those samples count for neither fit
    fits = dict(zip(EVIDENCE, onset_fits(e, np.zeros((1, 50))).T, strict=True))
    assert fits["bias_fit"][0] == pytest.approx(np.sqrt(45)) and fits["bias_size"][0] == pytest.approx(1.0)
    assert fits["gain_fit"][0] == 0.0 and fits["gain_size"][0] == 0.0  # p = 0: no gain fault to fit
    with pytest.raises(ValueError, match="onset_fits needs at least one sample"):
        onset_fits(np.zeros((2, 0)), np.zeros((2, 0)))
    with pytest.raises(ValueError, match=r"e and p of one shape \(n, T\), got \(2, 5\) and \(2, 4\)"):
        onset_fits(np.zeros((2, 5)), np.zeros((2, 4)))


def test_onset_fits_are_the_best_of_a_fit_from_every_onset():
    """Against the definition, onset by onset: random residuals with gaps, the first best onset."""
    rng = np.random.default_rng(5)
    e, p = rng.normal(size=(6, 80)) + np.r_[np.zeros(50), np.full(30, 2.0)], rng.normal(size=(6, 80))
    e[rng.random(e.shape) < 0.1], p[rng.random(p.shape) < 0.1] = np.nan, np.nan
    got = onset_fits(e, p)
    for i in range(6):
        ok = np.isfinite(e[i]) & np.isfinite(p[i])
        for k, v in enumerate((ok * 1.0, np.where(ok, p[i], 0.0))):
            fits = [np.nansum((e[i] * v)[tau:]) for tau in range(80)]
            power = [np.sum(v[tau:] ** 2) for tau in range(80)]
            ratio = [abs(f) / np.sqrt(q) if q > 0 else 0.0 for f, q in zip(fits, power, strict=True)]
            # From the end back the first best (onsets before a gap tie with the one after it).
            tau = max(t for t in range(80) if ratio[t] >= max(ratio) - 1e-9)
            np.testing.assert_allclose(got[i, 3 * k : 3 * k + 3], [ratio[tau], fits[tau] / power[tau], (80 - tau) / 80])


def test_the_evidence_names_a_bias_and_a_gain_fault_of_each_block(schema, arx):
    """On the plant, 200 samples into a fault of either block at its default size: the faulty
    block's contrast has the fault's sign in both residuals, and its fault's fit is far above the
    noise, where a healthy run's one-step fits stay near it."""
    env = gym.make(SERIES, decision_interval=1000, window=1000)
    layout = (2, 2, len(EVIDENCE))  # (block, one-step or output error, column)
    for seed in range(11, 14):
        for c, component in enumerate(("tf1", "tf2")):
            for mode, sign in (("bias", 1), ("gain", -1)):
                signals, _ = env.reset(seed=seed, options={"faults": [FaultSpec(component, mode, onset=500)]})
                fits = arx.evidence_batch(signals[None, 450:700])[0].reshape(layout)
                contrast = fits[c, :, EVIDENCE.index("contrast")]
                assert np.all(np.sign(contrast) == sign), (seed, component, mode, contrast)
                assert fits[c, 0, EVIDENCE.index(f"{mode}_fit")] > 10
        healthy, _ = env.reset(seed=seed, options={"faults": []})
        fits = arx.evidence_batch(healthy[None, 450:700])[0]
        assert arx.n_evidence == fits.size == 4 * len(EVIDENCE)
        one_step = fits.reshape(layout)[:, 0]
        assert np.all(one_step[:, [EVIDENCE.index("bias_fit"), EVIDENCE.index("gain_fit")]] < 5)
    env.close()


def test_the_encoder_adds_the_evidence_of_its_longer_window(schema, arx):
    env = gym.make(SERIES, decision_interval=1000, window=1000)
    signals, _ = env.reset(seed=3, options={"faults": [FaultSpec("tf1", "gain", onset=300)]})
    env.close()
    windows = np.stack([signals[t : t + 200] for t in range(200, 800, 100)])
    encoder = WindowEncoder(schema, 40, arx, evidence_window=200)
    assert encoder.span == 200 and encoder.space.shape == (arx.n_evidence + 280,)
    x = encoder.batch(windows)
    np.testing.assert_allclose(x, np.stack([encoder(w) for w in windows]), rtol=1e-6, atol=1e-7)
    # The per-sample part is the 40-sample encoder's of the last 40 samples.
    np.testing.assert_allclose(x[:, arx.n_evidence :], WindowEncoder(schema, 40, arx).batch(windows), rtol=1e-6)
    ages = x[:, : arx.n_evidence].reshape(-1, len(EVIDENCE))[:, [2, 5]]
    assert np.all((ages > 0) & (ages <= 1))
    with pytest.raises(ValueError, match="evidence_window needs a residual model with evidence_batch"):
        WindowEncoder(schema, 40, LoopOnly(arx), evidence_window=200)
    with pytest.raises(ValueError, match="windows of 50 samples, the encoder reads 200"):
        encoder.batch(windows[:, -50:])
    with pytest.raises(ValueError, match="env window 40 < encoder window 200"):
        EncodedObservation(gym.make(SERIES, decision_interval=10, window=40), encoder)


class LoopOnly:
    """A user's own residual model: the ARX one without ``residuals_batch``, counting its calls."""

    def __init__(self, model: ArxResiduals):
        self.model, self.n_residuals, self.calls = model, model.n_residuals, 0

    def residuals(self, window):
        self.calls += 1
        return self.model.residuals(window)

    def get_state(self):
        return self.model.get_state()

    def set_state(self, state):
        self.model.set_state(state)


def test_encoder_batch_equals_per_window_call_and_the_loop_fallback(schema, arx):
    env = gym.make(SERIES, decision_interval=1000, window=1000)
    signals, _ = env.reset(seed=3, options={"faults": [FaultSpec("tf1", "gain", onset=300)]})
    env.close()
    windows = np.stack([signals[t : t + 50] for t in range(200, 900, 100)])  # longer than the encoder's 40
    windows[2, 30:33, 1] = np.nan  # a gap in y1: NaN residuals, zeros in the observation
    encoder = WindowEncoder(schema, 40, arx)
    batch = encoder.batch(windows)
    np.testing.assert_allclose(batch, np.stack([encoder(w) for w in windows]), rtol=1e-6, atol=1e-7)
    # A model without residuals_batch: the encoder loops over the copies, to the same numbers.
    own = LoopOnly(arx)
    assert isinstance(own, ResidualModel) and not hasattr(own, "residuals_batch")
    looped = WindowEncoder(schema, 40, own).batch(windows)
    assert own.calls == len(windows)
    np.testing.assert_allclose(batch, looped, rtol=1e-6, atol=1e-7)
    residuals = batch.reshape(len(windows), 40, 7)[:, :, :4]
    assert np.all(residuals[2, 20:23, :3] == 0) and np.abs(residuals).max() > 0.5


def test_wrapped_envs_pass_sb3_check_env(schema, arx):
    env = gym.make(SERIES, decision_interval=10, window=40)
    check_env(EncodedObservation(env, WindowEncoder(schema, 40, arx)))
    dqn_env = SystemStateActions(
        EncodedObservation(gym.make(SERIES, decision_interval=10, window=40), WindowEncoder(schema, 40))
    )
    check_env(dqn_env)
    assert dqn_env.action_space.n == 5
    table = [tuple(dqn_env.action(s)) for s in range(5)]
    assert table == [(0, 0), (1, 0), (2, 0), (0, 1), (0, 2)]  # schema.system_states order
    with pytest.raises(ValueError, match="env window 10 < encoder window 40"):
        EncodedObservation(gym.make(SERIES, decision_interval=10), WindowEncoder(schema, 40))


@pytest.mark.parametrize("nominal", [0.0, 0.5])
def test_fault_vec_adapter_matches_dummy_vec_env_sample_for_sample(schema, nominal):
    """The batched adapter and SB3's DummyVecEnv of single envs see the same episodes (with
    ``train_nominal``, the first copies the nominal plant's, the adapter over two batched envs)."""
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, (205, 3))
    out = {}
    for kind in ("dummy", "fault"):
        d = Sb3Diagnoser(vec_env=kind, algorithm="dqn", train_nominal=nominal)
        d.schema = schema
        vec = d.make_vec_env(EnvMaker(SERIES), 3, 77)
        obs, steps = [vec.reset()], []
        for a in actions:
            o, r, done, infos = vec.step(a)
            obs.append(o)
            steps.append((r, done, infos))
        out[kind] = obs, steps
        vec.close()
    assert type(vec).__name__ == "FaultVecEnvAdapter"
    np.testing.assert_array_equal(np.array(out["dummy"][0]), np.array(out["fault"][0]))
    for (r1, d1, i1), (r2, d2, i2) in zip(out["dummy"][1], out["fault"][1], strict=True):
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        if d1.any():  # episodes of 100 decisions end together; the last window is kept
            np.testing.assert_array_equal(i1[0]["terminal_observation"], i2[0]["terminal_observation"])
            assert i2[0]["TimeLimit.truncated"]
    assert [k for k, (_, d, _) in enumerate(out["fault"][1]) if d.any()] == [99, 199]


def test_train_nominal_runs_its_share_of_the_copies_on_the_nominal_plant(schema):
    """With train_nominal=0.5 of 4 copies, copies 0-1 see the nominal plant, 2-3 units of the
    spread: a fault-free copy's window matches a nominal env's of its seed only in the first two."""
    d = Sb3Diagnoser(observation="raw", train_nominal=0.5, train_faults={"p_healthy": 1.0})
    d.schema = schema
    vec = d.make_vec_env(EnvMaker(SERIES), 4, 500)
    vec.reset()
    obs = vec.step(np.zeros((4, 2), np.int64))[0]
    vec.close()
    nominal = EnvMaker(SERIES, **d.training_overrides(), random_faults={"p_healthy": 1.0})
    same = []
    for i in range(4):
        env = nominal()
        env.reset(seed=500 + i)
        window = env.step(np.zeros(2, np.int64))[0]
        same.append(np.allclose(d.encoder(10)(window), obs[i]))
        env.close()
    assert same == [True, True, False, False]
    with pytest.raises(ValueError, match="train_nominal must be a share in"):
        Sb3Diagnoser(train_nominal=1.5)


def test_encoded_vec_env_gives_the_per_copy_wrappers_observations_with_copies_ending_apart(schema, arx):
    """Encoding every copy in one call changes nothing a policy sees, terminal windows included,
    when copies end at different steps (episodes of 300, 500 and 1000 samples)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    encoder = WindowEncoder(schema, 20, arx)
    lengths = (300, 500, 1000)
    per_copy = DummyVecEnv(
        [
            lambda n=n: EncodedObservation(gym.make(SERIES, episode_length=n, decision_interval=10, window=20), encoder)
            for n in lengths
        ]
    )
    batched = EncodedVecEnv(
        DummyVecEnv([lambda n=n: gym.make(SERIES, episode_length=n, decision_interval=10, window=20) for n in lengths]),
        encoder,
        encoder.space,
    )
    assert batched.observation_space == per_copy.observation_space
    actions = np.random.default_rng(1).integers(0, 3, (120, 3, 2))
    ended = 0
    for vec in (per_copy, batched):
        vec.seed(5)
    np.testing.assert_array_equal(per_copy.reset(), batched.reset())
    for a in actions:
        o1, r1, d1, i1 = per_copy.step(a)
        o2, r2, d2, i2 = batched.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            ended += 1
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i2[k]["terminal_observation"].shape == encoder.space.shape
    assert ended == 4 + 2 + 1  # 30, 50 and 100 steps of 10 samples in 120 steps
    per_copy.close()
    batched.close()


@pytest.mark.parametrize("algorithm", ["a2c", "dqn"])
def test_a_trained_policy_pickles_small_for_the_process_backend(algorithm):
    """The process backend sends trained diagnosers to its workers with every task; neither the
    vec env a policy was trained on (SB3's DummyVecEnv under the batch encoder, which does not
    pickle) nor its training buffers travel with it (DQN's replay buffer of 20000 transitions of
    this observation alone pickled to 20 MB)."""
    algo_kwargs = {"buffer_size": 20000, "learning_starts": 50} if algorithm == "dqn" else None
    d = make_diagnoser(
        f"sb3-{algorithm}", timesteps=200, n_envs=2, residual_episodes=2, vec_env="dummy", algo_kwargs=algo_kwargs
    )
    d.fit(EnvMaker(SERIES, decision_interval=10))
    data = pickle.dumps(d)
    assert len(data) < 2_000_000, len(data)
    copy = pickle.loads(data)
    env = gym.make(SERIES, decision_interval=10)
    spec = [FaultSpec("tf1", "bias")]
    np.testing.assert_array_equal(run_episode(env, copy, spec, seed=3).labels, run_episode(env, d, spec, seed=3).labels)


def test_sb3_training_leaves_no_log_folder(tmp_path, monkeypatch):
    """SB3's default logger makes an empty folder in the temp dir at every learn()."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    PPODiagnoser(timesteps=64, n_envs=2, residual_episodes=2, algo_kwargs={"n_steps": 32, "batch_size": 32}).fit(SERIES)
    assert tempfile.gettempdir() == str(tmp_path)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"algorithm": "sac"}, "algorithm must be one of ppo, a2c, dqn, got 'sac'"),
        ({"observation": "pixels"}, "observation must be one of raw, residuals, got 'pixels'"),
        ({"vec_env": "ray"}, "vec_env must be one of fault, dummy, subproc"),
        ({"window": 5}, "window must be >= decision_interval 10, got 5"),
        ({"timesteps": 0}, "timesteps must be a positive integer, got 0"),
        ({"n_envs": 1.5}, "n_envs must be a positive integer, got 1.5"),
        ({"gamma": 1.5}, r"gamma must be in \[0, 1\], got 1.5"),
        ({"net_arch": [64, 0]}, "net_arch must be positive layer sizes"),
        ({"algo_kwargs": 3}, "algo_kwargs must be a dict"),
        ({"evidence_window": -1}, "evidence_window must be a non-negative integer, got -1"),
        ({"hold_labels": 1}, "hold_labels must be True or False, got 1"),
        ({"confirm": 0}, "confirm must be a positive integer, got 0"),
        ({"confirm": True}, "confirm must be a positive integer, got True"),
        ({"evidence_window": 50}, "evidence_window needs observation='residuals', got observation='raw'"),
        (
            {"evidence_window": 2, "observation": "residuals"},
            r"evidence_window must be 0 or more than the ARX lags \(2\), got 2",
        ),
    ],
)
def test_bad_params(params, message):
    with pytest.raises(ValueError, match=message):
        Sb3Diagnoser(**params)


def test_bad_algo_kwargs_named():
    d = Sb3Diagnoser(algo_kwargs={"n_stepz": 4}, timesteps=10, n_envs=1)
    with pytest.raises(ValueError, match=r"algo_kwargs \{'n_stepz': 4\} do not suit ppo"):
        d.fit(SERIES)


def test_tiny_budget_already_learns_a_bias(tiny):
    d, _ = tiny
    fast = {"decision_interval": 10, "window": 40}
    d.attach(schema_of(gym.make(SERIES, **fast)))
    records = evaluate(SERIES, d, SCENARIOS[:2], [VALIDATION_SEED_BASE], fast)
    d.attach(schema_of(gym.make(SERIES)))
    row = fault_row(records[1], d.schema)
    assert row["diagnostic_accuracy"] > 25.0  # tf1 bias (47.5% here): always-healthy scores 0


def test_save_load_round_trip_and_registry(tiny, schema):
    d, path = tiny
    assert {p.name for p in path.iterdir()} == {"config.json", "state.npz", "policy.zip"}
    loaded = make_diagnoser(f"sb3:{path}")
    assert isinstance(loaded, PPODiagnoser) and loaded.loaded
    loaded.fit(SERIES)  # a loaded policy is not retrained: fit only checks the plant
    assert loaded.model.num_timesteps == d.model.num_timesteps
    env = gym.make(SERIES)
    obs, _ = env.reset(seed=3, options={"faults": [FaultSpec("tf1", "bias", onset=100)]})
    d.attach(schema)
    d.reset()
    loaded.reset()
    for _ in range(200):
        a, b = d.predict(obs), loaded.predict(obs)
        np.testing.assert_array_equal(a, b)
        obs, *_ = env.step(a)
    assert len(loaded.confidence()) == 2 and np.isclose(loaded.confidence()[0].sum(), 1.0)
    assert "ppo policy on the residuals window" in loaded.explain()
    env.close()


def test_a_policy_saved_under_the_old_module_path_loads(tiny, tmp_path):
    d, path = tiny
    config = json.loads((path / "config.json").read_text())
    assert config["class"] == "agents.rl.sb3:PPODiagnoser"
    old = tmp_path / "old"
    old.mkdir()
    for name in ("state.npz", "policy.zip"):
        (old / name).write_bytes((path / name).read_bytes())
    (old / "config.json").write_text(
        json.dumps({**config, "class": "agents.sb3:PPODiagnoser"})
    )  # the layout before the packages
    for loaded in (load_policy(old), PPODiagnoser.load(old)):
        assert isinstance(loaded, PPODiagnoser) and loaded.model.num_timesteps == d.model.num_timesteps


def test_loaded_policy_runs_at_any_decision_interval_but_only_on_its_plant(tiny, tmp_path):
    _, path = tiny
    loaded = load_policy(path).fit(EnvMaker(SERIES, decision_interval=5))
    assert loaded.schema.decision_interval == 5
    rows = [
        fault_row(r, loaded.schema) for r in evaluate(SERIES, loaded, SCENARIOS[1:2], [0], {"decision_interval": 5})
    ]
    assert rows[0]["runs"] == 1
    config = json.loads((path / "config.json").read_text())
    config["schema"]["name"] = "OtherPlant"
    del config["schema_sha256"]  # a save of another plant: not an edit of this one
    bad = tmp_path / "other"
    bad.mkdir()
    for name in ("state.npz", "policy.zip"):
        (bad / name).write_bytes((path / name).read_bytes())
    (bad / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="the SB3 policy does not match the env: plant 'OtherPlant' != 'SeriesPlant'"):
        load_policy(bad).fit(SERIES)


def test_load_policy_errors(tmp_path):
    with pytest.raises(ValueError, match="holds no saved diagnoser"):
        load_policy(tmp_path)
    AlwaysHealthy().fit(SERIES).save(tmp_path / "h")
    with pytest.raises(ValueError, match="holds a agents.baselines:AlwaysHealthy, not an SB3 policy"):
        make_diagnoser(f"sb3:{tmp_path / 'h'}")
    with pytest.raises(ValueError, match="takes no parameters"):
        make_diagnoser(f"sb3:{tmp_path / 'h'}", gamma=0.5)
    with pytest.raises(RuntimeError, match="fit the diagnoser first"):
        Sb3Diagnoser().save(tmp_path / "x")


class Payload:
    """Unpickled, it creates ``marker``: what an attacker's code in a shared ``policy.zip`` would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def _copy_with_zip(path: Path, to: Path, replace: dict[str, bytes]) -> Path:
    """A copy of saved diagnoser ``path`` whose ``policy.zip`` has the ``replace`` entries."""
    to.mkdir()
    for name in ("config.json", "state.npz"):
        (to / name).write_bytes((path / name).read_bytes())
    with zipfile.ZipFile(path / "policy.zip") as src, zipfile.ZipFile(to / "policy.zip", "w") as dst:
        for name in src.namelist():
            dst.writestr(name, replace.get(name, src.read(name)))
    return to


def test_a_crafted_policy_zip_never_runs_its_code(tiny, tmp_path):
    """Every pickled entry of SB3's data, in turn, made a payload: the policy loads from its weights."""
    d, path = tiny
    with zipfile.ZipFile(path / "policy.zip") as z:
        data = json.loads(z.read("data"))
    serialized = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
    assert {"observation_space", "action_space", "policy_class", "lr_schedule"} <= set(serialized)
    obs = np.random.default_rng(0).normal(size=(1, 3)).astype(np.float32)
    d.reset()
    expected = d.predict(obs)
    for key in serialized:
        marker = tmp_path / f"ran-{key}"
        crafted = json.loads(json.dumps(data))
        crafted[key][":serialized:"] = base64.b64encode(pickle.dumps(Payload(marker))).decode()
        folder = _copy_with_zip(path, tmp_path / key, {"data": json.dumps(crafted).encode()})
        loaded = make_diagnoser(f"sb3:{folder}").fit(SERIES)
        assert not marker.exists(), f"the {key} entry ran its payload"
        loaded.reset()
        np.testing.assert_array_equal(loaded.predict(obs), expected)


@pytest.mark.parametrize("entry", ["policy.pth", "pytorch_variables.pth", "policy.optimizer.pth"])
def test_a_crafted_weights_file_is_refused_in_one_line(tiny, tmp_path, entry):
    _, path = tiny
    marker = tmp_path / "ran"
    buffer = io.BytesIO()
    torch.save({"weight": Payload(marker)}, buffer)
    folder = _copy_with_zip(path, tmp_path / "crafted", {entry: buffer.getvalue()})
    with pytest.raises(ValueError, match=r"policy.zip.*(not plain weights|cannot be read)") as info:
        load_policy(folder)
    assert not marker.exists() and "\n" not in str(info.value)


def test_weights_that_do_not_fit_the_saved_settings_are_refused(tiny, tmp_path):
    _, path = tiny
    other = PPODiagnoser(observation="raw", timesteps=64, n_envs=1, algo_kwargs={"n_steps": 64, "batch_size": 64})
    other.fit(SERIES).save(tmp_path / "raw")  # its weights read a raw window: other input sizes
    with zipfile.ZipFile(tmp_path / "raw" / "policy.zip") as z:
        weights = z.read("policy.pth")
    folder = _copy_with_zip(path, tmp_path / "mixed", {"policy.pth": weights})
    with pytest.raises(ValueError, match=r"policy.zip: the weights do not fit .*residuals"):
        load_policy(folder)
    (folder / "policy.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"policy.zip.* cannot be read"):
        load_policy(folder)


def test_dqn_labels_through_system_states_and_a2c_trains(schema):
    dqn = make_diagnoser("sb3-dqn", timesteps=600, n_envs=2, algo_kwargs={"learning_starts": 100}).fit(SERIES)
    a2c = make_diagnoser("sb3-a2c", timesteps=600, n_envs=2).fit(SERIES)
    states = [tuple(schema.state_labels(s)) for s in range(5)]
    for d in (dqn, a2c):
        d.reset()
        labels = d.predict(np.zeros((1, 3), np.float32))
        assert labels.shape == (2,) and d.model.num_timesteps >= 600
    assert tuple(dqn.predict(np.ones((1, 3), np.float32))) in states
    assert type(dqn.model).__name__ == "DQN" and dqn.model.action_space.n == 5


@pytest.mark.parametrize(
    ("kwargs", "faults", "seed"),
    [
        ({}, [FaultSpec("tf1", "bias", magnitude=0.8)], 1),
        ({"decision_interval": 10}, [FaultSpec("tf2", "gain", onset=303)], 2),
    ],
)
def test_predict_episode_gives_the_step_by_step_labels(tiny, kwargs, faults, seed):
    """Every decision's window through the encoder and the policy at once: the labels, and the
    state an episode ends in, of a policy call per decision (K = 1 and 10: its own buffer)."""
    _, path = tiny
    d = load_policy(path).fit(EnvMaker(SERIES, **kwargs))
    env = gym.make(SERIES, **kwargs)
    batch = run_episode(env, d, faults, seed, batch=True)
    after = d.explain(), np.concatenate(d.confidence())
    step = run_episode(env, d, faults, seed, batch=False)
    assert (step.labels != 0).any()
    np.testing.assert_array_equal(batch.labels, step.labels)
    assert after[0] == d.explain()
    np.testing.assert_allclose(after[1], np.concatenate(d.confidence()), rtol=1e-6)


def test_a_policy_on_the_evidence_saves_loads_and_labels_episodes_as_step_by_step(tmp_path):
    """The evidence's longer window is the buffer of both paths, and the saved settings rebuild
    the observation (a wider policy input) on load."""
    d = PPODiagnoser(
        observation="residuals", evidence_window=60, timesteps=2048, n_envs=4, residual_episodes=5, train_spread=0.0
    ).fit(SERIES)
    assert d.policy_spaces()[0].shape == (d.residual_model.n_evidence + 40 * 7,)
    loaded = load_policy(d.save(tmp_path)).fit(EnvMaker(SERIES))
    env = gym.make(SERIES)
    faults = [FaultSpec("tf1", "bias", magnitude=0.8, onset=120)]
    batch = run_episode(env, loaded, faults, 4, batch=True)
    step = run_episode(env, d, faults, 4, batch=False)
    np.testing.assert_array_equal(batch.labels, step.labels)
    env.close()


@pytest.mark.parametrize("env_interval", [1, 4, 10])
def test_held_labels_change_only_where_the_training_interval_decides(env_interval):
    """With ``hold_labels`` the policy acts every 10 samples (its training K) whatever the env's
    K, step by step as in one batch; at the env's K = 10 that is every decision."""
    d = PPODiagnoser(
        observation="residuals", hold_labels=True, timesteps=4096, n_envs=4, residual_episodes=5,
        train_faults={}, train_spread=0.0,
    ).fit(SERIES)  # fmt: skip
    env = gym.make(SERIES, decision_interval=env_interval)
    d.attach(schema_of(env))
    faults = [FaultSpec("tf1", "bias", magnitude=0.8, onset=123)]
    batch = run_episode(env, d, faults, 4, batch=True)
    step = run_episode(env, d, faults, 4, batch=False)
    np.testing.assert_array_equal(batch.labels, step.labels)
    labels = d.predict_episode(batch.signals)  # one row per decision; decision b has seen (b + 1) K samples
    changed = np.flatnonzero((np.diff(labels, axis=0) != 0).any(axis=1)) + 1
    assert len(changed) > 0 and (labels != 0).any()
    seen = (changed + 1) * env_interval
    assert np.all(seen % 10 < env_interval), seen  # a sample of the training grid's among the decision's new ones
    env.close()


def test_confirmed_labels_are_the_policy_labels_confirmed_step_by_step_and_in_a_batch():
    """``confirm`` filters the labels the same policy gives: step and batch alike."""
    d = PPODiagnoser(
        observation="residuals", timesteps=4096, n_envs=4, residual_episodes=5, train_faults={}, train_spread=0.0
    ).fit(SERIES)
    env = gym.make(SERIES, decision_interval=2)
    d.attach(schema_of(env))
    faults = [FaultSpec("tf1", "bias", magnitude=0.8, onset=123, profile="intermittent", period=20)]
    raw = run_episode(env, d, faults, 4, batch=True)
    d.params["confirm"] = 3
    batch = run_episode(env, d, faults, 4, batch=True)
    step = run_episode(env, d, faults, 4, batch=False)
    np.testing.assert_array_equal(batch.labels, step.labels)
    np.testing.assert_array_equal(batch.labels[::2], confirmed(raw.labels[::2], 3))
    assert (raw.labels != batch.labels).any()
    env.close()


def test_predict_episode_maps_dqn_actions_to_labels(schema):
    dqn = make_diagnoser("sb3-dqn", timesteps=600, n_envs=2, algo_kwargs={"learning_starts": 100}).fit(SERIES)
    env = gym.make(SERIES)
    batch = run_episode(env, dqn, [FaultSpec("tf2", "bias")], 3, batch=True)
    step = run_episode(env, dqn, [FaultSpec("tf2", "bias")], 3, batch=False)
    np.testing.assert_array_equal(batch.labels, step.labels)
    assert dqn.predict_episode(np.zeros((0, 3))).shape == (0, 2)


def test_budget_seconds_stops_training_and_episodes_set_timesteps():
    d = PPODiagnoser(timesteps=10**6, n_envs=2).fit(SERIES, Budget(seconds=1.0))
    assert d.model.num_timesteps < 10**5
    d = PPODiagnoser(n_envs=2, algo_kwargs={"n_steps": 50, "batch_size": 100}).fit(SERIES, Budget(episodes=2))
    assert d.model.num_timesteps == 200  # 2 episodes of 100 decisions at K = 10


def test_train_cli_writes_policy_and_history(tmp_path, capsys):
    out = tmp_path / "run"
    fast = ["--env-param", "decision_interval=10"]  # runs at the policy's K: 10x fewer predictions
    code = main(["train", "--no-preset", "--timesteps", "512", "--n-envs", "2", "--eval-every", "256",
                 "--eval-seeds", "1", "--missed", "0.5", "--out", str(out), *fast])  # fmt: skip
    assert code == 0
    meta = json.loads((out / "train.json").read_text())
    assert meta["params"]["reward"] == {"false_alarm": 0.0, "missed": 0.5}
    assert [h["timesteps"] for h in meta["history"]] == [256, 512]  # PPO rollouts of 2 x 256
    assert meta["timesteps"] == 512 and len(meta["rows"]) == 5 and len(meta["load_average"]) == 2
    assert main(["run", "--agent", f"sb3:{out}", "--seeds", "1", "--faults", "tf1.bias", *fast]) == 0


def test_train_keeps_the_best_validation_and_the_later_of_ties():
    from rich.console import Console
    from rich.progress import Progress

    from benchmarks.cli.train import _monitor

    scores = iter([(90.0, 0), (95.0, 0), (95.0, 0), (99.0, 1)])  # (accuracy, false positives) per validation

    def validate(kwargs):
        accuracy, fp = next(scores)
        return [{"mode": "healthy", "false_positives": fp, "diagnostic_accuracy": 0.0},
                {"mode": "tf1.bias", "false_positives": 0, "diagnostic_accuracy": accuracy}]  # fmt: skip

    console = Console(file=io.StringIO())
    monitor = _monitor(validate, {}, 100, console)
    monitor.model = type("Model", (), {"policy": type("Policy", (), {"state_dict": lambda self: {}})()})()
    monitor.bar = Progress(console=console)
    monitor.task, monitor.t0 = monitor.bar.add_task("training", total=400), 0.0
    for step in (100, 200, 300, 400):
        monitor.num_timesteps = step
        monitor._validate()
    assert monitor.best_step == 300  # the false positive at 400 outweighs its accuracy; 300 ties 200
    assert [h["timesteps"] for h in monitor.history] == [100, 200, 300, 400]


class _Trained(Exception):
    """Raised where training would begin, with the diagnoser's parameters."""


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        # The suite's preset for the plant (agents.presets), the flags over it, then --agent-param.
        ([], preset("sb3-ppo", "SeriesPlant") | {"reward": {"false_alarm": 2.0, "missed": 0.0}}),
        (["--timesteps", "5000", "--seed", "3", "--missed", "0.5", "--agent-param", "confirm=2"],
         preset("sb3-ppo", "SeriesPlant") | {"timesteps": 5000, "seed": 3, "confirm": 2,
                                             "reward": {"false_alarm": 2.0, "missed": 0.5}}),
        (["--agent", "sb3-dqn", "--obs", "raw", "--evidence-window", "0"],
         preset("sb3-dqn", "SeriesPlant") | {"observation": "raw", "evidence_window": 0}),
        (["--env", "fdd_envs/AMB-v0"], preset("sb3-ppo", "AMB")),
        (["--false-alarm", "1.0"], {"reward": {"false_alarm": 1.0, "missed": 0.0}}),
        (["--no-preset", "--agent-param", "confirm=2"], {"confirm": 2, "observation": "raw", "train_nominal": 0.0}),
        (["--no-preset", "--timesteps", "100"], {"observation": "raw", "timesteps": 100, "bank_evidence": None,
                                                 "reward": {"false_alarm": 0.0, "missed": 0.0}}),
    ],
)  # fmt: skip
def test_train_cli_trains_the_suites_preset_under_the_flags(argv, expected, monkeypatch):
    def train(self, make, budget):
        raise _Trained(self.params)

    monkeypatch.setattr("agents.rl.sb3.Sb3Diagnoser.train", train)
    with pytest.raises(_Trained) as raised:
        main(["train", *argv])
    params = raised.value.args[0]
    assert {key: params[key] for key in expected} == expected


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--timesteps", "0"], "--timesteps must be >= 1, got 0"),
        (["train", "--timesteps", "10", "--obs", "pixels"], "invalid choice: 'pixels'"),
        (["train", "--timesteps", "10", "--agent", "cusum"], "invalid choice: 'cusum'"),
        (["train", "--timesteps", "10", "--env", "nope"], "unknown env 'nope'"),
        (["train", "--timesteps", "10", "--window", "3"], "window must be >= decision_interval 10, got 3"),
        (["train", "--timesteps", "10", "--evidence-window", "50"], "evidence_window needs observation='residuals'"),
    ],
)
def test_train_cli_bad_arguments(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def _agreement(records) -> float:
    """Share of (sample, component) pairs past the warm-up labelled with the true mode."""
    return float(np.mean([np.mean(r.labels[50:] == r.truth[50:]) for row in records for r in row]))


@pytest.mark.slow
def test_trained_policy_beats_always_healthy_on_held_out_seeds():
    """60k timesteps on residual observations name part of every fault's samples, where
    always-healthy names none, and agree with the truth more often overall. Training is not
    bit-reproducible across machines: the bounds sit well below what training seeds 0 and 1 give."""
    ppo = PPODiagnoser(observation="residuals", timesteps=60_000).fit(SERIES)
    healthy = AlwaysHealthy().fit(SERIES)
    seeds = range(5)  # evaluation seeds: never used in training
    scores = {}
    for name, d in (("ppo", ppo), ("healthy", healthy)):
        records = evaluate(SERIES, d, SCENARIOS, seeds)
        rows = [fault_row(r, d.schema) for r in records]
        scores[name] = (np.mean([r["diagnostic_accuracy"] for r in rows[1:]]), _agreement(records))
    assert scores["healthy"][0] == 0.0
    assert scores["ppo"][0] > 25.0, scores
    assert scores["ppo"][1] > scores["healthy"][1] + 0.03, scores
