"""The single env's episode played ahead (fdd_envs.core.ahead) against the step-by-step engine."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import fdd_envs.core.ahead as ahead
from fdd_envs import FaultSpec
from fdd_envs.amb import physics as phys
from fdd_envs.amb.env import AMB as AMBPlant
from fdd_envs.amb.env import touchdown_info
from fdd_envs.core.fault_state import fill_slots_on, fill_state
from fdd_envs.core.faults import FaultTable, resolve_scenario
from fdd_envs.core.noise import NoiseBank
from fdd_envs.core.simulation import Simulation

from conftest import SERIES

AMB = "fdd_envs/AMB-v0"
MIXED = {
    "profiles": ["abrupt", "incipient", "intermittent"],
    "n_faults": (1, 2),
    "p_healthy": 0.1,
    "both_directions": True,
    "magnitude_scale": (0.5, 2.0),
}


def engine_episodes(env, seeds, actions, options=None):
    """What the single env gave when it ran the engine step by step (its code before it played
    ahead): per step the observation, reward, flags and info."""
    u = env.unwrapped
    sim = Simulation(u.plant, u.config, u.schema, 1)
    K, C = u.schema.decision_interval, len(u.schema.components)
    out = []
    for seed in seeds:
        rng = seeding.np_random(seed)[0]
        modes, _ = sim.start([rng], [(options or {}).get("faults")])
        out.append((sim.observation()[0].copy(), None, False, False, {"t": int(sim.t[0]) - K, "modes": modes[0]}))
        while True:
            r = sim.step(next(actions)[None])
            scenario = sim.scenarios[0]
            info = {
                "t": int(sim.t[0]) - K,
                "modes": r.modes[0],
                "active_faults": tuple(s for s, on in zip(scenario, r.in_effect[0], strict=False) if on),
                "labelled": r.labelled[0],
                "reward_components": r.reward_components[0],
            }
            if isinstance(u.plant, AMBPlant):  # what AMB-v0's info reports of the plant's state
                info |= {k: v[0].item() for k, v in touchdown_info(sim.state).items()}
            reward = float(r.reward_components[0].sum()) / C
            terminated, truncated = bool(r.terminated[0]), bool(r.truncated[0])
            out.append((sim.observation()[0].copy(), reward, terminated, truncated, info))
            if terminated or truncated:
                break
    return out


def ahead_episodes(env, seeds, actions, options=None):
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=seed, options=options)
        out.append((obs.copy(), None, False, False, info))
        while True:
            obs, reward, terminated, truncated, info = env.step(next(actions))
            out.append((obs.copy(), reward, terminated, truncated, info))
            if terminated or truncated:
                break
    return out


def actions(nvec, seed=0):
    rng = np.random.default_rng(seed)
    while True:
        yield rng.integers(0, nvec) if rng.random() < 0.7 else np.zeros(len(nvec), np.int64)


def assert_same(engine, played):
    assert len(engine) == len(played)
    for n, ((o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2)) in enumerate(zip(engine, played, strict=True)):
        where = f"step {n}"
        assert o1.dtype == o2.dtype == np.float32 and o1.shape == o2.shape, where
        np.testing.assert_array_equal(o1, o2, err_msg=where)
        assert r1 == r2 and te1 == te2 and tr1 == tr2, where  # the same float, not nearly
        assert i1["t"] == i2["t"], where
        np.testing.assert_array_equal(i1["modes"], i2["modes"], err_msg=where)
        for key in ("active_faults", "labelled", "reward_components", "lifted", "touchdown"):
            if key in i1:
                np.testing.assert_array_equal(np.asarray(i1[key], object), np.asarray(i2[key], object), err_msg=where)


CASES = [
    (SERIES, {}),
    (SERIES, {"decision_interval": 5, "episode_length": 300, "random_faults": MIXED}),
    (
        SERIES,
        {
            "decision_interval": 7,
            "window": 20,
            "episode_length": 301,
            "warmup": 13,
            "random_faults": MIXED,
            "reward": {"false_alarm": 0.3, "missed": 0.2},
        },
    ),
    (SERIES, {"window": 4, "episode_length": 250, "random_faults": MIXED, "reward": {"false_alarm": 0.3, "missed": 0}}),
    (SERIES, {"params_spread": 0.05, "random_faults": MIXED, "episode_length": 400}),
    (SERIES, {"snr_db": None, "decision_interval": 2, "episode_length": 100, "warmup": 0, "random_faults": MIXED}),
    (SERIES, {"decision_interval": 1000}),
    (AMB, {"decision_interval": 10, "episode_length": 8000, "random_faults": MIXED, "reward": {"false_alarm": 0.5}}),
    (AMB, {"decision_interval": 50, "window": 120, "params_spread": 0.05, "random_faults": MIXED}),
]


@pytest.mark.parametrize("chunk", [None, (7, 2)])
@pytest.mark.parametrize("env_id, kwargs", CASES)
def test_the_single_env_gives_what_the_engine_gives_step_by_step(env_id, kwargs, chunk, monkeypatch):
    """Bit for bit, with the default chunks and with chunks of 2 decisions (every boundary:
    windows over two chunks, the past-end block alone, faults beginning at a chunk's edge)."""
    if chunk is not None:
        monkeypatch.setattr(ahead, "CHUNK_SAMPLES", chunk[0])
        monkeypatch.setattr(ahead, "CHUNK_DECISIONS", chunk[1])
    env = gym.make(env_id, **kwargs)
    seeds = [3, 4, 5] if env_id == SERIES else [3, 4]
    nvec = env.action_space.nvec
    assert_same(engine_episodes(env, seeds, actions(nvec)), ahead_episodes(env, seeds, actions(nvec)))


@pytest.mark.parametrize("terminate", [True, False])
def test_a_touchdown_ends_the_played_episode_where_the_engine_ends_it(terminate):
    faults = [{"component": "pa1", "mode": "failure", "onset": 6000}]
    env = gym.make(AMB, decision_interval=10, terminate_on_touchdown=terminate, faults=faults)
    nvec = env.action_space.nvec
    engine, played = engine_episodes(env, [0], actions(nvec)), ahead_episodes(env, [0], actions(nvec))
    assert_same(engine, played)
    assert played[-1][2] == terminate and played[-1][4]["touchdown"] >= 0
    assert env.unwrapped._sim.state[0][-1] == played[-1][4]["touchdown"]  # the engine's state, in step


def test_a_given_incipient_tf1_gain_discretises_every_gain_in_one_call():
    fault = FaultSpec("tf1", "gain", onset=60, duration=150, magnitude=1.7, profile="incipient", rise=90)
    env = gym.make(SERIES, episode_length=300)
    nvec = env.action_space.nvec
    options = {"faults": [fault]}
    engine = engine_episodes(env, [1], actions(nvec), options)
    assert_same(engine, ahead_episodes(env, [1], actions(nvec), options))


def test_noise_drawn_in_any_pieces_is_the_noise_taken_block_by_block():
    taken, drawn = NoiseBank(1, 3, 7, rows=30), NoiseBank(1, 3, 7, rows=30)
    taken.restart(np.arange(1), [5])
    drawn.restart(np.arange(1), [5])
    blocks = np.concatenate([taken.take(slice(None), 2.0)[0] for _ in range(20)])
    pieces = np.concatenate([drawn.draw(0, n, 2.0) for n in (3, 4, 45, 0, 7, 28, 53)])
    np.testing.assert_array_equal(pieces, blocks)


def test_slots_on_block_by_block_is_the_fault_states_on():
    specs = [
        FaultSpec("tf1", "gain", 13, 50, 1.5, "intermittent", period=9, duty=0.3),
        FaultSpec("tf2", "bias", 40, 7, 0.5),
        FaultSpec("tf1", "bias", 70, 20, 0.5, "incipient", rise=5),
    ]
    env = gym.make(SERIES, episode_length=120)
    schema = env.unwrapped.schema
    t = FaultTable.build([resolve_scenario(specs, schema, 0, 1)], schema)
    K, t0, blocks = 4, 8, 25
    on = np.zeros((blocks, 3), bool)
    fill_slots_on(t0, K, t.mode, t.onset, t.end, t.profile, t.period, t.on_samples, on)
    for j in range(blocks):
        modes, values, one = np.zeros((1, K, 2), np.int64), np.zeros((1, K, 2)), np.zeros((1, 3), bool)
        f = t
        fill_state(
            np.array([t0 + j * K]), f.component, f.mode, f.onset, f.end, f.profile, f.rise, f.period,
            f.on_samples, f.magnitude, f.neutral, modes, values, one,
        )  # fmt: skip
        np.testing.assert_array_equal(on[j], one[0])
    assert on.any(axis=0).all() and not on.all(axis=0).any()


def test_a_lifted_rotor_runs_its_decisions_in_few_calls_and_a_render_keeps_every_state(monkeypatch):
    """Once the rotor has lifted off, AMB-v0's single env simulates runs of decisions alike
    (healthy throughout, or with a fault on throughout) in one call each; a render draws the
    state after each decision, so an env with a render mode keeps one call per decision. Both
    give the engine's steps (above) and the same episode."""
    calls = []
    simulate = AMBPlant.simulate
    monkeypatch.setattr(AMBPlant, "simulate", lambda self, *a: calls.append(a[1].shape[1]) or simulate(self, *a))
    faults = [{"component": "pa2", "mode": "bias", "onset": 6050, "duration": 2000}]
    played = []
    for render_mode in (None, "rgb_array"):
        env = gym.make(AMB, decision_interval=100, faults=faults, render_mode=render_mode)
        calls.clear()
        nvec = env.action_space.nvec
        played.append(ahead_episodes(env, [0], actions(nvec)))
        decisions = len(played[-1]) - 1
        if render_mode is None:
            assert len(calls) < decisions / 4 and max(calls) > 10 * 100  # the runs after lift-off
        else:
            assert set(calls) == {100} and len(calls) >= decisions
        env.close()
    assert_same(*played)
    assert played[0][-1][4]["lifted"] and played[0][-1][4]["touchdown"] == -1


@pytest.mark.parametrize("at", [6543, 8000])
def test_a_rotor_that_leaves_the_finite_numbers_in_a_run_raises_where_the_engine_raises(at, monkeypatch):
    """A plant state that turns NaN after lift-off (here forced from sample ``at`` on): the
    played env raises the engine's error at the engine's step, runs or not."""
    simulate = AMBPlant.simulate

    def diverging(self, state, exo, modes, values, noise, sick=None):
        first = int(state[0, phys.SAMPLE])
        state, measured, failed = simulate(self, state, exo, modes, values, noise, sick)
        if first + exo.shape[1] > at:
            measured, state = measured.copy(), state.copy()
            measured[:, max(at - first, 0) :, 0], state[:, phys.X] = np.nan, np.nan
        return state, measured, failed

    monkeypatch.setattr(AMBPlant, "simulate", diverging)

    def steps_until_raised(step):
        n = 0
        with pytest.raises(ValueError) as raised:
            while n < 1000:
                n += 1
                step()
        return n, str(raised.value)

    env = gym.make(AMB, decision_interval=100)
    u = env.unwrapped
    sim = Simulation(u.plant, u.config, u.schema, 1)
    sim.start([seeding.np_random(0)[0]], [None])
    engine = steps_until_raised(lambda: sim.step(np.zeros((1, 5), np.int64)))
    env.reset(seed=0)
    played = steps_until_raised(lambda: env.step(np.zeros(5, np.int64)))
    assert played == engine and engine[0] == at // 100  # the step that shows the first NaN sample
