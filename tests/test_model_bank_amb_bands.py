"""The fault model bank on AMB-v0 with its suite settings (size-band decisions): partial
amplifier failures against the healthy spread of the amplifiers, sensor faults the loop holds
the rotor against, a second fault during a first, and an amplifier at its rails."""

import gymnasium as gym
import numpy as np
import pytest

from agents import EnvMaker, make_diagnoser
from agents.bank.bands import residuals
from agents.common.rollout import collect
from agents.presets import preset
from benchmarks.runner import run_episode
from fdd_envs import FaultSpec

ENV = "fdd_envs/AMB-v0"
KW = {"decision_interval": 10}
ONSET, T = 6000, 15000  # samples of the default episode


@pytest.fixture(scope="module")
def bank():
    return make_diagnoser("bank", **{**preset("bank", "AMB"), "band_episodes": 8}).fit(EnvMaker(ENV, **KW))


def _labels(bank, faults, seed, **kwargs):
    env = gym.make(ENV, disable_env_checker=True, **KW, **kwargs)
    try:
        record = run_episode(env, bank, faults, seed=seed)
    finally:
        env.close()
    return record.labels[: record.length]


def _share(labels, component, label, since=ONSET + 500):
    return float((labels[since:, component] == label).mean())


@pytest.mark.parametrize("size", [0.45, 0.8])
def test_a_partial_amplifier_failure_is_a_failure(bank, size):
    """Trained on a total failure; half the loop gain lost is the same fault, not healthy, while
    the amplifiers of healthy units within the spread (whose gain mismatch the current loop
    amplifies as much) stay healthy."""
    pa1 = bank.schema.component_names.index("pa1")
    labels = _labels(bank, [FaultSpec("pa1", "failure", magnitude=size, onset=ONSET, duration=T - ONSET)], seed=11)
    assert _share(labels, pa1, 1) > 0.9
    assert not labels[:ONSET].any()


@pytest.mark.parametrize("seed", [21, 22])
def test_healthy_units_within_the_spread_raise_no_alarm(bank, seed):
    labels = _labels(bank, [], seed=seed, params_spread=0.03)
    assert not labels.any()


@pytest.mark.parametrize("magnitude", [40e-6, -30e-6])
def test_a_sensor_bias_is_a_sensor_bias_after_the_loop_settles(bank, magnitude):
    """The loop holds the rotor off its rest position; against the position the coils' flux gives
    (self-sensing) the sensor still reads the bias, a constant, and no other component is at fault."""
    labels = _labels(bank, [FaultSpec("sensor", "bias", magnitude=magnitude, onset=ONSET, duration=T - ONSET)], seed=12)
    assert _share(labels, 0, 2, since=ONSET + 2000) > 0.8
    assert not labels[ONSET + 2000 :, 1:].any()


def _gain_labels(bank, gain):
    fault = FaultSpec("sensor", "gain", magnitude=gain, onset=ONSET + 37, duration=T - ONSET - 37)
    return _labels(bank, [fault], seed=15)


@pytest.mark.parametrize("gain", [0.8, 1.45])
def test_a_sensor_gain_either_way_is_a_gain(bank, gain):
    """A gain moves the rotor as a bias would once settled, but over the loop's transient the
    error against the flux position follows the distance the transducer reads (a bias stays
    flat); below one it is the physics of a partial loss of the signal, named by the trained
    size it is nearest (a loss of 20% is a gain of 0.8, not a malfunction): through the
    transient and the settling after it (2.5 ms); the sensor faulty to the fault's end."""
    labels = _gain_labels(bank, gain)
    assert _share(labels[: ONSET + 2537], 0, 3, since=ONSET + 537) > 0.8
    assert not labels[:ONSET, 0].any()
    assert (labels[ONSET + 537 :, 0] != 0).all()


@pytest.mark.xfail(
    strict=True,
    reason="once the transient has left the fits' memory a settled gain and a bias leave the same, but for "
    "the flux position's error, which a gain model above 1 scales: a long gain of 1.45 is named a bias "
    "from about 3000-5000 samples after its onset on",
)
def test_a_long_sensor_gain_above_one_stays_a_gain_after_the_loop_settles(bank):
    assert _share(_gain_labels(bank, 1.45), 0, 3, since=ONSET + 537) > 0.8


def test_a_bank_fitted_with_self_sensing_refuses_the_fuzzy_decisions(bank):
    """Its layout reads the estimate, which only the band decisions stream."""
    saved = dict(bank.params)
    bank.params.update(decision="fuzzy", size_levels=(), baseline_units=(), unexplaining_units=(), self_sensing=0)
    try:
        with pytest.raises(ValueError, match="fitted with self_sensing, which works with decision 'band' only"):
            bank.reset()
    finally:
        bank.params.clear()
        bank.params.update(saved)
    bank.reset()


def test_predict_episode_gives_the_step_by_step_labels_with_self_sensing(bank):
    """The flux position is fitted and summed sample by sample in both paths (any cut into
    blocks: tests/test_self_sensing.py), under a sensor fault that the estimate shows."""
    env = gym.make(ENV, disable_env_checker=True, **KW)
    try:
        fault = [FaultSpec("sensor", "gain", magnitude=1.3, onset=ONSET + 3, duration=2000)]
        step = run_episode(env, bank, fault, seed=16, batch=False)
        batch = run_episode(env, bank, fault, seed=16, batch=True)
    finally:
        env.close()
    assert (step.labels[:, 0] != 0).any()
    np.testing.assert_array_equal(batch.labels, step.labels)


def test_a_second_fault_shows_while_the_first_is_on(bank):
    """An amplifier bias, then a coil opening on the other side: both are labelled."""
    faults = [
        FaultSpec("pa1", "bias", magnitude=0.5, onset=ONSET, duration=T - ONSET),
        FaultSpec("act2", "open_circuit", magnitude=0.7, onset=ONSET + 3000, duration=T - ONSET - 3000),
    ]
    labels = _labels(bank, faults, seed=13)
    names = bank.schema.component_names
    assert _share(labels, names.index("pa1"), 2) > 0.8
    assert _share(labels, names.index("act2"), 1, since=ONSET + 3500) > 0.8


@pytest.mark.parametrize("size", [0.15, 0.25])
def test_a_coil_short_off_its_trained_size_is_a_short(bank, size):
    """Inductance and force go with the square of the turns left, so the model trained at 20%
    does not scale to 25% (its fit leaves the residual unexplained: unknown); the model of the
    same mode at 40% (``size_levels``) explains it."""
    act1 = bank.schema.component_names.index("act1")
    labels = _labels(
        bank, [FaultSpec("act1", "short_circuit", magnitude=size, onset=ONSET, duration=T - ONSET)], seed=14
    )
    assert _share(labels, act1, 2) > 0.8
    assert not labels[:ONSET].any()


def test_an_amplifier_at_its_rails_leaves_no_residual(bank):
    """A clipped output at its rail (an amplifier's +-v_bus) is void in every model's residual:
    its model meets a limit it was not made for, healthy or not. By hand on the layout, then on
    a pa2 bias's onset, where the amplifier's current loop drives it to the rail."""
    layout = bank.models.layout
    pa1, sensor = [u.name for u in layout.units].index("pa1"), 0
    targets = np.zeros((len(layout.units), 4, layout.n_out))
    targets[pa1, :, 0] = [1.0, -0.995, 0.98, 0.5]  # full scale 1: the rail within 1%
    targets[sensor, :, 0] = 1.0  # the position sensor is not clipped
    rail = layout.at_rail(targets)
    assert rail[pa1, :, 0].tolist() == [True, True, False, False] and not rail[sensor].any()
    runs = collect(EnvMaker(ENV, **KW), [7], [[FaultSpec("pa2", "bias", onset=ONSET, magnitude=0.5)]])
    pred, target = bank.models.predict_all(bank.models.sensed(runs.signals[0]))
    r = residuals(bank.models, pred, target)
    pa2 = [u.name for u in layout.units].index("pa2")
    at = layout.at_rail(target)[pa2, :, 0]
    own = bank.models.unit_of == pa2
    assert 0 < at.sum() < 200 and at[ONSET : ONSET + 200].any()
    assert (r[own][:, at] == 0).all() and (np.abs(r[own][:, ~at]) > 0).mean() > 0.9
