"""Self-sensing on AMB-v0: the rotor position from the coils' flux against the sensor, healthy
and faulty, nominal and another unit of the plant; its block invariance and its errors."""

import gymnasium as gym
import numpy as np
import pytest

from agents import EnvMaker, make_diagnoser
from agents.common.rollout import collect
from agents.common.self_sensing import (
    AGREE,
    DISAGREE,
    SIGNAL,
    VOTE_SAMPLES,
    FluxPosition,
    self_sensing_schema,
    vote,
    warmup_window,
)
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


@pytest.mark.parametrize(
    ("mode", "size"), [("open_circuit", 0.7), ("short_circuit", 0.25)]
)  # the upper coil's whole loss lands
@pytest.mark.parametrize("coil", ["act1", "act2"])
def test_a_coils_fault_is_not_the_sensors_during_it_or_after_it(schema, coil, mode, size):
    """A coil's fault moves its own flux position, for good (its summed flux keeps the offset),
    but the other coil and the sensor still agree: the estimate is that coil, within a few microns
    of the healthy sensor during the fault (once the vote's mean has passed its onset) and to the
    episode's end after it, where the two coils' mean is tens of microns off."""
    fault = FaultSpec(coil, mode, magnitude=size, onset=ONSET, duration=1500)
    run = _runs([[fault]], seed=45)[0]
    x = FluxPosition(schema, START, STOP).episode(run)
    at = [ONSET + 300, ONSET + 1400, ONSET + 2000, 10000, 14900]
    assert np.abs(_window_means(x[:, 0] - x[:, -1], at)).max() < 2 * UM
    healthy_coil = 1 if coil == "act1" else 0  # vote's columns: upper coil, lower coil
    stream = FluxPosition(schema, START, STOP).stream()
    stream.push(run[:ONSET])
    coils = _coil_positions(stream, run[ONSET:])
    assert np.abs(coils[1500:, 0] - coils[1500:, 1]).mean() > 20 * UM  # the faulty coil stays off
    np.testing.assert_allclose(x[ONSET + 1500 :, -1], coils[1500:, healthy_coil], atol=1e-12)


def _coil_positions(stream, rows):
    """Each coil's own position over ``rows``, from a fitted stream's state (which it advances)."""
    sel, out = rows[:, stream.sensing.columns], []
    for k, (coil, sign) in enumerate(zip(stream.coils, (1.0, -1.0), strict=True)):
        psi = stream.flux[k] + np.cumsum((sel[:, 3 + k] - coil.resistance * sel[:, 1 + k]) * stream.sensing.dt)
        out.append(sign * (coil.gap - coil.magnet * sel[:, 1 + k] / psi))
    return np.clip(np.stack(out, axis=1), -4 * stream.sensing.scale, 4 * stream.sensing.scale)


def test_a_sensor_bias_shows_while_a_coil_is_faulty(schema):
    """Two faults: the sensor against the healthy coil still holds the sensor's bias."""
    bias = 40 * UM
    faults = [FaultSpec("act2", "open_circuit", onset=ONSET, duration=6000),
              FaultSpec("sensor", "bias", magnitude=bias, onset=ONSET + 2000, duration=2000)]  # fmt: skip
    x = FluxPosition(schema, START, STOP).episode(_runs([faults], seed=46)[0])
    np.testing.assert_allclose(_window_means(x[:, 0] - x[:, -1], [ONSET + 2300, ONSET + 3900]), bias, atol=2 * UM)
    assert np.abs(_window_means(x[:, 0] - x[:, -1], [ONSET + 1000, ONSET + 4500])).max() < 2 * UM


def test_the_vote_keeps_the_coil_that_agrees_with_the_sensor():
    """Per sample (after the means' history): coils together -> their mean; apart, one with the
    sensor -> that one, and the other off; apart and neither with the sensor -> the mean, or the
    coil not found off before; together again -> the mean; NaN -> no vote."""
    n, scale = VOTE_SAMPLES + 5, 1.0
    far, near = 2 * DISAGREE, AGREE / 2
    cases = {  # (upper, lower, sensor, off before) -> (expected, off after)
        (0.1, 0.1 + DISAGREE / 2, 0.1, -1): (0.1 + DISAGREE / 4, -1),
        (0.1, 0.1 + far, 0.1 + near, -1): (0.1, 1),
        (0.1 + far, 0.1, 0.1 - near, -1): (0.1, 0),
        (0.1, 0.1 + far, 0.1 + far / 2, -1): (0.1 + far / 2, -1),  # a sensor fault: no coil found off
        (0.1, 0.1 + far, 0.1 + far / 2, 1): (0.1, 1),  # ... after the lower one was
        (0.1, 0.1 + DISAGREE / 2, 0.1 + far, 1): (0.1 + DISAGREE / 4, -1),  # the coils agree again
        (0.1, np.nan, 0.1, -1): (np.nan, -1),
    }
    for (a, b, m, off), (expected, after) in cases.items():
        out, off_after = vote(np.tile([a, b], (n, 1)), np.full(n, m), scale, off)
        assert out.shape == (n - VOTE_SAMPLES + 1,) and off_after == after, (a, b, m, off)
        np.testing.assert_allclose(out, expected, err_msg=str((a, b, m, off)))


def test_the_vote_holds_a_coil_off_until_the_coils_agree_again():
    """One block: the coils agree (the mean), the lower drifts off while the sensor stays with the
    upper (the upper kept), the sensor then moves to read what the lower reads (still the upper:
    a coil found off stays off), a NaN (no vote, the state holds), the coils agree again (the mean)."""
    far, w = 2 * DISAGREE, VOTE_SAMPLES
    segments = [((0.1, 0.1, 0.1), 3 * w), ((0.1, 0.1 + far, 0.1), 3 * w), ((0.1, 0.1 + far, 0.1 + far), 3 * w),
                ((0.1, np.nan, 0.1), 1), ((0.1, 0.1 + far, 0.1 + far), 3 * w), ((0.1, 0.1, 0.1 + far), 3 * w)]  # fmt: skip
    rows = np.concatenate([np.tile(values, (length, 1)) for values, length in segments])
    out, off = vote(rows[:, :2], rows[:, 2], 1.0)
    at = np.cumsum([length for _, length in segments]) - VOTE_SAMPLES  # each segment's last output
    np.testing.assert_allclose(out[at[[0, 1, 2, 4, 5]]], [0.1, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(out[at[2] + np.arange(1, w + 1)], 0.1)  # through the NaN: the upper coil still
    assert off == -1
    _, held = vote(rows[: at[2] + VOTE_SAMPLES], rows[: at[2] + VOTE_SAMPLES, 2], 1.0)
    assert held == 1  # the lower coil found off, held through the sensor's move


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


@pytest.mark.parametrize(
    ("seed", "fault"),
    [(0, FaultSpec("sensor", "gain", magnitude=0.8, onset=ONSET, duration=2000)),
     (1, FaultSpec("sensor", "gain", magnitude=0.8, onset=ONSET, duration=2000)),
     (2, (FaultSpec("act2", "open_circuit", onset=ONSET, duration=6000),  # the vote's state, block to block
          FaultSpec("sensor", "bias", magnitude=40 * UM, onset=ONSET + 2000, duration=2000)))],
)  # fmt: skip
def test_the_estimate_does_not_depend_on_the_blocks(schema, seed, fault):
    signals = _runs([list(fault) if isinstance(fault, tuple) else [fault]], seed=50 + seed)[0]
    sensing = FluxPosition(schema, START, STOP)
    whole = sensing.episode(signals)
    stream, parts, t = sensing.stream(), [], 0
    rng = np.random.default_rng(seed)
    while t < len(signals):
        n = int(rng.integers(1, 1500))
        parts.append(stream.push(signals[t : t + n]))
        parts.append(stream.push(signals[t + n : t + n]))  # an empty block changes nothing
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
