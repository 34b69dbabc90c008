"""The statistical baseline: CUSUM theory, the ARX fit, and the diagnoser end to end."""

import json

import gymnasium as gym
import numpy as np
import numpy_reference
import pytest

from agents.baselines import AlwaysHealthy
from agents.common.arx import ArxModel
from agents.common.ramps import RISES
from agents.cusum import CusumDiagnoser
from agents.cusum.diagnoser import isolation_features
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


def test_isolation_features_by_hand():
    """Each fault fitted alone: a bias leaves its size times sqrt(n), a gain fault its size times
    the output's root sum of squares, each the larger for its own fault; over one output level
    they are equal; a ramp is fitted at its rise; NaN rows count nowhere; the sign is dropped."""
    n, sigma = 40, np.array([0.5])
    p = np.linspace(1.0, 3.0, n)[:, None]
    bias = isolation_features(np.full((n, 1), -0.2), p, sigma)
    assert bias[0] == pytest.approx(0.2 * np.sqrt(n) / 0.5) and bias[1] < bias[0]
    gain = isolation_features(0.3 * p, p, sigma)
    assert gain[1] == pytest.approx(0.3 * np.sqrt((p**2).sum()) / 0.5) and gain[0] < gain[1]
    level = isolation_features(np.full((n, 1), 0.6), np.full((n, 1), 2.0), sigma)
    assert level[0] == pytest.approx(level[1])
    rise = RISES[6]  # 8 samples
    w = np.minimum(1.0, np.arange(1, n + 1) / rise)[:, None]
    ramp = isolation_features(0.2 * w, p, sigma)
    assert (
        ramp[0] == pytest.approx(0.2 * np.sqrt((w**2).sum()) / 0.5) and ramp[0] > 0.2 * w.sum() / np.sqrt(n) / 0.5
    )  # > abrupt
    holes = 0.2 * w
    holes[[5, 17]] = np.nan  # the ramp keeps its time: no sample moves up into the hole
    ok = np.ones(n, bool)
    ok[[5, 17]] = False
    assert isolation_features(holes, p, sigma)[0] == pytest.approx(0.2 * np.sqrt((w[ok] ** 2).sum()) / 0.5)
    assert isolation_features(np.zeros((0, 1)), np.zeros((0, 1)), sigma).tolist() == [0.0, 0.0]


def test_an_alarm_is_named_the_fault_that_fits_it_best(fitted, monkeypatch):
    """Signatures learnt where the runs' outputs moved little lean toward each other (a bias's
    gain feature is high too); an alarm whose gain feature is the larger is a gain fault even
    where its cosine is nearer the bias's signature, and its confidence says so; a feature that
    is no mode's own (another output's) does not decide; a mode's cosine below unknown_below is
    still unknown."""
    d = CusumDiagnoser().fit(SERIES)
    d.signatures = [np.array([[0.76, 0.65], [0.38, 0.92]])] * 2
    d.reset()
    d._alarm_at[0] = d._iso_from[0] = 0
    feats = np.array([183.0, 242.0])
    monkeypatch.setattr(d, "_features", lambda *args, **kwargs: feats)
    rows = np.zeros((5, 1))
    assert np.argmax(d.signatures[0] @ (feats / np.linalg.norm(feats))) == 0  # the cosine's choice: bias
    assert d._isolate(0, rows, rows, 0) == 2  # gain
    assert np.argmax(d.confidence()[0]) == 2 and "gain 242.0" in d.explain()
    feats[:] = [242.0, 183.0]
    assert d._isolate(0, rows, rows, 0) == 1  # bias
    assert np.argmax(d.confidence()[0]) == 1
    d.signatures[0] = np.array([[0.76, 0.65, 0.0, 0.0], [0.38, 0.92, 0.0, 0.0]])  # two outputs, the second's
    feats = np.array([183.0, 242.0, 900.0, 0.0])  # features no mode's own
    monkeypatch.setattr(d, "_features", lambda *args, **kwargs: feats)
    assert d._isolate(0, rows, rows, 0) == 2
    d.params["unknown_below"] = 0.999
    assert d._isolate(0, rows, rows, 0) == d.schema.components[0].unknown


@pytest.mark.parametrize("component", ["tf1", "tf2"])
def test_names_faults_of_any_size_sign_and_onset(component):
    """Gains above and below 1 and biases of either sign, at onsets off any grid, abrupt and
    ramping: named in most of their samples."""
    d, env, c = CusumDiagnoser(window=200, rejoin=200).fit(SERIES), gym.make(SERIES), int(component[-1]) - 1
    for mode, magnitude in (("gain", 1.5), ("gain", 0.6), ("bias", -0.5), ("bias", 0.4)):
        for profile, onset, rise in (("abrupt", 333, None), ("incipient", 517, 60)):
            fault = FaultSpec(
                component, mode, onset=onset, duration=300, magnitude=magnitude, profile=profile, rise=rise
            )
            accuracy = run_episode(env, d, [fault], 3, batch=True).scores[c].accuracy
            assert accuracy > 75, (fault, accuracy)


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
    assert _runs(fresh)[2:4] == [0, 1]  # healthy while the fault rests, then a bias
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
