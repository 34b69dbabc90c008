"""The fault model bank diagnosers on SeriesPlant: accuracy, causality, novel faults, persistence."""

import copy
import dataclasses
import inspect

import gymnasium as gym
import numpy as np
import numpy_reference
import pytest

from agents import Budget, EnvMaker, make_diagnoser
from agents.bank import CollectedBankDiagnoser, ModelBankDiagnoser
from agents.bank.config import BankConfig
from agents.bank.fuzzy_decisions import CONFIRM, UNKNOWN_RECOVERY
from agents.base import BaseDiagnoser
from agents.common.units import collected_units, distributed_units
from agents.presets import BANK_SERIES_TABLES
from benchmarks.runner import DiagnoserError, evaluate, run_episode
from fdd_envs import FaultSpec, schema_of

from conftest import SERIES


@pytest.fixture(scope="module")
def bank():
    return ModelBankDiagnoser().fit(SERIES)


@pytest.fixture(scope="module")
def fuzzy_bank():
    """The dissertation's bank as its tables run it: time-delay networks, the Mamdani decisions."""
    return ModelBankDiagnoser(**BANK_SERIES_TABLES).fit(SERIES)


@pytest.fixture(scope="module")
def collected():
    return CollectedBankDiagnoser().fit(SERIES)


def _faults(schema):
    return [[FaultSpec(c, m)] for c, m in schema.system_states[1:]]


def test_units_follow_the_schema(bank):
    schema = bank.schema
    dist = distributed_units(schema)
    assert [(u.name, u.inputs, u.outputs, u.modes) for u in dist] == [
        ("tf1", ("u",), ("y1",), ("healthy", "bias", "gain")),
        ("tf2", ("y1",), ("y2",), ("healthy", "bias", "gain")),
    ]
    (plant,) = collected_units(schema)
    assert plant.inputs == ("u",) and plant.outputs == ("y1", "y2") and len(plant.modes) == 5


def test_distributed_bank_detects_and_isolates_every_fault(bank):
    schema = bank.schema
    scenarios = [[], *_faults(schema)]
    records = evaluate(SERIES, bank, scenarios, seeds=[2])
    assert not any(s.false_positive for r in records[0] for s in r.scores)
    for (spec,), runs in zip(scenarios[1:], records[1:], strict=True):
        c = schema.component_names.index(spec.component)
        for r in runs:
            # At the default sizes (bias 10% of full scale, gain x1.25) a fault shows within a few
            # samples; a gain is told from the unit-to-unit variation once its fitted size is
            # clear of the healthy band.
            assert r.scores[c].detection_delay is not None and r.scores[c].detection_delay <= 10
            assert r.scores[c].accuracy >= 90, (spec, r.seed, r.scores[c])
            assert not r.scores[1 - c].false_positive


def test_collected_bank_maps_system_states_to_components(collected):
    """The whole-plant bank sees tf1's spread in y2 too, so its healthy bands are wider than the
    distributed one's: a bias of 20% of y2's full scale (twice the default)."""
    env = gym.make(SERIES)
    record = run_episode(env, collected, [FaultSpec("tf2", "bias", magnitude=1.07)], seed=4)
    labels = record.labels[420:800]
    assert (labels[:, 1] == 1).mean() > 0.9  # tf2 bias
    assert (labels[:, 0] == 0).mean() > 0.9  # tf1 healthy
    assert record.scores[1].accuracy > 90
    probs = collected.confidence()
    assert all(p.sum() == pytest.approx(1.0) for p in probs)


def _labels_for(diagnoser, signals):
    diagnoser.reset()
    return np.array([diagnoser.predict(signals[t : t + 1]) for t in range(len(signals))])


def test_labels_are_causal(bank):
    env = gym.make(SERIES)
    record = run_episode(env, bank, [FaultSpec("tf1", "gain", onset=300)], seed=0)
    signals = record.signals.astype(np.float32)
    before = _labels_for(bank, signals)
    changed = signals.copy()
    changed[500:, 1:] += 3.0  # a different future
    after = _labels_for(bank, changed)
    np.testing.assert_array_equal(before[:500], after[:500])
    assert (after[500:510] != before[500:510]).any()  # and the change is seen once it happens
    np.testing.assert_array_equal(before, record.labels)  # the same as through the env


def test_a_fault_no_model_explains_is_unknown(bank):
    """tf2 made resonant (its damping 10x lower, the same static gain): neither a bias nor a gain
    of either size explains the ringing after each input step, so tf2 is unknown there (and
    healthy once it has died out), never a known fault."""
    env = gym.make(SERIES, params={"den2": (1.0, 0.2, 3.0)})
    record = run_episode(env, bank, [], seed=0)
    tf2 = record.labels[100:, 1]
    assert (tf2 == 3).mean() > 0.3 and (tf2 == 1).mean() + (tf2 == 2).mean() < 0.05
    assert (record.labels[100:, 0] == 0).all()  # tf1 still explained by its healthy model


def test_a_fault_ten_times_the_trained_size_is_still_that_fault(bank):
    record = run_episode(gym.make(SERIES), bank, [FaultSpec("tf1", "bias", magnitude=4.0)], seed=0)
    assert (record.labels[405:800, 0] == 1).mean() > 0.95


def test_a_fault_of_the_other_sign_is_still_that_fault(bank):
    env = gym.make(SERIES)
    record = run_episode(env, bank, [FaultSpec("tf1", "bias", magnitude=-0.4)], seed=0)
    assert (record.labels[420:800, 0] == 1).mean() > 0.9
    assert record.scores[0].accuracy > 90


def test_the_sizes_a_fault_can_have_come_from_its_range():
    """In multiples of each model's trained deviation: a SeriesPlant gain of 1.25 in [0, 3] is
    -4 to 8 of them, a bias of 0.4 in [-4, 4] +-10, each far end with half a trained size of
    room; an amplifier failure (a share lost, trained at all of it) stops at 0 exactly; a
    model of ``size_levels`` counts in its own trained size."""
    from agents.bank.models import RANGE_ROOM, BankModels

    series = BankModels(BankConfig(), schema_of(gym.make(SERIES))).size_range
    np.testing.assert_allclose(series[0], [[-10 - RANGE_ROOM, 10 + RANGE_ROOM], [-4 - RANGE_ROOM, 8 + RANGE_ROOM]])
    amb = BankModels(BankConfig(size_levels=(-1.0, 2.0)), schema_of(gym.make("fdd_envs/AMB-v0")))
    pa1 = [amb.model_name(m) for m in np.flatnonzero(amb.unit_of == 1)][1:]
    ranges = dict(zip(pa1, amb.size_range[1], strict=False))
    np.testing.assert_allclose(ranges["pa1.failure"], [0.0, 1 + RANGE_ROOM])  # no level: -1 and 2 are outside [0, 1]
    np.testing.assert_allclose(ranges["pa1.bias@-0.3"], [-5 - RANGE_ROOM, 5 + RANGE_ROOM])
    np.testing.assert_allclose(ranges["pa1.gain@1.2"], [-5 - RANGE_ROOM, 10 + RANGE_ROOM])  # trained 0.8: -1 x -0.2
    np.testing.assert_allclose(ranges["pa1.gain@0.6"], [-5 - RANGE_ROOM, 2.5 + RANGE_ROOM])


def test_baseline_and_unexplaining_units_must_be_units_of_a_band_bank():
    from agents.bank.models import BankModels

    with pytest.raises(ValueError, match=r"baseline_units .* must be a list of unit names, got 'sensor'"):
        BankConfig(baseline_units="sensor")
    with pytest.raises(ValueError, match=r"baseline_units .* need band decisions, got decision='fuzzy'"):
        BankConfig(baseline_units=["tf1"], decision="fuzzy")
    config = BankConfig(baseline_units=("tf1", "sensor"))
    with pytest.raises(ValueError, match=r"baseline_units names units \['sensor'\]; the units are \['tf1', 'tf2'\]"):
        BankModels(config, schema_of(gym.make(SERIES))).band_settings(config)
    config = BankConfig(baseline_units=["tf2"], unexplaining_units=("tf1",))
    settings = BankModels(config, schema_of(gym.make(SERIES))).band_settings(config)
    assert settings.baseline == (1,) and settings.unexplaining == (0,)
    with pytest.raises(ValueError, match=r"unexplaining_units names units \['pa1'\]"):
        config = BankConfig(unexplaining_units=["pa1"])
        BankModels(config, schema_of(gym.make(SERIES))).band_settings(config)


def test_explain_and_confidence(bank):
    env = gym.make(SERIES, faults=[FaultSpec("tf2", "bias", onset=100, duration=900)])
    run_episode(env, bank, None, seed=0)
    text = bank.explain()
    assert text.startswith("tf1: healthy (residual within the noise)") and "tf2: bias (energy" in text
    assert "bias size +1.00x (left 0%)" in text  # the trained size, explained whole
    tf1, tf2 = bank.confidence()
    assert tf1.sum() == pytest.approx(1.0) and tf2.sum() == pytest.approx(1.0)
    assert np.argmax(tf1) == 0 and np.argmax(tf2) == 1


def test_save_load_round_trip_and_mismatch(bank, tmp_path):
    folder = bank.save(tmp_path / "bank")
    loaded = BaseDiagnoser.load.__func__(ModelBankDiagnoser, folder)
    env = gym.make(SERIES)
    a = run_episode(env, bank, [FaultSpec("tf1", "bias")], seed=5)
    b = run_episode(env, loaded, [FaultSpec("tf1", "bias")], seed=5)
    np.testing.assert_array_equal(a.labels, b.labels)
    with pytest.raises(ValueError, match="does not match the env: decision_interval 1 != 5"):
        run_episode(gym.make(SERIES, decision_interval=5), loaded, [], seed=0)
    with pytest.raises(ValueError, match="holds a agents.bank.diagnoser:ModelBankDiagnoser, not a"):
        CollectedBankDiagnoser.load(folder)
    state = dict(np.load(folder / "state.npz"))
    state["net.lin_w"] = state["net.lin_w"][:, :-1]
    np.savez(folder / "state.npz", **state)
    with pytest.raises(
        ValueError, match=r"state.npz: array .net.lin_w. is <f4 \(6, 99, 1\), saved as <f4 \(6, 100, 1\)"
    ):
        ModelBankDiagnoser.load(folder)


def test_registry_and_errors():
    assert isinstance(make_diagnoser("bank"), ModelBankDiagnoser)
    assert make_diagnoser("bank-collected").params["collected"] is True
    with pytest.raises(ValueError, match="horizon must be an integer >= 1, got 0"):
        ModelBankDiagnoser(horizon=0)
    with pytest.raises(ValueError, match="need 0 < a_min < a_max"):
        ModelBankDiagnoser(a_min=2.0, a_max=1.0)
    with pytest.raises(ValueError, match="unknown discrete wavelet"):
        ModelBankDiagnoser(wavelet="bogus")
    with pytest.raises(ValueError, match="level_on must be 'healthy' or 'fault-free', got 'x'"):
        ModelBankDiagnoser(level_on="x")
    with pytest.raises(ValueError, match="fit_from must be 'healthy' or 'fault-free', got 'all'"):
        ModelBankDiagnoser(fit_from="all")
    with pytest.raises(ValueError, match="restart must be true or false, got 1"):
        ModelBankDiagnoser(restart=1)
    with pytest.raises(DiagnoserError, match="must be fit"):
        run_episode(gym.make(SERIES), ModelBankDiagnoser(), [], seed=0)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"size_levels": 2}, r"size_levels .* must be a list of numbers, got 2"),
        ({"size_levels": [2, 1]}, r"size_levels .* must be finite numbers other than 0 and 1, got 1"),
        ({"size_levels": [0]}, r"other than 0 and 1, got 0"),
        ({"size_levels": ["2"]}, r"other than 0 and 1, got '2'"),
        ({"size_levels": [float("nan")]}, r"other than 0 and 1, got nan"),
        ({"size_levels": [2, 2.0]}, r"must not repeat a level, got \[2, 2.0\]"),
        ({"size_levels": [2], "collected": True}, r"need a distributed bank with band decisions, got collected=True"),
        ({"size_levels": [2], "decision": "fuzzy"}, r"need a distributed bank .* decision='fuzzy'"),
    ],
)
def test_bad_size_levels(params, message):
    with pytest.raises(ValueError, match=message):
        ModelBankDiagnoser(**params)


@pytest.mark.parametrize("keep", [-1.0, float("nan"), float("inf"), True, None, "10"])
def test_bad_keep(keep):
    with pytest.raises(ValueError, match=r"keep must be"):
        ModelBankDiagnoser(keep=keep)


def test_the_keywords_are_the_configs_fields():
    """The documented signature and the typed settings list the same keywords and defaults."""
    assert list(inspect.signature(ModelBankDiagnoser).parameters) == [f.name for f in dataclasses.fields(BankConfig)]
    assert ModelBankDiagnoser().config == BankConfig()
    assert CollectedBankDiagnoser().config == BankConfig(collected=True)


@pytest.mark.slow
@pytest.mark.parametrize("table", ["table-4.1", "table-5.1"])
def test_reproduce_tables_write_rows(table, tmp_path):
    import json

    from benchmarks.cli import main

    extra = ["--train-runs", "1", "--agents", "bank", "--out", str(tmp_path)] if table == "table-4.1" else []
    assert main(["reproduce", table, "--seeds", "1", "--json", str(tmp_path / "t.json"), *extra]) == 0
    data = json.loads((tmp_path / "t.json").read_text())
    rows = data["agents"]["bank"]["rows"] if table == "table-4.1" else data["rows"]
    assert rows[0]["mode"] == "healthy" and len(rows) == (5 if table == "table-4.1" else 14)
    if table == "table-4.1":
        assert (tmp_path / "figure-4.7.png").stat().st_size > 10_000


@pytest.mark.parametrize("which", ["bank", "collected"])
def test_predict_episode_gives_the_step_by_step_labels(which, bank, collected):
    diagnoser = bank if which == "bank" else collected
    env = gym.make(SERIES)
    cases = (
        (FaultSpec("tf1", "gain"), 3),
        (FaultSpec("tf2", "bias", onset=300, duration=200), 5),
        (FaultSpec("tf1", "bias", onset=55, duration=200, magnitude=-0.9), 7),  # before the taps fill
    )
    for spec, seed in cases:
        step = run_episode(env, diagnoser, [spec], seed, batch=False)
        batch = run_episode(env, diagnoser, [spec], seed, batch=True)
        assert (step.labels != 0).any()  # something was detected, so restarts were exercised
        np.testing.assert_array_equal(batch.labels, step.labels)


@pytest.mark.parametrize(
    ("faults", "seed", "env_kwargs"),
    [
        ([], 0, {}),
        ([FaultSpec("tf1", "bias", onset=250, duration=150)], 4, {}),
        ([FaultSpec("tf2", "gain")], 6, {}),
        # A unit within the spread: its memory restarts at the onset (on the jump of the residual
        # in the first, on the short memory's fit in the second).
        ([FaultSpec("tf2", "bias", onset=500, duration=300, magnitude=1.2)], 1, {"params_spread": 0.05}),
        ([FaultSpec("tf1", "gain", onset=500, duration=300, magnitude=0.7)], 2, {"params_spread": 0.05}),
    ],
)
def test_the_batch_labels_are_the_numpy_step_by_step_labels(bank, faults, seed, env_kwargs, monkeypatch):
    """The compiled recursions and sliced means over a whole episode at once against the
    step-by-step path on the numpy code they replaced (tests/numpy_reference.py)."""
    env = gym.make(SERIES, **env_kwargs)
    batch = run_episode(env, bank, faults, seed, batch=True)
    restarts = []
    with monkeypatch.context() as m:
        numpy_reference.numpy_paths(m)
        m.setattr(numpy_reference, "band_restart", lambda *a: restarts.append(a[-1]) or restart(*a))
        step = run_episode(env, bank, faults, seed, batch=False)
    assert (step.labels != 0).any() == bool(faults)
    assert bool(restarts) == bool(env_kwargs)  # the nominal plant's memories never restart here
    np.testing.assert_array_equal(batch.labels, step.labels)


restart = numpy_reference.band_restart


@pytest.fixture(scope="module")
def bank_without_restart():
    return ModelBankDiagnoser(restart=False).fit(SERIES)


@pytest.mark.parametrize(
    ("spec", "seed"),
    [
        (FaultSpec("tf2", "bias", onset=500, duration=300, magnitude=1.2), 1),
        (FaultSpec("tf2", "gain", onset=500, duration=300, magnitude=1.5), 2),
        (FaultSpec("tf1", "gain", onset=500, duration=300, magnitude=0.7), 2),
    ],
)
def test_a_fault_on_a_unit_within_the_spread_is_fitted_from_its_onset(bank, bank_without_restart, spec, seed):
    """A healthy unit drawn within the plant's spread leaves an offset that keeps its memory
    active before a fault's onset; fitted over both, no mode explains the blend for up to a
    memory. Restarting the memory at the change names the fault on more of its samples, with
    no alarm before it."""
    env = gym.make(SERIES, params_spread=0.05)
    c = [comp.name for comp in bank.schema.components].index(spec.component)
    right = []
    for diagnoser in (bank, bank_without_restart):
        record = run_episode(env, diagnoser, [spec], seed)
        assert not record.labels[: spec.onset].any()
        right.append(((record.labels[:, c] == record.truth[:, c]) & (record.truth[:, c] != 0)).sum())
    assert right[0] > right[1]


def test_the_bands_are_calibrated_without_restarts(bank, bank_without_restart):
    """Calibrated with bands of 0, every mode is a candidate: restarts there would move the bands."""
    for name in ("band", "band_short", "envelope", "spread_envelope", "envelope_long"):
        np.testing.assert_array_equal(
            getattr(bank.models.bands, name), getattr(bank_without_restart.models.bands, name)
        )


def test_a_missing_sample_leaves_out_only_the_predictions_that_tap_it(bank):
    env = gym.make(SERIES)
    signals = run_episode(env, bank, [], seed=0).signals
    whole, _ = bank.models.predict_all(signals)
    gap = signals.copy()
    gap[400, 0] = np.nan
    pred, _ = bank.models.predict_all(gap)
    lost = np.isnan(pred).any(axis=(0, 2))
    assert (
        np.isnan(whole[:, : bank.models.unit_lag.min()]).all() and not np.isnan(whole[:, bank.models.max_lag :]).any()
    )
    assert lost[400] or lost[401]  # the models that tap signal 0 there
    assert not lost[bank.models.max_lag : 400].any() and not lost[400 + bank.models.max_lag + 1 :].any()
    np.testing.assert_array_equal(pred[~np.isnan(pred)], whole[~np.isnan(pred)])


def test_the_taps_before_the_first_sample_are_the_plants_rest(bank):
    """SeriesPlant starts at rest: the models read their taps before the first sample as zeros,
    which is the plant's own past (the healthy residual there is noise, not a start-up
    transient), and a fault right after the warm-up shows long before 99 samples of taps fill."""
    lag = bank.models.max_lag
    assert bank.schema.starts_at_rest and lag > 90 and bank.models.layout.lead_in == lag
    signals = run_episode(gym.make(SERIES, snr_db=None), bank, [], seed=0).signals
    pred, target = bank.models.predict_all(signals, from_start=True)
    error = np.abs(target[bank.models.unit_of] - pred)[bank.models.base]  # healthy models (U, T, O)
    assert np.isfinite(error).all() and error[:, 1:lag].max() < 2 * error[:, lag : 3 * lag].max()
    assert np.isnan(bank.models.predict_all(signals)[0][:, : bank.models.unit_lag.min()]).all()  # not from the start
    record = run_episode(gym.make(SERIES), bank, [FaultSpec("tf1", "bias", onset=55, magnitude=-0.9)], seed=1)
    assert record.scores[0].detection_delay is not None and record.scores[0].detection_delay < 20, record.scores[0]


def test_explain_unknown_hides_an_unexplained_alarm_that_follows_another(fuzzy_bank):
    b = copy.deepcopy(fuzzy_bank)
    b.params["explain_unknown"] = True
    b.reset()
    e = b.decisions  # the episode's state
    unknown = len(b.units[1].modes)  # tf2's label for "detected, not isolated"
    e._t = 500
    e._onset[:], e._raised_at[:], e._onset_x[:] = [100, 110], [100, 110], [9.0, 20.0]
    e._unit_labels[:], e._isolated_for[:] = [1, unknown], [5, 0]
    assert e._unknown_consequence().tolist() == [False, True]  # tf2's alarm came after tf1's
    assert e._component_labels().tolist() == [1, 0]
    e._isolated_for[1], e._unit_labels[1] = CONFIRM, 2  # isolated long enough: shown
    assert e._component_labels().tolist() == [1, 2]
    e._onset[:], e._raised_at[:], e._unit_labels[:], e._isolated_for[:] = 100, 100, unknown, 0
    assert e._unknown_consequence().tolist() == [True, False]  # the same decision: the weaker one
    e._onset[:], e._raised_at[:] = [-1, 110], [100, 110]  # tf1's alarm ended at 400
    e._unit_labels[:], e._cleared[0] = [0, unknown], 400
    span = b.models.max_lag + b.params["window"] + b.params["wavelet_length"]
    assert e._unknown_consequence().tolist() == [False, True]  # within its recovery
    e._t = 400 + UNKNOWN_RECOVERY * span + 1
    assert e._unknown_consequence().tolist() == [False, False]  # after it
    e._t, e.config = 500, dataclasses.replace(e.config, explain_unknown=False)  # read at reset()
    assert not e._unknown_consequence().any()


def test_fit_from_fault_free_starts_the_healthy_models_from_fault_free_runs(monkeypatch):
    """The healthy models' first fit sees only the fault-free runs' rows; each fault model all its own."""
    import agents.bank.models as model_bank

    seen = {}

    def spy(net, x, y, mask, start=None, **kwargs):
        seen["start"] = start
        return model_bank.train_bank.__wrapped__(net, x, y, mask, start=start, **kwargs)

    spy.__wrapped__ = model_bank.train_bank
    monkeypatch.setattr(model_bank, "train_bank", spy)
    bank = ModelBankDiagnoser(fit_from="fault-free", trim=3.0, episodes=2).fit(SERIES)
    start, healthy = seen["start"], bank.models.base
    # SeriesPlant, 2 training runs per system state: a healthy tf1 learns from the fault-free
    # runs, tf2's faults' runs and tf1's faults' runs before their onsets (the same for tf2);
    # the first and the last are fault-free.
    share = start[healthy].mean(axis=1)
    assert np.all((share > 0.25) & (share < 0.75)), share
    assert start[np.setdiff1d(np.arange(len(start)), healthy)].all()
    scores = run_episode(gym.make(SERIES), bank, [FaultSpec("tf2", "gain")], seed=1).scores
    assert scores[1].accuracy >= 90 and not scores[0].false_positive  # and the bank still diagnoses


def test_a_size_fit_spans_at_least_the_units_horizon():
    """A residual 8 samples ahead sums 8 samples' noise: its unit's sizes are fitted over 8
    samples, not over the 5 of ``memory``; step and batch still agree."""
    bank = ModelBankDiagnoser(**BANK_SERIES_TABLES, memory=5, unit_taps={"tf2": {"horizon": 8}}, episodes=2).fit(SERIES)
    memories = bank.models.memories()
    assert sorted(memories) == [5, 8]
    np.testing.assert_array_equal(memories[8], bank.models.unit_of == 1)
    env = gym.make(SERIES)
    step = run_episode(env, bank, [FaultSpec("tf2", "gain")], seed=3, batch=False)
    batch = run_episode(env, bank, [FaultSpec("tf2", "gain")], seed=3, batch=True)
    assert step.scores[1].accuracy >= 80
    np.testing.assert_array_equal(batch.labels, step.labels)
    # A detection restarts the unit's windows, the long size-fit means of its models too
    bank.reset()
    e = bank.decisions  # the episode's state
    M, rng = len(bank.models.unit_of), np.random.default_rng(0)
    products = {k: rng.random((1, 40, M)) for k in ("ed", "dd")} | {
        "ee": rng.random((1, 40, 2)),
        "e": rng.normal(size=(1, 40, 2, bank.models.n_out)),
    }
    bank.models.windows(products, e._filters, None)
    e._restart_at[:] = [-1, 0]
    e._restart_due(0)
    (_, tf1_ed, _), (tf2, tf2_ed, tf2_dd) = e._filters["long"]  # memories 5 and 8
    np.testing.assert_array_equal(tf2, bank.models.unit_of == 1)
    assert (tf2_ed._count == 0).all() and (tf2_dd._count == 0).all() and (tf1_ed._count == 5).all()
    np.testing.assert_array_equal(e._filters["ed"]._count[0], np.where(bank.models.unit_of == 1, 0, 10))


def test_a_small_budget_still_calibrates():
    """--budget 10 gave 0 calibration runs per state: "num_envs must be in [1, inf], got 0"."""
    bank = make_diagnoser("bank", epochs=2).fit(SERIES, Budget(episodes=10))
    level = bank.models.level
    assert level.shape == (6,) and np.isfinite(level).all() and (level > 0).all()


# -- off the trained point: sizes, directions, onsets, a second fault, other units of the plant --


@pytest.mark.parametrize(
    "spec",
    [
        FaultSpec("tf1", "bias", magnitude=-0.6),
        FaultSpec("tf1", "bias", magnitude=1.6),
        FaultSpec("tf2", "bias", magnitude=-2.4),
        FaultSpec("tf1", "gain", magnitude=0.6),
        FaultSpec("tf2", "gain", magnitude=0.75),
        FaultSpec("tf2", "gain", magnitude=1.8),
    ],
)
def test_sizes_and_directions_off_the_trained_one(bank, spec):
    record = run_episode(gym.make(SERIES), bank, [spec], seed=6)
    c = bank.schema.component_names.index(spec.component)
    assert record.scores[c].accuracy >= 85, (spec, record.scores[c])
    assert not record.scores[1 - c].false_positive


@pytest.fixture(scope="module")
def bank_k10():
    return ModelBankDiagnoser().fit(EnvMaker(SERIES, decision_interval=10))


@pytest.mark.parametrize("onset", [400, 401, 404, 409])
def test_an_onset_anywhere_on_the_decision_grid(bank_k10, onset):
    """Decisions every 10 samples: whichever sample the fault begins on, it is found and named."""
    env = gym.make(SERIES, decision_interval=10)
    for spec in (
        FaultSpec("tf1", "bias", onset=onset, magnitude=-0.8),
        FaultSpec("tf2", "gain", onset=onset, magnitude=1.5),
    ):
        record = run_episode(env, bank_k10, [spec], seed=2)
        c = bank_k10.schema.component_names.index(spec.component)
        assert record.scores[c].accuracy >= 85 and record.scores[c].detection_delay is not None, (
            spec,
            record.scores[c],
        )


def test_a_second_fault_on_the_other_component_shows_while_the_first_is_on(bank):
    faults = [
        FaultSpec("tf1", "bias", onset=300, duration=500, magnitude=0.8),
        FaultSpec("tf2", "gain", onset=500, duration=400, magnitude=0.7),
    ]
    record = run_episode(gym.make(SERIES), bank, faults, seed=3)
    assert record.scores[0].accuracy >= 85 and record.scores[1].accuracy >= 80, record.scores


@pytest.mark.parametrize("kwargs", [{"params_spread": 0.05}, {"snr_db": 50.0}])
def test_healthy_units_of_the_plant_and_a_noisier_env_raise_no_alarm(bank, kwargs):
    """Units of the plant within its 5% tolerance and 10 dB more noise are healthy (the bands and
    the noise estimate); a fault still shows under both."""
    env = gym.make(SERIES, **kwargs)
    for seed in range(4):
        assert not any(s.false_positive for s in run_episode(env, bank, [], seed=seed).scores), (kwargs, seed)
    record = run_episode(env, bank, [FaultSpec("tf2", "bias", magnitude=1.2)], seed=9)
    assert record.scores[1].accuracy >= 75  # named later: another unit's own gain blurs a bias


# -- fault models at more sizes than the default (size_levels) --


@pytest.fixture(scope="module")
def levelled():
    return ModelBankDiagnoser(size_levels=[-1, 2.5]).fit(SERIES)


def test_size_levels_add_a_model_per_mode_and_size_the_range_allows(levelled):
    m, schema = levelled.models, levelled.schema
    expected = []
    for c in schema.components:
        expected += [f"{c.name}.healthy", *(f"{c.name}.{f.name}" for f in c.faults)]
        for f in c.faults:
            for k in (-1, 2.5):
                size = f.neutral + k * (f.default - f.neutral)
                if f.low <= size <= f.high:
                    expected.append(f"{c.name}.{f.name}@{size:g}")
    assert [m.model_name(i) for i in range(len(m.unit_of))] == expected
    assert len(expected) > 6  # more than one model per mode
    assert m.label_of.tolist() == [
        schema.components[u].mode_index(name.split(".")[1].split("@")[0])
        for u, name in zip(m.unit_of, expected, strict=True)
    ]
    run_episode(
        gym.make(SERIES), levelled, [FaultSpec("tf1", "bias", magnitude=-0.9, onset=400, duration=600)], 2, batch=False
    )
    assert "tf1: bias (energy" in levelled.explain() and "bias@-0.4 size" in levelled.explain()  # every model's fit


@pytest.mark.parametrize(
    "spec",
    [
        FaultSpec("tf1", "bias", magnitude=-0.9),
        FaultSpec("tf1", "gain", magnitude=2.0),
        FaultSpec("tf2", "bias", magnitude=2.5),
        FaultSpec("tf2", "gain", magnitude=0.7),
    ],
)
def test_a_levelled_bank_labels_the_mode_never_a_model(levelled, spec):
    """Labels are the component's modes (or unknown), whichever of a mode's models fits."""
    env = gym.make(SERIES)
    record = run_episode(env, levelled, [spec], seed=8, batch=True)
    c = levelled.schema.component_names.index(spec.component)
    assert record.labels.max() <= levelled.schema.components[c].unknown
    assert record.scores[c].accuracy >= 85, (spec, record.scores[c])
    assert not record.scores[1 - c].false_positive
    np.testing.assert_array_equal(run_episode(env, levelled, [spec], seed=8, batch=False).labels, record.labels)


def test_a_levelled_bank_saves_and_loads(levelled, tmp_path):
    loaded = ModelBankDiagnoser.load(levelled.save(tmp_path / "bank"))
    assert loaded.params["size_levels"] == (-1.0, 2.5)
    env = gym.make(SERIES)
    spec = [FaultSpec("tf1", "bias", magnitude=-0.9)]
    np.testing.assert_array_equal(
        run_episode(env, levelled, spec, seed=3).labels, run_episode(env, loaded, spec, seed=3).labels
    )


def test_the_training_truth_of_a_models_episodes_is_its_place():
    from agents.bank.models import _relabelled

    modes = np.array([[[0, 0], [2, 0], [2, 1]], [[0, 0], [0, 2], [0, 2]]])  # (E=2, T=3, C=2)
    out = _relabelled(modes, [(0, 2, 5), None])
    assert out.tolist() == [[[0, 0], [5, 0], [5, 1]], [[0, 0], [0, 2], [0, 2]]]
    assert modes[0, 1, 0] == 2  # the truth itself is left as it was
    assert _relabelled(modes, [None, None]) is modes
