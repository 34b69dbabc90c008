"""SeriesPlant physics against independent continuous-time simulations."""

from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest
import scipy.signal as ss

from agents.baselines import AlwaysHealthy
from benchmarks.runner import run_episode
from fdd_envs import FaultSpec
from fdd_envs.core.schema import schema_from_dict, schema_to_dict
from fdd_envs.series_plant import SeriesPlant, SeriesPlantEnv, SeriesPlantParams, discretize

from conftest import SERIES, check_env_contract, play

SUB = 50  # fine-grid substeps per sample


def noise_free(**kw):
    return gym.make(SERIES, snr_db=None, **kw)


def fine(u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The sampled input held over a fine grid (exact zero-order hold)."""
    return np.repeat(u, SUB), np.arange(len(u) * SUB) * (dt / SUB)


def test_healthy_output_matches_fine_grid_lsim_of_the_series():
    p = SeriesPlantParams()
    signals, _, _, _ = play(noise_free(), seed=3, faults=[])
    u, y1, y2 = signals.T.astype(np.float64)
    uf, tf = fine(u, p.dt)
    g1 = ss.lti([p.k1], [1.0, p.a1])
    series = ss.lti(np.polymul([p.k1], p.num2), np.polymul([1.0, p.a1], p.den2))  # one block, built apart
    _, y1_ref, _ = ss.lsim(g1, uf, tf, interp=False)
    _, y2_ref, _ = ss.lsim(series, uf, tf, interp=False)
    # The env's observations are float32: compare at its resolution; the physics below at 1e-12.
    np.testing.assert_allclose(y1, y1_ref[::SUB], atol=2e-6 * 4)
    np.testing.assert_allclose(y2, y2_ref[::SUB], atol=2e-6 * 6)


def test_it_starts_at_rest_and_its_schema_says_so_saved_too():
    """The first outputs are those of a plant at rest (zero state: y1 = y2 = 0 at sample 0,
    whatever the input), which the schema states for diagnosers; a schema saved before the flag
    existed reads as not at rest."""
    signals, _, _, _ = play(noise_free(), seed=3, faults=[])
    assert signals[0, 0] != 0 and (signals[0, 1:] == 0).all()
    schema = gym.make(SERIES).unwrapped.schema
    data = schema_to_dict(schema)
    assert schema.starts_at_rest and schema_from_dict(data) == schema
    assert not schema_from_dict({k: v for k, v in data.items() if k != "starts_at_rest"}).starts_at_rest
    with pytest.raises(ValueError, match="starts_at_rest must be true or false, got 'yes'"):
        schema_from_dict({**data, "starts_at_rest": "yes"})
    # Its signals are not clipped; a file saved before that was part of the schema reads the same.
    assert not any(s.clipped for s in schema.signals)
    old = {**data, "signals": [{k: v for k, v in s.items() if k != "clipped"} for s in data["signals"]]}
    assert schema_from_dict(old) == schema
    bad = {**data, "signals": [{**data["signals"][0], "clipped": 1}, *data["signals"][1:]]}
    with pytest.raises(ValueError, match="signal 'u': clipped must be true or false, got 1"):
        schema_from_dict(bad)


def test_physics_in_float64_agrees_to_1e12():
    env = noise_free().unwrapped
    plant = env.plant
    rng = np.random.default_rng(0)
    u = plant.exogenous(rng, 400)
    zeros = np.zeros((1, 400, 2))
    _, measured, _ = plant.simulate(plant.initial_state(1), u[None], zeros.astype(int), zeros, np.zeros((1, 400, 3)))
    p = plant.params
    uf, tf = fine(u[:, 0], p.dt)
    series = ss.lti(np.polymul([p.k1], p.num2), np.polymul([1.0, p.a1], p.den2))
    _, y2_ref, _ = ss.lsim(series, uf, tf, interp=False)
    np.testing.assert_allclose(measured[0, :, 2], y2_ref[::SUB], rtol=0, atol=1e-12 * np.abs(y2_ref).max() * 100)


def test_dc_gain_and_poles():
    p = SeriesPlantParams()
    assert p.dc_gains[1] == pytest.approx(16 / 3)
    env = noise_free().unwrapped
    Ad, _, _ = env.plant._matrices(np.array([1.0]))
    poles = np.sort(np.abs(np.linalg.eigvals(Ad[0])))
    np.testing.assert_allclose(poles[[0, -1]], [np.exp(-1.0 * 0.1), np.exp(-0.5 * 0.1)], rtol=1e-12)


def faulty_and_healthy(spec):
    env = noise_free()
    healthy, _, _, _ = play(env, seed=5, faults=[])
    faulty, truth, _, _ = play(env, seed=5, faults=[spec])
    return healthy.astype(np.float64), faulty.astype(np.float64), truth


@pytest.mark.parametrize("mode, magnitude", [("bias", 0.7), ("gain", 1.6)])
def test_tf2_fault_changes_only_y2_exactly(mode, magnitude):
    spec = FaultSpec("tf2", mode, onset=300, duration=200, magnitude=magnitude)
    h, f, truth = faulty_and_healthy(spec)
    np.testing.assert_array_equal(f[:, :2], h[:, :2])  # u and y1 untouched, bit for bit
    w = slice(300, 500)
    expected = h[w, 2] + magnitude if mode == "bias" else h[w, 2] * magnitude
    np.testing.assert_allclose(f[w, 2], expected, atol=1e-5)
    np.testing.assert_array_equal(f[500:, 2], h[500:, 2])  # an output fault leaves no memory
    assert (truth[w, 1] == (1 if mode == "bias" else 2)).all() and (truth[:, 0] == 0).all()


@pytest.mark.parametrize("mode, magnitude", [("bias", 0.5), ("gain", 1.5)])
def test_tf1_fault_changes_y1_and_propagates_through_g2(mode, magnitude):
    p = SeriesPlantParams()
    spec = FaultSpec("tf1", mode, onset=300, duration=200, magnitude=magnitude)
    h, f, _ = faulty_and_healthy(spec)
    np.testing.assert_array_equal(f[:300], h[:300])
    w = slice(300, 500)
    expected = h[w, 1] + magnitude if mode == "bias" else h[w, 1] * magnitude
    np.testing.assert_allclose(f[w, 1], expected, atol=1e-5)
    # y2 is G2 of the faulty y1, a continuous signal that jumps at the fault's start and end.
    # By linearity y2 = y2_healthy + G2[w 1(t >= t0)] - G2[w 1(t >= t1)], w the fault's
    # addition to y1; each term is simulated from its jump on, so no interpolation crosses one.
    uf, tf = fine(h[:, 0], p.dt)
    _, y1c, _ = ss.lsim(ss.lti([p.k1], [1.0, p.a1]), uf, tf, interp=False)
    w = np.full_like(y1c, magnitude) if mode == "bias" else (magnitude - 1.0) * y1c
    g2 = ss.lti(p.num2, p.den2)

    def from_jump(t0: float) -> np.ndarray:
        out = np.zeros_like(tf)
        after = tf >= t0 - 1e-9
        out[after] = ss.lsim(g2, w[after], tf[after] - tf[after][0])[1]
        return out

    extra = from_jump(300 * p.dt) - from_jump(500 * p.dt)
    np.testing.assert_allclose(f[:, 2] - h[:, 2], extra[::SUB], atol=2e-5)


def test_incipient_gain_ramps_y1():
    spec = FaultSpec("tf1", "gain", onset=300, duration=200, magnitude=2.0, profile="incipient", rise=100)
    h, f, _ = faulty_and_healthy(spec)
    ramp = 1.0 + np.minimum((np.arange(200) + 1) / 100, 1.0)
    np.testing.assert_allclose(f[300:500, 1], h[300:500, 1] * ramp, atol=1e-5)


def test_noise_sigma_matches_snr():
    clean, _, _, _ = play(gym.make(SERIES, snr_db=None), seed=2, faults=[])
    noisy, _, _, _ = play(gym.make(SERIES, snr_db=40.0), seed=2, faults=[])
    err = (noisy - clean).astype(np.float64)
    full_scale = np.array([1.0, 4.0, 16 / 3])
    np.testing.assert_allclose(err.std(axis=0), full_scale * 1e-2, rtol=0.1)
    partial, _, _, _ = play(gym.make(SERIES, snr_db={"input": None, "sensor": 40.0}), seed=2, faults=[])
    np.testing.assert_array_equal(partial[:, 0], clean[:, 0])


def test_the_tf1_gain_cache_refills_without_losing_a_blocks_gains():
    """Incipient tf1 gain faults make a new gain every sample, so the cache fills (here with
    stand-ins: 4096 gains of earlier episodes); a block holding both a cached gain (the healthy
    1.0) and new ones then found the cache cleared under it (KeyError). The samples are those of
    a plant with an empty cache."""
    env = noise_free(decision_interval=10)
    Ad, Bd = discretize(SeriesPlantParams(), np.array([1.0]))
    env.unwrapped.plant._cache.update({-1.0 - i: (Ad[0], Bd[0]) for i in range(SeriesPlant.CACHE_SIZE)})
    spec = FaultSpec("tf1", "gain", onset=405, duration=30, magnitude=2.0, profile="incipient", rise=990)
    signals, _, _, _ = play(env, seed=3, faults=[spec])
    fresh, _, _, _ = play(noise_free(decision_interval=10), seed=3, faults=[spec])
    np.testing.assert_array_equal(signals, fresh)
    assert len(env.unwrapped.plant._cache) < 100  # started afresh at the fault's first block


@pytest.mark.parametrize(("K", "window"), [(1, 1), (10, 40)])
def test_the_final_observation_is_the_plant_after_the_last_sample(K, window):
    """The step that labels the last sample shows the plant's next K samples, its input and its
    faults held as at the last sample: not the last window again (y1[T] == y1[T - 1] at K = 1)."""
    p, T = SeriesPlantParams(), 200
    env = noise_free(episode_length=T, warmup=0, decision_interval=K, window=window)
    bias = FaultSpec("tf2", "bias", onset=150, magnitude=0.7)  # on to the end: held past it
    obs, _ = env.reset(seed=4, options={"faults": [bias]})
    chunks = [obs[-K:]]
    while True:
        obs, _, terminated, truncated, info = env.step(np.zeros(2, np.int64))
        if terminated or truncated:
            break
        chunks.append(obs[-K:])
    signals = np.concatenate(chunks).astype(np.float64)
    assert len(signals) == T and truncated and not terminated
    u = np.concatenate([signals[:, 0], np.repeat(signals[-1, 0], K)])  # held past the end
    uf, tf = fine(u, p.dt)
    _, y1, _ = ss.lsim(ss.lti([p.k1], [1.0, p.a1]), uf, tf, interp=False)
    series = ss.lti(np.polymul([p.k1], p.num2), np.polymul([1.0, p.a1], p.den2))
    _, y2, _ = ss.lsim(series, uf, tf, interp=False)
    y2 = y2[::SUB] + 0.7 * (np.arange(T + K) >= 150)
    expected = np.stack([u, y1[::SUB], y2], axis=1)[T + K - window :]
    np.testing.assert_allclose(obs, expected, atol=2e-5)
    assert info["t"] == T and info["modes"].shape == (K, 2) and (info["modes"][:, 1] == 1).all()


def test_a_negative_gain_plant_has_positive_full_scales_and_mirrored_outputs():
    """k1 = -2 was refused with "default -0.4 outside [4.0, -4.0]": full scales are magnitudes."""
    mirrored = noise_free(params={"k1": -2.0})
    assert [s.full_scale for s in mirrored.unwrapped.signals] == [1.0, 4.0, 16 / 3]
    plain, _, _, _ = play(noise_free(), seed=1, faults=[])
    flipped, _, _, _ = play(mirrored, seed=1, faults=[])
    np.testing.assert_array_equal(flipped[:, 0], plain[:, 0])
    np.testing.assert_allclose(flipped[:, 1:], -plain[:, 1:], atol=1e-6)


class UncheckedPlant(SeriesPlant):
    """SeriesPlant without its make-time checks: stands in for any set that slips through them."""

    @classmethod
    def from_config(cls, config):
        return cls(SeriesPlantParams(**{**asdict(SeriesPlantParams()), **config["params"]}))


class UncheckedEnv(SeriesPlantEnv):
    plant_cls = UncheckedPlant


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # numpy's, as the state overflows
def test_a_diverging_plant_stops_the_episode_with_its_parameters_named():
    env = UncheckedEnv(snr_db=None, params={"den2": (1.0, -300.0, 3.0)})  # a pole at +300 rad/s
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"SeriesPlant: the simulation diverged .* with params \{'den2': \(1.0, -300.0, 3.0\)\}"
    ):
        for _ in range(1000):
            env.step(np.zeros(2, np.int64))
    # in a run it is the env's error, not "the diagnoser gave an invalid action"
    with pytest.raises(ValueError, match="the simulation diverged"):
        run_episode(env, AlwaysHealthy().fit(lambda **kw: UncheckedEnv(**kw)), [], seed=0)


def test_rgb_array_render_and_sb3_make_vec_env():
    """SB3's make_vec_env asks for render_mode="rgb_array"; SeriesPlant refused it."""
    from stable_baselines3.common.env_util import make_vec_env

    vec = make_vec_env(SERIES, n_envs=2)
    vec.reset()
    assert vec.get_images()[0].shape == (400, 600, 3)
    vec.close()
    env = gym.make(SERIES, render_mode="rgb_array", decision_interval=5)
    env.reset(seed=0, options={"faults": [FaultSpec("tf1", "bias", onset=20)]})
    blank = env.render()
    for _ in range(10):
        env.step([1, 0])
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (400, 600, 3) and frame.std() > 10
    assert (frame != blank).any()  # the new samples, truth and labels are drawn
    check_env_contract(gym.make(SERIES, render_mode="rgb_array").unwrapped, sb3=False)  # its render checks
    assert gym.make(SERIES).unwrapped.render() is None
