"""IntruderWall-v0: the camera model, the game rules, the env contract, the vector env, errors."""

import gymnasium as gym
import numpy as np
import pytest

import fdd_envs  # noqa: F401
from fdd_envs import FaultSpec
from fdd_envs.intruder.env import IntruderWallEnv, IntruderWallVectorEnv
from fdd_envs.intruder.game import truth
from fdd_envs.intruder.render import PALETTE, WALL, Scene, View, coverage, render

from conftest import check_env_contract

ENV = "fdd_envs/IntruderWall-v0"
WALL_A = ["red square", "green circle", None]


def make(**kwargs):
    return gym.make(ENV, disable_env_checker=True, **kwargs).unwrapped


def game(env, seed=0, labels=None, **options):
    """Play one game with fixed labels; return (learn obs, detect obs, infos, rewards)."""
    obs0, info0 = env.reset(seed=seed, options=options or None)
    labels = np.zeros(len(env.components), np.int64) if labels is None else np.asarray(labels)
    obs1, r1, term1, trunc1, info1 = env.step(np.zeros_like(labels))
    _, r2, term2, trunc2, info2 = env.step(labels)
    assert not (term1 or trunc1 or term2) and trunc2
    return obs0, obs1, (info0, info1, info2), (r1, r2)


@pytest.mark.parametrize("kwargs", [{}, {"obs_mode": "symbolic"}, {"positions": 4, "size": (5, 9), "light": "random"}])
def test_checkers_pass(kwargs):
    check_env_contract(gym.make(ENV, **kwargs).unwrapped)


def test_schema_and_spaces():
    env = make()
    assert env.schema.component_names == ("pos1", "pos2", "pos3")
    assert env.components[0].modes == (
        "healthy",
        "colour_mismatch",
        "pattern_mismatch",
        "object_added",
        "object_removed",
    )
    assert env.components[0].labels[-1] == "unknown" and list(env.action_space.nvec) == [6, 6, 6]
    assert env.schema.signal_names == ("R", "G", "B")
    assert env.observation_space.shape == (96, 128, 3) and env.observation_space.dtype == np.uint8
    sym = make(obs_mode="symbolic", positions=2)
    assert sym.observation_space.shape == (1, 16)
    assert sym.components[1].outputs[0] == "pos2_present" and sym.schema.signal_names[5] == "pos1_roundness"
    assert (env.schema.episode_length, env.schema.decision_interval, env.schema.warmup) == (2, 1, 1)


def test_truth_rule():
    r, g = (0, 0), (1, 0)  # red square, green square
    rc, gc = (0, 1), (1, 1)
    assert list(truth([r, None, g], [r, g, None])) == [0, 3, 4]
    assert list(truth([r, rc, r], [g, r, gc])) == [1, 2, 1]  # colour and pattern changed: colour
    assert list(truth([g, r], [r, g])) == [1, 1]  # the dissertation's game 4, a swap
    assert list(truth([r, rc], [rc, r])) == [2, 2]


def test_episode_timing_and_reward():
    env = make()
    wall, after = WALL_A, ["red circle", "green circle", "green square"]
    obs0, obs1, infos, rewards = game(env, labels=[2, 0, 3], wall=wall, after=after)
    info0, info1, info2 = infos
    assert info0["t"] == 0 and info0["modes"].tolist() == [[0, 0, 0]] and info0["active_faults"] == ()
    assert list(info1["labelled"]) == [0, 1] and rewards[0] == 0.0  # the learn view is never scored
    assert info1["t"] == 1 and info1["modes"].tolist() == [[2, 0, 3]]
    assert list(info2["labelled"]) == [1, 2] and rewards[1] == 1.0
    assert [(s.component, s.mode, s.onset) for s in info1["scenario"]] == [
        ("pos1", "pattern_mismatch", 1),
        ("pos3", "object_added", 1),
    ]
    assert info1["wall"] == ("red square", "green circle", "empty") and info1["wall_after"][2] == "green square"
    assert not np.array_equal(obs0, obs1)
    _, _, infos, rewards = game(env, labels=[0, 1, 0], wall=wall, after=after)
    assert rewards[1] == pytest.approx(0.0) and list(infos[2]["reward_components"]) == [0, 0, 0]
    penalised = make(reward={"false_alarm": 0.5, "missed": 0.25})
    _, _, infos, rewards = game(penalised, labels=[0, 1, 3], wall=wall, after=after)
    assert list(infos[2]["reward_components"]) == [-0.25, -0.5, 1.0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0, 0, 0])


def test_faults_as_changes():
    env = make()
    spec = [FaultSpec("pos2", "object_removed"), {"component": "pos3", "mode": "colour_mismatch"}]
    for seed in range(5):
        _, _, infos, _ = game(env, seed, faults=spec)
        assert infos[1]["modes"][0, 1:].tolist() == [4, 1]
    _, _, infos, _ = game(env, 0, wall=WALL_A, faults=[FaultSpec("pos1", "pattern_mismatch")])
    assert infos[1]["wall_after"] == ("red circle", "green circle", "empty")
    _, _, infos, _ = game(env, 0, faults=[])
    assert infos[1]["modes"].sum() == 0 and infos[1]["change"] == "scripted"
    fixed = make(faults=[{"component": "pos1", "mode": "object_added"}])
    assert game(fixed, 3)[2][1]["modes"].tolist() == [[3, 0, 0]]


def test_drawn_games_cover_every_change():
    env = make()
    kinds = {game(env, s)[2][1]["change"] for s in range(60)}
    assert kinds == {"none", "add", "remove", "recolour", "repattern", "swap"}
    only = make(changes=("swap",), p_no_change=0.0, p_occupied=1.0)
    for s in range(10):
        info = game(only, s)[2][1]
        assert info["change"] in ("swap", "none") and (info["modes"] > 0).sum() in (0, 2)


def test_determinism_and_streams():
    env = make(light="artificial")
    a, b = game(env, 7), game(env, 7)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2][1]["scenario"] == b[2][1]["scenario"]
    assert not np.array_equal(game(env, 8)[0], a[0])
    # One seed, two changes of one wall: same learn view, same detect view outside the change.
    x = game(env, 3, wall=WALL_A, after=["red square", "green circle", "red circle"])
    y = game(env, 3, wall=WALL_A, after=["red square", "green square", None])
    np.testing.assert_array_equal(x[0], y[0])
    np.testing.assert_array_equal(x[1][:, :40], y[1][:, :40])  # region 1 (columns 0..41) unchanged


def test_vector_env_matches_single_env():
    vec = gym.make_vec(ENV, num_envs=3, vectorization_mode="vector_entry_point", light="random")
    single = make(light="random")
    obs, infos = vec.reset(seed=10)
    for i in range(3):
        o, info = single.reset(seed=10 + i)
        np.testing.assert_array_equal(obs[i], o)
        assert infos["wall"][i] == info["wall"] and infos["light"][i] == info["light"]
    zeros = np.zeros((3, 3), np.int64)
    obs, r, _, trunc, infos = vec.step(zeros)
    assert not trunc.any() and (infos["t"] == 1).all()
    obs, r, _, trunc, infos = vec.step(zeros)
    assert trunc.all() and infos["modes"].shape == (3, 1, 3)
    obs, r, _, trunc, infos = vec.step(zeros)  # NEXT_STEP autoreset: new games, reward 0
    assert (r == 0).all() and (infos["t"] == 0).all() and not trunc.any()
    single.reset(seed=10)
    single.step([0, 0, 0])
    single.step([0, 0, 0])
    o, info = single.reset()
    np.testing.assert_array_equal(obs[0], o)  # copy 0's second game: the single env's next one
    with pytest.raises(ValueError, match="action must have shape"):
        vec.step(np.zeros(3, np.int64))
    vec.close()


def test_render_matches_the_image_model():
    H, W = 40, 60
    scene = Scene(
        present=np.array([[True, True, True, False]]),
        colour=np.array([[0, 1, 0, 0]]),
        pattern=np.array([[0, 1, 2, 0]]),
        x=np.array([[12.0, 30.0, 48.0, 0.0]], np.float32),
        y=np.array([[20.0, 20.0, 20.0, 0.0]], np.float32),
        size=np.array([[6.0, 7.0, 9.0, 5.0]], np.float32),
        angle=np.array([[0.3, 0.0, 1.0, 0.0]], np.float32),
    )
    alpha = coverage(scene, (H, W))[0].sum(axis=(1, 2))
    np.testing.assert_allclose(alpha[:3], [4 * 36, np.pi * 49, 3 * np.sqrt(3) / 4 * 81], rtol=0.01)
    assert alpha[3] == 0
    one = np.ones(1, np.float32)
    view = View(one, np.ones((1, 3), np.float32), 0 * one, np.array([True]), 0 * one, np.zeros((1, 2)), 0 * one,
                0 * one, 0 * one)  # fmt: skip
    colours = np.array([PALETTE["red"], PALETTE["green"]], np.float32)
    img = render(scene, view, colours, (H, W), np.zeros((1, H, W, 3), np.float32))[0]
    np.testing.assert_array_equal(img[2, 2], np.rint(255 * np.array(WALL)))
    np.testing.assert_array_equal(img[20, 12], np.rint(255 * np.array(PALETTE["red"])))
    np.testing.assert_array_equal(img[20, 30], np.rint(255 * np.array(PALETTE["green"])))


def test_light_conditions_look_as_documented():
    means = {}
    for light in ("normal", "dim", "bright", "artificial"):
        obs = game(make(light=light), 2, wall=WALL_A, faults=[])[0].reshape(-1, 3).astype(float)
        means[light] = obs.mean(axis=0)
    assert means["dim"].mean() < 0.5 * means["normal"].mean()
    assert np.median(game(make(light="bright"), 2, wall=WALL_A, faults=[])[0]) == 255  # wall clipped
    cast = means["artificial"] / means["normal"]
    assert cast[2] < 0.75 * cast[0]  # yellow: blue much weaker than red


def test_symbolic_blob_list():
    env = make(obs_mode="symbolic")
    obs, _ = env.reset(seed=1, options={"wall": WALL_A, "faults": []})
    f = obs.reshape(3, 8)
    assert list(f[:, 0]) == [1, 1, 0] and np.all(f[2] == 0)
    assert f[0, 5] == pytest.approx(2 / np.pi, abs=0.1) and f[1, 5] == pytest.approx(1.0, abs=0.1)
    assert f[0, 1] > 0.8 and f[0, 2] < 0.4 and f[1, 2] > 0.6  # red, then green, white-balanced
    assert 0 < f[0, 6] < 128 / 3 < f[1, 6] < 2 * 128 / 3


def test_render_and_play_keys():
    env = gym.make(ENV, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), obs)
    keys = env.unwrapped.get_keys_to_action()
    assert len(keys) == 15 and list(keys[("2", "p")]) == [0, 2, 0] and list(keys[("3", "u")]) == [0, 0, 5]
    sym = gym.make(ENV, render_mode="rgb_array", obs_mode="symbolic")
    sym.reset(seed=0)
    assert sym.render().shape == (96, 128, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"positions": 0}, "positions must be in"),
        ({"colours": ("red", "pink")}, "colours must be one of"),
        ({"colours": "red"}, "colours must be a non-empty list"),
        ({"patterns": ("square", "square")}, "must not repeat"),
        ({"light": "candle"}, "light must be one of"),
        ({"obs_mode": "depth"}, "obs_mode must be one of"),
        ({"size": (6, 30)}, "does not fit"),
        ({"image_shape": (8, 8)}, r"image_shape\[0\] must be in"),
        ({"p_occupied": 1.5}, "p_occupied must be in"),
        ({"camera_shift": 2.5}, r"camera_shift must be in \[0, 2\]"),
        ({"changes": ("melt",)}, "changes must be one of"),
        ({"colour": ("red",)}, "unknown IntruderWall option 'colour'"),
        ({"faults": [{"component": "pos9", "mode": "object_added"}]}, "unknown component 'pos9'"),
        ({"render_mode": "human"}, "render_mode must be one of"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        IntruderWallEnv(**kwargs)
    if "render_mode" not in kwargs:
        with pytest.raises(ValueError, match=message):
            IntruderWallVectorEnv(2, **kwargs)


def test_camera_shift_moves_the_whole_detect_view():
    """With ``camera_shift`` every object of the detect view moves by one offset per game, within
    the bound; the learn view, the walls and the noise stay those of the same seed without it."""
    kwargs = {"obs_mode": "symbolic", "p_occupied": 1.0}
    still, moved = make(**kwargs), make(camera_shift=2.0, **kwargs)
    shifts = []
    for seed in range(12):
        learn_still, detect_still, infos_still, _ = game(still, seed, faults=[])
        learn_moved, detect_moved, infos_moved, _ = game(moved, seed, faults=[])
        np.testing.assert_array_equal(learn_still, learn_moved)
        assert infos_still[1]["wall_after"] == infos_moved[1]["wall_after"]
        d = detect_moved.reshape(3, 8)[:, 6:8] - detect_still.reshape(3, 8)[:, 6:8]
        np.testing.assert_allclose(d, np.repeat(d[:1], 3, axis=0), atol=1e-4)  # one offset for the whole view
        np.testing.assert_array_equal(detect_moved.reshape(3, 8)[:, :6], detect_still.reshape(3, 8)[:, :6])
        shifts.append(d[0])
    shifts = np.array(shifts)
    assert np.abs(shifts).max() <= 2.0 and (shifts.min(axis=0) < -0.5).all() and (shifts.max(axis=0) > 0.5).all()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"walls": []}, "unknown reset options"),
        ({"wall": ["red square"]}, "must list 3 objects"),
        ({"wall": ["red hexagon", None, None]}, "pattern must be one of"),
        ({"wall": [("blue", "square"), None, None]}, "colour must be one of"),
        ({"after": WALL_A}, "needs 'wall'"),
        ({"wall": WALL_A, "faults": [FaultSpec("pos3", "object_removed")]}, "position is empty"),
        ({"wall": WALL_A, "faults": [FaultSpec("pos1", "object_added")]}, "position is occupied"),
        ({"faults": [FaultSpec("pos1", "colour_mismatch", onset=5)]}, "happen between the views"),
        ({"faults": [FaultSpec("pos1", "gain")]}, "has no mode 'gain'"),
        ({"faults": [FaultSpec("pos1", "object_removed"), FaultSpec("pos1", "colour_mismatch")]}, "one change per"),
        ({"faults": {"component": "pos1"}}, "must be a list"),
        ({"light": "disco"}, "light must be one of"),
        ({"light": "sun"}, "light must be one of 'normal', 'dim', 'bright', 'artificial', 'random'; got 'sun'"),
    ],
)
def test_bad_reset_options(options, message):
    with pytest.raises(ValueError, match=message):
        make().reset(seed=0, options=options)


def test_bad_actions():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="label 6 is not one of the labels of component 'pos2'"):
        env.step([0, 6, 0])
    with pytest.raises(ValueError, match="one label per component"):
        env.step([0, 0])
    with pytest.raises(ValueError, match="label 9223372036854775809 is not one of"):  # it showed -9223372036854775807
        env.step(np.array([0, 2**63 + 1, 0], np.uint64))


def test_vector_env_scenarios_per_copy_and_rollout():
    from agents.base import EnvMaker
    from agents.common.rollout import collect

    scenarios = [[], [FaultSpec("pos1", "object_removed")], None]
    episodes = collect(EnvMaker(ENV, obs_mode="symbolic"), [0, 1, 2], scenarios)
    assert episodes.signals.shape == (3, 2, 24) and episodes.modes[:2, 1].tolist() == [[0, 0, 0], [4, 0, 0]]
    single = make(obs_mode="symbolic")
    obs, _ = single.reset(seed=2)
    np.testing.assert_array_equal(episodes.signals[2, 0], obs[0])  # copy 2 drew its own game
    vec = IntruderWallVectorEnv(2)
    with pytest.raises(ValueError, match="need 2 scenarios, got 3"):
        vec.reset(seed=0, options={"faults": scenarios})
