"""Self-sensing on AMB-v0: the rotor position from the coils' flux against the sensor, healthy
and faulty, nominal and another unit of the plant; its block invariance and its errors."""

import gymnasium as gym
import numpy as np
import pytest

from agents import EnvMaker, make_diagnoser
from agents.common.rollout import collect
from agents.common.self_sensing import SIGNAL, FluxPosition, self_sensing_schema, warmup_window
from fdd_envs import FaultSpec, schema_of

ENV = "fdd_envs/AMB-v0"
START, STOP, ONSET = 2000, 3000, 6000  # pattern recognition's window (the bank's starts at 0); an onset
UM = 1e-6


@pytest.fixture(scope="module")
def schema():
    env = gym.make(ENV, disable_env_checker=True)
    try:
        return schema_of(env)
    finally:
        env.close()


def _runs(scenarios, spread=0.0, seed=40):
    maker = EnvMaker(ENV, params_spread=spread) if spread else EnvMaker(ENV)
    return collect(maker, list(range(seed, seed + len(scenarios))), scenarios).signals


def _window_means(error, at):
    return np.array([error[t - 20 : t + 20].mean() for t in at])


@pytest.mark.parametrize("spread", [0.0, 0.05])
def test_a_healthy_rotor_is_where_the_sensor_reads_it(schema, spread):
    """Fitted over 10 ms of the lift-off's settling, the flux position stays within two microns
    of the sensor to the episode's end (0.12 s later), for the nominal plant and units drawn
    within 5% (mass, gap, pole area, resistance: the fit finds each unit's own)."""
    signals = _runs([[], [], []], spread)
    x = FluxPosition(schema, START, STOP).episode(signals)
    assert x.shape == (*signals.shape[:2], signals.shape[2] + 1)
    np.testing.assert_array_equal(x[:, :STOP, -1], signals[:, :STOP, 0])  # the sensor itself before
    for run in x:
        error = run[:, 0] - run[:, -1]
        assert np.abs(_window_means(error, [3500, 6000, 10000, 14900])).max() < 2 * UM
        assert np.diff(error[STOP:]).std() / np.sqrt(2) < 0.3 * UM  # the noise of one sample


def test_a_sensor_fault_is_the_sensor_against_the_flux(schema):
    """A bias leaves its size, flat, through the loop's transient; a gain leaves ``(g - 1)`` times
    the distance the transducer reads (``x + z``, z its zero, 0.25 mm), which moves with the rotor
    while the loop settles it off the centre."""
    bias, gain, z = -40 * UM, 1.3, 0.25e-3
    on = {"onset": ONSET, "duration": 4000}
    signals = _runs(
        [[FaultSpec("sensor", "bias", magnitude=bias, **on)], [FaultSpec("sensor", "gain", magnitude=gain, **on)]]
    )
    x = FluxPosition(schema, START, STOP).episode(signals)
    at = [ONSET + 40, ONSET + 300, ONSET + 1000, ONSET + 3900]
    np.testing.assert_allclose(_window_means(x[0, :, 0] - x[0, :, -1], at), bias, atol=1 * UM)
    rotor = x[1, :, -1]
    expected = (gain - 1) * (np.array([rotor[t - 20 : t + 20].mean() for t in at]) + z)
    np.testing.assert_allclose(_window_means(x[1, :, 0] - rotor, at), expected, atol=1.5 * UM)
    assert np.ptp(expected) > 10 * UM  # the transient that a bias does not have
    np.testing.assert_allclose(_window_means(x[1, :, 0] - rotor, [12000]), 0.0, atol=2 * UM)  # healthy again


def test_a_noisy_current_does_not_bias_the_fit(schema):
    """At 55 dB the current sensor's noise, which the current loop feeds into the voltage too, is
    in the fit's target, not its regressors, so it hardly biases the fit: over the warm-up before
    the noise window, each coil's resistance comes out within 0.5% of the plant's (1 ohm) and the
    two coils' within 0.2% on average over six runs (with the current as a regressor the upper
    coil's came out 0.2-0.65% high in each of them), and the flux position stays within 4 um of the
    sensor to the episode's end (it drifted 2-6 um, one way)."""
    signals = collect(EnvMaker(ENV, snr_db=55.0), list(range(70, 76)), [[]] * 6).signals
    fits = []
    for run in signals:
        stream = FluxPosition(schema, 0, STOP).stream()
        x = stream.push(run)
        fits.append([c.resistance for c in stream.coils])
        assert np.abs(_window_means(x[:, 0] - x[:, -1], [6000, 10000, 14900])).max() < 4 * UM
    np.testing.assert_allclose(fits, 1.0, rtol=5e-3)
    np.testing.assert_allclose(np.mean(fits, axis=0), 1.0, rtol=2e-3)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_estimate_does_not_depend_on_the_blocks(schema, seed):
    signals = _runs([[FaultSpec("sensor", "gain", magnitude=0.8, onset=ONSET, duration=2000)]], seed=50 + seed)[0]
    sensing = FluxPosition(schema, START, STOP)
    whole = sensing.episode(signals)
    stream, parts, t = sensing.stream(), [], 0
    rng = np.random.default_rng(seed)
    while t < len(signals):
        n = int(rng.integers(1, 1500))
        parts.append(stream.push(signals[t : t + n]))
        t += n
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_a_window_with_a_missing_sample_gives_no_estimate(schema):
    """A plant that failed in the fit's window (its signals NaN from then on) has no estimate after it."""
    signals = _runs([[]], seed=60)[0]
    signals[2500:] = np.nan
    x = FluxPosition(schema, START, STOP).episode(signals)
    np.testing.assert_array_equal(x[:2500, -1], signals[:2500, 0])
    assert np.isnan(x[STOP:, -1]).all()


def test_a_coil_without_current_in_the_window_gives_no_estimate(schema):
    """A coil that carries no current over the fit tells no gap: NaN from the window's end, no
    division by its zero fit (a warning is an error here)."""
    signals = _runs([[]], seed=61)[0]
    signals[:, schema.signal_names.index("i1")] = 0.0
    x = FluxPosition(schema, START, STOP).episode(signals)
    np.testing.assert_array_equal(x[:STOP, -1], signals[:STOP, 0])
    assert np.isnan(x[STOP:, -1]).all()


def test_the_schema_gives_the_sensor_the_estimate_alone(schema):
    sensed = self_sensing_schema(schema)
    assert sensed.signal_names == (*schema.signal_names, SIGNAL)
    assert sensed.component("sensor").inputs == (SIGNAL,)
    assert [c.inputs for c in sensed.components[1:]] == [c.inputs for c in schema.components[1:]]


def test_bad_self_sensing_settings_are_refused(schema):
    series = gym.make("fdd_envs/SeriesPlant-v0", disable_env_checker=True)
    try:
        with pytest.raises(ValueError, match="self_sensing needs a magnetic bearing's signals"):
            self_sensing_schema(schema_of(series))
    finally:
        series.close()
    with pytest.raises(ValueError, match="at least 3 samples"):
        FluxPosition(schema, 100, 101)
    with pytest.raises(ValueError, match="self_sensing works with decision 'band'"):
        make_diagnoser("bank", self_sensing=1000, decision="fuzzy")
    with pytest.raises(ValueError, match="self_sensing must be"):
        make_diagnoser("bank", self_sensing=-1)
    for agent in ("bank", "pattern"):
        with pytest.raises(ValueError, match=r"self_sensing must be 0 \(off\) or an integer >= 10 \(samples\), got 2"):
            make_diagnoser(agent, self_sensing=2)
    with pytest.raises(ValueError, match="not bank-collected"):
        make_diagnoser("bank-collected", self_sensing=1000)
    with pytest.raises(ValueError, match="must end within the warm-up"):
        warmup_window(5000, 1000, quiet=-1)
    env = EnvMaker(ENV, decision_interval=10)
    with pytest.raises(ValueError, match="warm-up samples before the last"):
        make_diagnoser("bank", self_sensing=4000, unit_taps={"sensor": {"in_taps": 1}}).fit(env)
