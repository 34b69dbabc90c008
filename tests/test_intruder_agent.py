"""The intruder-game agent: vision, classifiers, the three models, confidence, speed, table 6.1."""

import json

import gymnasium as gym
import numpy as np
import pytest

import fdd_envs  # noqa: F401
from agents import Budget, EnvMaker, make_diagnoser
from agents.intruder import IntruderDiagnoser
from agents.intruder.vision import see
from benchmarks.cli import main
from benchmarks.reproduce.table_6_1 import SEED_GAMES, play, seed_walls, tally
from benchmarks.runner import run_episode
from fdd_envs import FaultSpec

ENV = "fdd_envs/IntruderWall-v0"
LIGHTS = ("normal", "dim", "bright", "artificial")


@pytest.fixture(scope="module")
def agent():
    return make_diagnoser("intruder").fit(ENV, Budget(episodes=80))


def make(**kwargs):
    return gym.make(ENV, disable_env_checker=True, **kwargs)


@pytest.mark.parametrize("light", LIGHTS)
def test_segmentation_finds_every_object_in_every_light(light):
    env = make(light=light, patterns=("square", "circle", "triangle"))
    for seed in range(25):
        obs, info = env.reset(seed=seed)
        blobs = see(obs, 3)
        assert list(blobs.present) == [name != "empty" for name in info["wall"]], (seed, info["wall"])


def test_shape_measures_separate_the_patterns():
    """The claim in agents/intruder/diagnoser.py: square and circle lie > 8 sigma apart in roundness,
    triangle and square > 5 sigma in each measure."""
    env = make(light="random", patterns=("square", "circle", "triangle"), p_occupied=1.0)
    measures = {"square": [], "circle": [], "triangle": []}
    for seed in range(60):
        obs, info = env.reset(seed=seed)
        blobs = see(obs, 3)
        for p, name in enumerate(info["wall"]):
            measures[name.split()[1]].append(blobs.features[p, 2:])
    m = {k: (np.mean(v, axis=0), np.std(v, axis=0)) for k, v in measures.items()}

    def sigmas(a, b):
        return (m[b][0] - m[a][0]) / np.maximum(m[a][1], m[b][1])

    assert sigmas("square", "circle")[0] > 8
    assert np.all(sigmas("triangle", "square") > 5)
    np.testing.assert_allclose(m["square"][0][0], 2 / np.pi, atol=0.07)  # pixelation lifts it a little


@pytest.mark.parametrize("light", LIGHTS)
def test_random_games_meet_the_targets(agent, light):
    env = make(light=light)
    results = [(lab, m, info["change"]) for lab, m, info, _ in (play(env, agent, g) for g in range(60))]
    t = tally(results)
    assert t["found_pct"] >= (99 if light == "normal" else 95)
    assert t["diagnosed_pct"] >= (99 if light == "normal" else 95)
    assert t["false_positives"] <= 1


def test_the_seeds_twelve_games(agent):
    env = make()
    for game in range(12):
        before, after = seed_walls(game, np.random.default_rng([game, 0]))
        labels, modes, info, _ = play(env, agent, 0, {"wall": before, "after": after})
        assert list(labels) == list(modes), (game + 1, info["wall"], info["wall_after"], agent.explain())
        assert (modes > 0).sum() == len(SEED_GAMES[game][0])


def test_fixed_thresholds_fail_in_artificial_light():
    """The dissertation's fixed colour ranges: fine in normal light, lost under a yellow cast."""
    fixed = make_diagnoser("intruder", segmentation="fixed").fit(ENV, Budget(episodes=40))
    for light, low, high in (("normal", 95, 100), ("artificial", 0, 50)):
        env = make(light=light)
        t = tally([(lab, m, info["change"]) for lab, m, info, _ in (play(env, fixed, g) for g in range(30))])
        assert low <= t["found_pct"] <= high, (light, t)


def test_confidence_uses_the_redundant_models(agent):
    env = make()
    # Unambiguous: each colour has one pattern, so M2 and M3 agree on the changed pattern.
    play(env, agent, 0, {"wall": ["red square", "green circle", None], "after": ["red circle", "green circle", None]})
    clear = agent.confidence()
    # Ambiguous: red is both square and round on the learn wall, so M2 cannot vouch for M3.
    labels, *_ = play(
        env, agent, 0, {"wall": ["red square", "red circle", None], "after": ["red circle", "red circle", None]}
    )
    vague = agent.confidence()
    assert labels[0] == 2 and clear[0].argmax() == 2 and vague[0].argmax() == 2
    assert clear[0][2] > 0.9 > 0.8 > vague[0][2] > 0.5
    assert all(len(c) == 6 and c.sum() == pytest.approx(1.0) for c in vague)
    assert "pos1: sees red circle, pattern_mismatch" in agent.explain()


def test_symbolic_observations():
    agent = IntruderDiagnoser().fit(EnvMaker(ENV, obs_mode="symbolic"), Budget(episodes=60))
    env = make(obs_mode="symbolic", light="random")
    t = tally([(lab, m, info["change"]) for lab, m, info, _ in (play(env, agent, g) for g in range(60))])
    assert t["found_pct"] >= 95 and t["false_positives"] <= 2


def test_save_load_round_trip(agent, tmp_path):
    agent.save(tmp_path / "a")
    loaded = IntruderDiagnoser.load(tmp_path / "a")
    env = make(light="dim")
    for g in range(5):
        a, *_ = play(env, agent, g)
        b, *_ = play(env, loaded, g)
        np.testing.assert_array_equal(a, b)


def test_a_save_under_the_old_module_path_loads(agent, tmp_path):
    folder = agent.save(tmp_path / "a")
    config = json.loads((folder / "config.json").read_text())
    assert config["class"] == "agents.intruder.diagnoser:IntruderDiagnoser"
    (folder / "config.json").write_text(json.dumps({**config, "class": "agents.intruder:IntruderDiagnoser"}))
    loaded = IntruderDiagnoser.load(folder)
    a, *_ = play(make(), agent, 0)
    b, *_ = play(make(), loaded, 0)
    np.testing.assert_array_equal(a, b)


def test_runner_scores_image_episodes(agent):
    env = make()
    record = run_episode(env, agent, [FaultSpec("pos3", "object_removed")], seed=1)
    assert record.truth.tolist() == [[0, 0, 0], [0, 0, 4]] and record.labels[1].tolist() == [0, 0, 4]
    assert np.isnan(record.signals).all()  # an image is not a window of samples
    assert record.scores[2].detection_delay == 0 and record.scores[2].accuracy == 100.0


def test_bad_parameters():
    with pytest.raises(ValueError, match="segmentation must be"):
        IntruderDiagnoser(segmentation="magic")
    with pytest.raises(ValueError, match="presence must be in"):
        IntruderDiagnoser(presence=1.0)
    with pytest.raises(RuntimeError, match="must be fit"):
        IntruderDiagnoser().predict(np.zeros((96, 128, 3), np.uint8))


def test_reproduce_table_6_1_cli(tmp_path, capsys):
    out = tmp_path / "t61.json"
    code = main(["reproduce", "table-6.1", "--seeds", "1", "--games", "4", "--light", "dim", "--train-games", "40",
                 "--json", str(out), "--out", str(tmp_path)])  # fmt: skip
    assert code == 0 and (tmp_path / "intruder-views.png").stat().st_size > 10_000
    data = json.loads(out.read_text())
    assert len(data["seed_games"]) == 12 and set(data["random_games"]) == {"dim"}
    assert data["random_games"]["dim"]["games"] == 4 and data["seed"]["false_positives"] == 4
    assert "4 false positives in 12 games" in capsys.readouterr().out
    assert main(["reproduce", "table-6.1", "--games", "-1"]) == 2


def test_seed_networks_fit_and_play():
    from agents.intruder.nets import train_mlp

    x, y = np.eye(3), np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]])
    net = train_mlp(x, y, hidden=5, epochs=3000, lr=0.5, rng=np.random.default_rng(0))
    assert np.all(net(x).argmax(axis=1) == [0, 2, 1]) and net(x).max(axis=1).min() > 0.9
    mlp = make_diagnoser("intruder", models="mlp", epochs=300).fit(ENV, Budget(episodes=40))
    env = make()
    for game in (0, 3, 8, 10):
        before, after = seed_walls(game, np.random.default_rng([game, 1]))
        labels, modes, *_ = play(env, mlp, 1, {"wall": before, "after": after})
        assert list(labels) == list(modes)
    with pytest.raises(ValueError, match="models must be"):
        IntruderDiagnoser(models="svm")
    with pytest.raises(ValueError, match="epochs must be an integer >= 1, got 0"):
        IntruderDiagnoser(epochs=0)
