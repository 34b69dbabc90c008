"""The statistical baseline: CUSUM theory, the ARX fit, and the diagnoser end to end."""

import json

import gymnasium as gym
import numpy as np
import numpy_reference
import pytest

from agents.baselines import AlwaysHealthy
from agents.common.arx import ArxModel
from agents.cusum import CusumDiagnoser
from agents.cusum.stats import cusum_path, cusum_threshold, siegmund_arl
from benchmarks.runner import evaluate, run_episode
from fdd_envs import FaultSpec

from conftest import SERIES


def test_siegmund_against_monte_carlo():
    rng = np.random.default_rng(0)
    k, h, mu = 0.5, 3.0, 1.0
    z = rng.standard_normal((4000, 200)) + mu
    g = np.zeros(4000)
    stop = np.full(4000, -1)
    for t in range(200):
        g = np.maximum(0, g + z[:, t] - k)
        stop[(stop < 0) & (g > h)] = t + 1
    assert (stop > 0).all()
    assert stop.mean() == pytest.approx(siegmund_arl(mu, k, h), rel=0.03)
    assert siegmund_arl(0.5, 0.5, 2.0) == pytest.approx(3.166**2)


def test_threshold_solves_the_arl():
    h = cusum_threshold(0.5, 1e4)
    assert siegmund_arl(0.0, 0.5, h) == pytest.approx(1e4, rel=1e-6)
    with pytest.raises(ValueError, match="arl0 must be > 1"):
        cusum_threshold(0.5, 0.5)


def test_cusum_path_by_hand():
    up, down = cusum_path(np.array([[1.0], [2.0], [np.nan], [-3.0]]), k=0.5)
    np.testing.assert_allclose(up[:, 0], [0.5, 2.0, 2.0, 0.0])
    np.testing.assert_allclose(down[:, 0], [0.0, 0.0, 0.0, 2.5])
    capped, _ = cusum_path(np.array([[5.0], [5.0]]), k=0.0, cap=6.0)
    np.testing.assert_allclose(capped[:, 0], [5.0, 6.0])


def test_arx_recovers_the_exact_discretisation_of_g1():
    env = gym.make(SERIES, snr_db=None)
    plant = env.unwrapped.plant
    rng = np.random.default_rng(1)
    u = plant.exogenous(rng, 500)
    z = np.zeros((1, 500, 2))
    _, y, _ = plant.simulate(plant.initial_state(1), u[None], z.astype(int), z, np.zeros((1, 500, 3)))
    model = ArxModel(na=1, nb=1).fit([u], [y[0, :, 1:2]])
    a = np.exp(-0.5 * 0.1)
    np.testing.assert_allclose(model.theta[:, 0], [a, 0.0, 4 * (1 - a), 0.0], atol=1e-9)
    assert np.nanmax(np.abs(model.residual(u, y[0, :, 1:2]))) < 1e-9
    sim = model.simulate(u, y[0, :, 1:2], start=1)
    np.testing.assert_allclose(sim, y[0, :, 1:2], atol=1e-9)


@pytest.fixture(scope="module")
def fitted():
    return CusumDiagnoser().fit(SERIES)


def test_detects_every_fault_and_no_false_alarm(fitted):
    schema = fitted.schema
    scenarios = [[]] + [[FaultSpec(c, m)] for c, m in schema.system_states[1:]]
    records = evaluate(SERIES, fitted, scenarios, seeds=[0, 1])
    for (spec, *_), runs in zip(scenarios[1:], records[1:], strict=True):
        c = schema.component_names.index(spec.component)
        for r in runs:
            assert r.scores[c].detection_delay is not None and r.scores[c].detection_delay <= 5
            assert r.scores[c].accuracy > 60
            assert not any(s.false_positive for s in r.scores)
    assert not any(s.false_positive for r in records[0] for s in r.scores)


def test_explain_and_confidence(fitted):
    env = gym.make(SERIES, faults=[FaultSpec("tf2", "bias", onset=100)])
    obs, _ = env.reset(seed=3)
    fitted.reset()
    for _ in range(150):
        labels = fitted.predict(obs)
        obs, *_ = env.step(labels)
    assert list(labels) == [0, 1]
    assert "tf2: bias" in fitted.explain() and "tf1: healthy" in fitted.explain()
    conf = fitted.confidence()
    assert [len(c) for c in conf] == [4, 4] and all(abs(c.sum() - 1) < 1e-9 for c in conf)
    assert np.argmax(conf[1]) == 1 and np.argmax(conf[0]) == 0


def test_save_and_load_give_the_same_labels(fitted, tmp_path):
    fitted.save(tmp_path / "cusum")
    loaded = CusumDiagnoser.load(tmp_path / "cusum")
    env = gym.make(SERIES, faults=[FaultSpec("tf1", "gain")])
    out = []
    for d in (fitted, loaded):
        obs, _ = env.reset(seed=9)
        d.reset()
        labels = []
        for _ in range(600):
            a = d.predict(obs)
            labels.append(a.copy())
            obs, *_ = env.step(a)
        out.append(np.array(labels))
    np.testing.assert_array_equal(out[0], out[1])
    with pytest.raises(ValueError, match="holds a agents.cusum.diagnoser:CusumDiagnoser, not a"):
        AlwaysHealthy.load(tmp_path / "cusum")
    with pytest.raises(ValueError, match="no saved diagnoser"):
        CusumDiagnoser.load(tmp_path / "nothing")


def test_a_save_under_the_old_module_path_loads(fitted, tmp_path):
    folder = fitted.save(tmp_path / "cusum")
    config = json.loads((folder / "config.json").read_text())
    assert config["class"] == "agents.cusum.diagnoser:CusumDiagnoser"
    old = {**config, "class": "agents.cusum:CusumDiagnoser"}  # as saved in the layout before the packages
    (folder / "config.json").write_text(json.dumps(old))
    loaded = CusumDiagnoser.load(folder)
    signals = run_episode(gym.make(SERIES), fitted, [FaultSpec("tf1", "gain")], seed=9).signals
    np.testing.assert_array_equal(loaded.predict_episode(signals), fitted.predict_episode(signals))


@pytest.mark.parametrize(
    ("faults", "seed"),
    [
        ([], 0),
        ([FaultSpec("tf1", "gain")], 3),
        ([FaultSpec("tf2", "bias", onset=300, duration=200)], 5),  # the alarm clears, the label returns
        ([FaultSpec("tf1", "bias", onset=200), FaultSpec("tf2", "gain", onset=500)], 7),
    ],
)
def test_predict_episode_gives_the_numpy_step_by_step_labels(fitted, faults, seed, monkeypatch):
    """The batch path (compiled CUSUM over the whole episode) against step-by-step predict
    with the numpy recursion it replaced: the runner scores whichever it is given."""
    env = gym.make(SERIES)
    batch = run_episode(env, fitted, faults, seed, batch=True)
    after_batch = fitted.explain(), fitted.confidence()
    with monkeypatch.context() as m:
        numpy_reference.numpy_paths(m)
        step = run_episode(env, fitted, faults, seed, batch=False)
    assert (step.labels != 0).any() == bool(faults)
    np.testing.assert_array_equal(batch.labels, step.labels)
    assert after_batch[0] == fitted.explain()  # and the state it ends in
    np.testing.assert_array_equal(np.concatenate(after_batch[1]), np.concatenate(fitted.confidence()))


@pytest.mark.parametrize("seed", [7, 11])
def test_predict_episode_gives_the_step_by_step_labels_with_rejoin(seed):
    d = CusumDiagnoser(rejoin=200).fit(SERIES)
    env, faults = gym.make(SERIES), [FaultSpec("tf2", "gain", magnitude=1.3, onset=300, duration=400)]
    batch = run_episode(env, d, faults, seed, batch=True)
    step = run_episode(env, d, faults, seed, batch=False)
    np.testing.assert_array_equal(batch.labels, step.labels)


def _runs(labels: np.ndarray) -> list[int]:
    """The label of each run of equal labels, in order."""
    return [int(labels[0])] + [int(v) for v in labels[1:][np.diff(labels) != 0]]


def test_an_alarm_that_soon_follows_another_isolates_on_both():
    """A gain fault of tf2 whose input rests near zero leaves next to nothing: the alarm clears
    during the fault, and a fresh start would isolate the new alarm's first samples (one input
    level) as a bias; rejoined with the last alarm's samples it stays a gain fault."""
    env, faults = gym.make(SERIES), [FaultSpec("tf2", "gain", magnitude=1.3, onset=300, duration=400)]
    fresh, rejoined = (
        run_episode(env, CusumDiagnoser(rejoin=r).fit(SERIES), faults, 7, batch=True).labels[300:700, 1]
        for r in (0, 200)
    )
    assert _runs(fresh)[2:] == [0, 1, 2]  # healthy while the fault rests, then a bias before the gain
    assert _runs(rejoined)[2:] == [0, 2]


@pytest.fixture(scope="module")
def fitted_amb():
    return CusumDiagnoser().fit("fdd_envs/AMB-v0")


@pytest.mark.parametrize(("faults", "seed"), [([FaultSpec("pa1", "bias")], 2), (None, 4)])  # None: the env's draw
def test_predict_episode_gives_the_numpy_step_by_step_labels_on_amb(fitted_amb, faults, seed, monkeypatch):
    env = gym.make("fdd_envs/AMB-v0", disable_env_checker=True)
    batch = run_episode(env, fitted_amb, faults, seed, batch=True)
    with monkeypatch.context() as m:
        numpy_reference.numpy_paths(m)
        step = run_episode(env, fitted_amb, faults, seed, batch=False)
    assert (step.labels != 0).any()
    np.testing.assert_array_equal(batch.labels, step.labels)


def test_bad_parameters():
    with pytest.raises(ValueError, match="false_alarm_rate must be in"):
        CusumDiagnoser(false_alarm_rate=2)
    with pytest.raises(ValueError, match="window must be a positive integer"):
        CusumDiagnoser(window=0)
    with pytest.raises(ValueError, match="rejoin must be a non-negative integer, got -1"):
        CusumDiagnoser(rejoin=-1)
    with pytest.raises(ValueError, match="rejoin must be a non-negative integer, got True"):
        CusumDiagnoser(rejoin=True)


def test_refuses_an_env_without_signal_observations():
    with pytest.raises(ValueError, match=r"observations have shape \(96, 128, 3\).*needs signal observations"):
        CusumDiagnoser().fit("fdd_envs/IntruderWall-v0")
