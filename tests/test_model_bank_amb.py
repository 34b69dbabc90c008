"""The fault model bank on AMB-v0 with the tables' settings: amplifier faults, unknown inputs,
the batch path against the step-by-step one, and the settings' errors."""

import gymnasium as gym
import numpy as np
import numpy_reference
import pytest

from agents import EnvMaker
from agents.bank import ModelBankDiagnoser
from benchmarks.reproduce.table_5_1 import AMB_PARAMS, ENV, ENV_KWARGS, env_kwargs
from benchmarks.runner import evaluate, run_episode
from fdd_envs import FaultSpec

CENTRE = env_kwargs("centre")  # the transducer zeroed at the centre, where the tests below were set
SHORT = {"episode_length": 8000, "fault_onset": 6000, "fault_duration": 1500}  # samples
FIRST_TWO = 2 * ENV_KWARGS["decision_interval"]  # a delay within the first two decisions after the onset


@pytest.fixture(scope="module")
def amb_bank():
    return ModelBankDiagnoser(**AMB_PARAMS).fit(EnvMaker(ENV, **CENTRE))


def test_amplifier_faults_are_isolated_without_false_positives(amb_bank):
    schema = amb_bank.schema
    scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states if c in ("pa1", "pa2"))]
    records = evaluate(ENV, amb_bank, scenarios, seeds=[7], env_kwargs=CENTRE)
    assert not any(s.false_positive for s in records[0][0].scores)
    for (spec,), (record,) in zip(scenarios[1:], records[1:], strict=True):
        score = record.scores[schema.component_names.index(spec.component)]
        assert score.detection_delay < FIRST_TWO and score.accuracy >= 95, (spec, score)
        c = schema.component_names.index(spec.component)
        end = np.flatnonzero(record.truth[: record.length, c])[-1]
        assert not record.labels[end + 100 : record.length, c].any(), spec  # cleared after its end (if it ran on)
        assert not any(s.false_positive for s in record.scores), spec


def test_explain_away_clears_alarms_caused_by_another_unit(amb_bank):
    env = gym.make(ENV, disable_env_checker=True, **CENTRE)
    spec = [FaultSpec("sensor", "bias")]  # its transient reaches the coils through x_m
    with_it = run_episode(env, amb_bank, spec, seed=1)
    amb_bank.params.update(explain_away=None, explain_unknown=False)
    try:
        without = run_episode(env, amb_bank, spec, seed=1)
    finally:
        amb_bank.params.update(explain_away=AMB_PARAMS["explain_away"], explain_unknown=True)
    coils = [amb_bank.schema.component_names.index(c) for c in ("act1", "act2")]
    assert any(without.scores[c].false_positive for c in coils)
    assert not any(with_it.scores[c].false_positive for c in coils)
    assert with_it.scores[0].detection_delay is not None  # the sensor's own alarm stays


@pytest.mark.parametrize(
    "fault", [FaultSpec("pa1", "bias"), FaultSpec("act1", "short_circuit"), FaultSpec("sensor", "bias")]
)
def test_predict_episode_gives_the_step_by_step_labels_on_amb(amb_bank, fault):
    env = gym.make(ENV, disable_env_checker=True, **CENTRE, **SHORT)
    step = run_episode(env, amb_bank, [fault], seed=2, batch=False)
    batch = run_episode(env, amb_bank, [fault], seed=2, batch=True)
    assert (step.labels != 0).any()
    np.testing.assert_array_equal(batch.labels, step.labels)


@pytest.mark.parametrize(
    ("faults", "seed"),
    [([], 4), ([FaultSpec("pa2", "gain")], 5), ([FaultSpec("sensor", "bias"), FaultSpec("act2", "open_circuit")], 6)],
)
def test_the_batch_labels_are_the_numpy_step_by_step_labels_on_amb(amb_bank, faults, seed, monkeypatch):
    """The compiled recursions and sliced means over a whole episode at once against the
    step-by-step path on the numpy code they replaced (tests/numpy_reference.py)."""
    env = gym.make(ENV, disable_env_checker=True, **CENTRE, **SHORT)
    batch = run_episode(env, amb_bank, faults, seed=seed, batch=True)
    with monkeypatch.context() as m:
        numpy_reference.numpy_paths(m)
        step = run_episode(env, amb_bank, faults, seed=seed, batch=False)
    assert (step.labels != 0).any() == bool(faults)
    np.testing.assert_array_equal(batch.labels, step.labels)


def test_unit_settings_errors(amb_bank):
    with pytest.raises(ValueError, match=r"unit_taps names units \['pa3'\]"):
        ModelBankDiagnoser(unit_taps={"pa3": {"in_taps": 1}}).fit(EnvMaker(ENV, **SHORT), None)
    with pytest.raises(ValueError, match=r"unit_taps\['pa1'\] takes integers >= 0"):
        ModelBankDiagnoser(unit_taps={"pa1": {"lags": 1}}).fit(EnvMaker(ENV, **SHORT), None)
    with pytest.raises(ValueError, match="explain_away must be None or a ratio >= 1, got 0.5"):
        ModelBankDiagnoser(explain_away=0.5)
    assert amb_bank.models.lags[1] == ([0], [])  # the amplifier: static
    assert amb_bank.models.unit_lag.tolist() == [19, 0, 0, 59, 59]  # oldest tap per unit


def test_a_sensor_bias_is_told_by_its_onset(amb_bank):
    """The loop hides a sensor bias within a few samples (x_m back at the reference, the
    time-delay model fits again): only the onset's jump tells it, then the label holds."""
    env = gym.make(ENV, disable_env_checker=True, **CENTRE)
    record = run_episode(env, amb_bank, [FaultSpec("sensor", "bias")], seed=3)
    score = record.scores[0]
    assert score.isolation_delay < FIRST_TWO and score.accuracy >= 90, score
    assert record.labels[10100:, 0].max() == 0  # the reverse jump at its end clears it
    off = amb_bank.params["onset_signatures"] = False
    try:
        assert run_episode(env, amb_bank, [FaultSpec("sensor", "bias")], seed=3).scores[0].accuracy < 10
    finally:
        amb_bank.params["onset_signatures"] = not off


def test_a_noisier_env_scales_the_noise_unit(amb_bank):
    """Trained at SNR 80, run at 55 (the dissertation's table 5.2): with ``adapt_noise`` the episode's
    own noise before the warm-up's end sets the noise unit, so nothing is flagged fault-free."""
    env = gym.make(ENV, disable_env_checker=True, snr_db=55.0, **CENTRE)
    assert not any(s.false_positive for s in run_episode(env, amb_bank, [], seed=4).scores)
    faulty = run_episode(env, amb_bank, [FaultSpec("pa2", "bias")], seed=4)
    assert faulty.scores[2].accuracy >= 90 and not any(s.false_positive for s in faulty.scores)
    assert (amb_bank.decisions._noise_scale > 5).all()  # ~18x the calibration noise (25 dB)
    amb_bank.params["adapt_noise"] = 0
    try:
        flagged = run_episode(env, amb_bank, [], seed=4)
    finally:
        amb_bank.params["adapt_noise"] = AMB_PARAMS["adapt_noise"]
    assert any(s.false_positive for s in flagged.scores)


def test_predict_episode_gives_the_step_by_step_labels_in_a_noisier_env(amb_bank):
    env = gym.make(ENV, disable_env_checker=True, snr_db=55.0, **CENTRE, **SHORT)
    step = run_episode(env, amb_bank, [FaultSpec("act2", "open_circuit")], seed=5, batch=False)
    batch = run_episode(env, amb_bank, [FaultSpec("act2", "open_circuit")], seed=5, batch=True)
    assert (step.labels != 0).any()
    np.testing.assert_array_equal(batch.labels, step.labels)


@pytest.fixture(scope="module")
def rest_bank():
    return ModelBankDiagnoser(**AMB_PARAMS).fit(EnvMaker(ENV, **ENV_KWARGS))


def test_sensor_faults_with_the_seeds_sensor_zero_are_isolated(rest_bank):
    """With the position read from the rest position (the dissertation's d(k)), a sensor gain and a
    lost signal move the rotor, and the bank isolates all three sensor faults; the bias stays
    a bias (its onset fits the bias and not the gain's larger jump), where the dissertation took it
    for a gain."""
    kwargs, bank = env_kwargs("rest"), rest_bank
    scenarios = [[], *([FaultSpec("sensor", m)] for m in ("malfunction", "bias", "gain"))]
    records = evaluate(ENV, bank, scenarios, seeds=[3], env_kwargs=kwargs)
    assert not any(s.false_positive for s in records[0][0].scores)
    for (spec,), (record,) in zip(scenarios[1:], records[1:], strict=True):
        sensor = record.scores[0]
        assert sensor.detection_delay < FIRST_TWO and sensor.accuracy >= 90, (spec, sensor)
        assert not any(s.false_positive for s in record.scores), spec


def test_explain_unknown_hides_the_echo_of_a_coil_short(amb_bank):
    """A coil short moves the rotor, and the other coil's model (never trained on that) no
    longer fits: an alarm none of its models explains, raised after the short's, is the
    short's echo and is reported healthy; the short's own alarm and label stay. (With the
    dissertation's sensor zero the other coil's models fit there: no echo in 10 seeds.)"""
    env = gym.make(ENV, disable_env_checker=True, **CENTRE)
    spec = [FaultSpec("act1", "short_circuit")]
    act1, act2 = (amb_bank.schema.component_names.index(c) for c in ("act1", "act2"))
    amb_bank.params["explain_unknown"] = False
    try:
        without = [run_episode(env, amb_bank, spec, seed) for seed in (0, 1)]
    finally:
        amb_bank.params["explain_unknown"] = True
    with_it = [run_episode(env, amb_bank, spec, seed) for seed in (0, 1)]
    assert all(r.scores[act2].false_positive for r in without)
    assert not any(s.false_positive for r in with_it for s in r.scores)
    for r, w in zip(with_it, without, strict=True):
        assert r.scores[act1].accuracy == w.scores[act1].accuracy >= 90
        assert r.scores[act1].detection_delay == w.scores[act1].detection_delay


def test_table_env_settings_by_sensor_origin():
    assert env_kwargs("rest") == env_kwargs() == ENV_KWARGS  # the env's default zero
    assert env_kwargs("centre") == {**ENV_KWARGS, "params": {"sensor_zero": 0.0}}
    with pytest.raises(ValueError, match="sensor_origin must be one of"):
        env_kwargs("top")
