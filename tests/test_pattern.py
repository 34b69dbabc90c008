"""Pattern-recognition diagnosers: causal, batch == step by step, learns the faults, persists."""

import json

import gymnasium as gym
import numpy as np
import pytest

from agents import EnvMaker
from agents.common.units import settled
from agents.pattern import CollectedPatternDiagnoser, PatternDiagnoser
from agents.presets import preset
from benchmarks.runner import evaluate, run_episode
from fdd_envs import FaultSpec

from conftest import SERIES

SMALL = {"episodes": 2, "epochs": 50, "classifier_epochs": 150, "max_rows": 1500}


@pytest.fixture(scope="module")
def pattern():
    # More runs than SMALL: the tests below score what it learnt (SMALL names tf2's gain in
    # 36-79% of its samples, by training seed).
    return PatternDiagnoser(**{**SMALL, "episodes": 4, "classifier_epochs": 300}).fit(SERIES)


def play_steps(diagnoser, faults, seed):
    env = gym.make(SERIES)
    obs, _ = env.reset(seed=seed, options={"faults": faults})
    diagnoser.reset()
    signals, labels = [obs[-1:]], []
    while True:
        action = diagnoser.predict(obs)
        labels.append(action.copy())
        obs, _, _, truncated, _ = env.step(action)
        if truncated:
            return np.concatenate(signals), np.array(labels)
        signals.append(obs[-1:])


def test_batch_decisions_equal_step_by_step(pattern):
    signals, labels = play_steps(pattern, [FaultSpec("tf2", "gain", onset=300)], seed=4)
    np.testing.assert_array_equal(pattern.predict_episode(signals), labels)


def _tapped_residuals(p, signals):
    """What the residuals of ``p``'s healthy models are from tapped rows (the nonlinear path)."""
    feats, targets = p.layout.features(signals)
    pred = p.net.predict(np.nan_to_num(feats))
    pred[~np.isfinite(feats).all(axis=-1)] = np.nan
    return (targets - pred) / p.sigma[:, None, :], targets


@pytest.fixture(scope="module")
def pattern_taps():
    """Output taps on tf1, and healthy learnt from fault-free samples only."""
    taps = {"tf1": {"horizon": 1, "in_taps": 4, "out_taps": 2}}
    return PatternDiagnoser(**SMALL, fit_from="fault-free", unit_taps=taps).fit(SERIES)


@pytest.mark.parametrize("which", ["pattern", "pattern_taps"])
def test_linear_residuals_equal_the_tapped_rows(which, request):
    """A linear healthy model's residuals come from strided windows of the signals; they are the
    tapped rows' (to float32 rounding), NaN where a tap is missing, for one run or a batch."""
    p = request.getfixturevalue(which)
    signals, _ = play_steps(p, [FaultSpec("tf1", "bias", onset=300)], seed=5)
    signals[400, 0] = np.nan  # a lost input sample
    want, targets = _tapped_residuals(p, signals)
    got, outputs = p._residuals_linear(signals)
    np.testing.assert_allclose(got, want, atol=1e-2, equal_nan=True)  # noise units of rows in float32
    np.testing.assert_array_equal(outputs, targets)
    np.testing.assert_array_equal(p._residuals(signals)[0], got)  # the path a linear model takes
    batch, _ = p._residuals(np.stack([signals, signals]))
    np.testing.assert_array_equal(batch[:, 1], got)


def test_healthy_from_fault_free_samples_and_unit_taps(pattern_taps):
    """``fit_from="fault-free"`` and per-unit taps train, still detect, and stay quiet healthy."""
    p = pattern_taps
    assert p.layout.lags[0] == ([0, 1, 2, 3], [1, 2]) and p.layout.lags[1][0] == list(range(100))
    env = gym.make(SERIES)
    score = run_episode(env, p, [FaultSpec("tf1", "bias", onset=300)], seed=11).scores[0]
    assert score.isolation_delay is not None and score.accuracy >= 60
    assert not run_episode(env, p, [], seed=12).labels.any()
    with pytest.raises(ValueError, match=r"unit_taps names units \['tf9'\]"):
        PatternDiagnoser(**SMALL, unit_taps={"tf9": {"in_taps": 2}}).fit(SERIES)


def test_fault_free_keeps_other_units_faults_out_of_what_is_healthy(pattern, pattern_taps):
    """tf2 faulty from sample 300 of run 0: with ``fit_from="healthy"`` tf1's later samples still
    count as healthy, with ``"fault-free"`` they do not; a run that never had a fault counts whole."""
    modes = np.zeros((2, 1000, 2), np.int64)
    modes[0, 300:, 1] = 2
    late = slice(400, 1000)
    unit, plant = pattern._healthy_rows(modes)[0], pattern_taps._healthy_rows(modes)[0]
    assert unit[0, late].all() and not plant[0, late].any()
    assert plant[0, 200:300].all() and plant[1, 200:].all()
    assert np.array_equal(pattern_taps._plant_ok(modes), ~modes.any(axis=-1))


def test_release_keeps_a_fault_through_healthy_looking_decisions(pattern):
    """A fault label goes back to healthy after ``hold`` healthy decisions, or ``release``."""
    healthy, fault, none = pattern._healthy(0), np.eye(3)[1], np.full(3, np.nan)
    try:
        for release, back_after in ((None, 5), (20, 20)):
            pattern.params["release"] = release
            pattern.reset()
            for _ in range(5):
                pattern._update(0, fault, none)
            assert pattern._unit_labels[0] == 1
            steps = 0
            while pattern._unit_labels[0] != 0 and steps < 100:
                pattern._update(0, healthy, none)
                steps += 1
            assert steps == back_after
    finally:
        pattern.params["release"] = None


def test_sure_is_asked_of_naming_a_fault_not_of_keeping_it(pattern):
    """Between the gates an unsure classifier neither names a fault nor drops one it still
    finds the most probable; below the first gate the unit is healthy."""
    unsure = np.array([0.3, 0.6, 0.1])  # bias most probable, not sure of it
    sure = pattern.params["sure"]
    low, high = pattern.gate[:, 0]
    between = np.array([(low + high) / 2])
    gated = pattern._gated(0, unsure[None], between)[:, 0]
    np.testing.assert_array_equal(gated[0], pattern._healthy(0))
    np.testing.assert_array_equal(gated[1], unsure)
    sure_bias = np.array([(1 - sure) / 2, sure, (1 - sure) / 2])
    np.testing.assert_array_equal(pattern._gated(0, sure_bias[None], between)[0, 0], sure_bias)
    assert np.isnan(pattern._gated(0, unsure[None], np.array([low / 2]))[1]).all()
    pattern.reset()
    for _ in range(20):
        pattern._update(0, *gated)
    assert pattern._unit_labels[0] == 0  # never named while unsure
    for _ in range(5):
        pattern._update(0, sure_bias, np.full(3, np.nan))
    assert pattern._unit_labels[0] == 1
    for _ in range(20):
        pattern._update(0, *gated)
    assert pattern._unit_labels[0] == 1  # kept while bias stays the most probable
    barely = np.array([0.34, 0.35, 0.31])  # most probable, below unknown_below: still kept
    for _ in range(20):
        pattern._update(0, pattern._healthy(0), barely)
    assert pattern._unit_labels[0] == 1
    healthy_first = np.array([0.6, 0.35, 0.05])  # the named fault second: its gated decision counts
    for _ in range(4):
        pattern._update(0, pattern._healthy(0), healthy_first)
    assert pattern._unit_labels[0] == 1  # hold: not yet
    pattern._update(0, pattern._healthy(0), healthy_first)
    assert pattern._unit_labels[0] == 0
    for _ in range(5):
        pattern._update(0, sure_bias, np.full(3, np.nan))
    gain_most = np.array([0.3, 0.1, 0.6])
    for _ in range(5):
        pattern._update(0, pattern._healthy(0), gain_most)
    assert pattern._unit_labels[0] == 0  # not the fault named: the gated (healthy) decision counts


def test_causal_a_later_change_leaves_earlier_labels(pattern):
    signals, _ = play_steps(pattern, [], seed=5)
    changed = signals.copy()
    changed[600:, 1] += 1.0
    a, b = pattern.predict_episode(signals), pattern.predict_episode(changed)
    np.testing.assert_array_equal(a[:600], b[:600])
    assert (b[620:700, 0] != 0).any()  # and it does notice the change


def test_detects_and_isolates_on_held_out_seeds(pattern):
    # Twice the default deviations: the defaults lie within what healthy units 5% off nominal
    # do, which the classifier learnt to call healthy.
    # A gain leaves nothing while its input rests near zero: named in fewer of its samples.
    scenarios = [[FaultSpec("tf1", "bias", magnitude=0.8)], [FaultSpec("tf2", "gain", magnitude=1.5)]]
    for (spec,), records in zip(scenarios, evaluate(SERIES, pattern, scenarios, seeds=[0, 1]), strict=True):
        c = ("tf1", "tf2").index(spec.component)
        for r in records:
            assert r.scores[c].detection_delay is not None and r.scores[c].detection_delay < 40
            assert r.scores[c].accuracy > (70 if spec.mode == "bias" else 60)


def test_collected_maps_system_states_to_components():
    d = CollectedPatternDiagnoser(**SMALL).fit(SERIES)
    assert [u.name for u in d.units] == ["plant"] and len(d.units[0].modes) == 5
    record = run_episode(gym.make(SERIES), d, [FaultSpec("tf2", "bias", magnitude=1.2)], seed=2)
    window = record.labels[450:800]
    # The system state goes to the faulty component (bias or gain: small training, one plant model)
    assert (window[:, 1] != 0).mean() > 0.7 and (window[:, 0] == 0).mean() > 0.7
    conf = d.confidence()
    assert [len(c) for c in conf] == [4, 4] and all(abs(c.sum() - 1) < 1e-9 for c in conf)


def test_save_load_and_explain(pattern, tmp_path):
    signals, _ = play_steps(pattern, [FaultSpec("tf1", "gain", onset=200)], seed=7)
    pattern.save(tmp_path / "p")
    loaded = PatternDiagnoser.load(tmp_path / "p")
    np.testing.assert_array_equal(loaded.predict_episode(signals), pattern.predict_episode(signals))
    assert "tf1:" in loaded.explain() and "classifier:" in loaded.explain()
    assert set(pattern.timing) == {"data_seconds", "model_seconds", "classifier_seconds"}
    assert pattern.n_parameters["classifiers"] > 0


def test_a_save_under_the_old_module_path_loads(pattern, tmp_path):
    signals, _ = play_steps(pattern, [FaultSpec("tf2", "bias", onset=300)], seed=4)
    folder = pattern.save(tmp_path / "p")
    config = json.loads((folder / "config.json").read_text())
    assert config["class"] == "agents.pattern.diagnoser:PatternDiagnoser"
    old = {**config, "class": "agents.pattern:PatternDiagnoser"}  # as saved in the layout before the packages
    (folder / "config.json").write_text(json.dumps(old))
    loaded = PatternDiagnoser.load(folder)
    np.testing.assert_array_equal(loaded.predict_episode(signals), pattern.predict_episode(signals))


# -- off the trained point: sizes, directions, onsets, a second fault, other units of the plant --


@pytest.fixture(scope="module")
def pattern_full():
    """At its defaults, as the suite trains it: sizes, directions, onsets and profiles drawn."""
    return PatternDiagnoser().fit(SERIES)


@pytest.mark.parametrize(
    "spec",
    [
        FaultSpec("tf1", "bias", magnitude=-0.6),
        FaultSpec("tf1", "bias", magnitude=1.6),
        FaultSpec("tf1", "gain", magnitude=0.6),
        FaultSpec("tf2", "gain", magnitude=1.8),
    ],
)
def test_sizes_and_directions_off_the_default_one(pattern_full, spec):
    record = run_episode(gym.make(SERIES), pattern_full, [spec], seed=6)
    c = pattern_full.schema.component_names.index(spec.component)
    # A gain's first samples can look like a bias until its input moves.
    least = 80 if spec.mode == "bias" else 75
    assert record.scores[c].detection_delay is not None and record.scores[c].accuracy >= least, (spec, record.scores[c])
    assert not record.scores[1 - c].false_positive


@pytest.mark.parametrize("onset", [401, 437, 562])
def test_an_onset_anywhere(pattern_full, onset):
    env = gym.make(SERIES)
    for spec in (
        FaultSpec("tf1", "bias", onset=onset, magnitude=-0.8),
        FaultSpec("tf2", "gain", onset=onset, magnitude=1.5),
    ):
        record = run_episode(env, pattern_full, [spec], seed=2)
        c = pattern_full.schema.component_names.index(spec.component)
        assert record.scores[c].detection_delay is not None and record.scores[c].accuracy >= 70, (
            spec,
            record.scores[c],
        )


def test_a_fault_right_after_the_warm_up_shows_before_the_taps_fill(pattern_full):
    """SeriesPlant starts at rest: the healthy models read their taps before the first sample as
    zeros (the plant's past), so a fault at sample 55 is seen long before 99 samples of taps
    and a 32-sample feature window would fill (sample 130)."""
    assert pattern_full.layout.lead_in == pattern_full.layout.max_lag > 90
    record = run_episode(gym.make(SERIES), pattern_full, [FaultSpec("tf1", "bias", onset=55, magnitude=-0.9)], seed=1)
    assert record.scores[0].detection_delay is not None and record.scores[0].detection_delay < 40, record.scores[0]


def test_settled_reads_a_known_mode_before_the_first_sample():
    """What the gate learns healthy energy from: samples whose mode held over the taps, counting
    the samples before the first as the mode the plant had there (healthy, at rest) when known."""
    mode = np.array([[0, 0, 0, 1, 1, 1, 1, 0]])
    F, T = False, True
    np.testing.assert_array_equal(settled(mode, 2)[0], [F, F, T, F, F, T, T, F])
    np.testing.assert_array_equal(settled(mode, 2, before=0)[0], [T, T, T, F, F, T, T, F])
    np.testing.assert_array_equal(settled(mode, 2, before=1)[0], [F, F, T, F, F, T, T, F])


def test_a_second_fault_on_the_other_component_shows_while_the_first_is_on(pattern_full):
    faults = [
        FaultSpec("tf1", "bias", onset=300, duration=500, magnitude=0.8),
        FaultSpec("tf2", "gain", onset=500, duration=400, magnitude=0.7),
    ]
    record = run_episode(gym.make(SERIES), pattern_full, faults, seed=3)
    assert record.scores[0].accuracy >= 85 and record.scores[1].accuracy >= 60, record.scores


@pytest.mark.parametrize("kwargs", [{"params_spread": 0.05}, {"snr_db": 50.0}])
def test_healthy_units_of_the_plant_and_a_noisier_env_raise_no_alarm(pattern_full, kwargs):
    """It learnt healthy units within the plant's 5% tolerance and 10 dB either way as healthy;
    a fault still shows under both."""
    env = gym.make(SERIES, **kwargs)
    for seed in range(4):
        assert not any(s.false_positive for s in run_episode(env, pattern_full, [], seed=seed).scores), (kwargs, seed)
    record = run_episode(env, pattern_full, [FaultSpec("tf2", "bias", magnitude=1.2)], seed=9)
    assert record.scores[1].accuracy >= 80


@pytest.fixture(scope="module")
def pattern_preset():
    """As the suite runs it on SeriesPlant-v0 (its preset)."""
    return PatternDiagnoser(**preset("pattern", "SeriesPlant")).fit(SERIES)


def test_the_preset_learns_other_units_at_other_noise_levels_as_healthy(pattern_preset):
    """Its healthy runs of units within the spread are at the env's SNR and 10 dB either way, as
    healthy variation draws them together (``shift_spread``); and the preset raises no alarm on six
    such runs 10 dB noisier, where a fault still shows."""
    runs = pattern_preset._classifier_runs(EnvMaker(SERIES), np.random.default_rng(0), 4, 10**6)
    assert (~runs[2]).sum() == 4 + 2 * 3  # the spread's runs: 4 at the env's SNR, 3 at each shift
    env = gym.make(SERIES, params_spread=0.05, snr_db=50.0)
    for seed in range(6):
        assert not any(s.false_positive for s in run_episode(env, pattern_preset, [], seed=seed).scores), seed
    record = run_episode(env, pattern_preset, [FaultSpec("tf2", "bias", magnitude=1.2)], seed=9)
    assert record.scores[1].detection_delay is not None and record.scores[1].accuracy >= 70, record.scores[1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"hold": 0}, "hold must be an integer >= 1"), ({"healthy_weight": 0}, "healthy_weight must be > 0"),
     ({"feature_window": 2}, "feature_window"),
     ({"release": 0}, "release must be an integer >= 1 or None, got 0"),
     ({"unit_taps": ["tf1"]}, r"unit_taps must map unit names to dicts of"),
     ({"unit_taps": {"tf1": 3}}, r"unit_taps must map unit names to dicts of"),
     ({"fit_from": "faulty"}, r"fit_from must be one of \('healthy', 'fault-free'\), got 'faulty'"),
     ({"self_sensing": -1}, "self_sensing must be"),
     ({"self_sensing": 1000, "collected": True}, "not pattern-collected"),
     ({"shift_spread": "yes"}, r"shift_spread must be True or False, got 'yes'")],
)  # fmt: skip
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PatternDiagnoser(**kwargs)


def test_table_4_2_splits_the_training_time(tmp_path, capsys):
    from benchmarks.cli import main

    assert main(["reproduce", "table-4.2", "--agents", "pattern-collected", "--json", str(tmp_path / "t.json")]) == 0
    printed = capsys.readouterr().out
    assert "pattern recognition, collected" in printed and "3877" in printed
    import json

    (entry,) = json.loads((tmp_path / "t.json").read_text())["approaches"]
    assert set(entry["timing"]) == {"data_seconds", "model_seconds", "classifier_seconds"}
    assert entry["train_seconds"] >= sum(entry["timing"].values()) * 0.99
    assert entry["learned_numbers"] > 100


@pytest.mark.slow
def test_figure_4_5_is_drawn(tmp_path):
    from benchmarks.cli import main

    assert main(["reproduce", "figure-4.5", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "figure-4-5.png").stat().st_size > 20_000


@pytest.mark.slow
def test_amb_preset_detects_faults_and_stays_quiet_on_a_healthy_rotor():
    """AMB-v0 with the suite's preset (the bank's units, healthy learnt from fault-free samples):
    an amplifier bias and a coil short are named on their own component; a healthy run, and a
    unit within the 5% parameter spread, raise no alarm."""
    from agents.base import EnvMaker
    from agents.presets import preset

    kw = {"decision_interval": 10}
    p = PatternDiagnoser(**preset("pattern", "AMB"), episodes=2).fit(EnvMaker("fdd_envs/AMB-v0", **kw))
    env = gym.make("fdd_envs/AMB-v0", **kw)
    for c, fault in ((1, FaultSpec("pa1", "bias", onset=6000, duration=9000, magnitude=0.5)),
                     (3, FaultSpec("act1", "short_circuit", onset=6000, duration=9000, magnitude=0.25))):  # fmt: skip
        record = run_episode(env, p, [fault], seed=21)
        assert record.scores[c].isolation_delay is not None and record.scores[c].accuracy >= 50
    assert not run_episode(env, p, [], seed=22).labels.any()
    spread = gym.make("fdd_envs/AMB-v0", params_spread=0.05, **kw)
    assert not run_episode(spread, p, [], seed=23).labels.any()
    # The sensor against the coils' flux position (self-sensing), summed alike step by step and in a batch.
    bias = [FaultSpec("sensor", "bias", onset=6003, duration=9000, magnitude=40e-6)]
    step, batch = (run_episode(env, p, bias, seed=24, batch=b) for b in (False, True))
    np.testing.assert_array_equal(batch.labels, step.labels)
    assert step.scores[0].detection_delay is not None  # a bias is seldom named (see the docs), but seen
