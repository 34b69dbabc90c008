import math

import gymnasium as gym
import numpy as np
import pytest

from fdd_envs import FaultSpec
from fdd_envs.core.faults import (
    RANDOM_FAULTS_DEFAULTS,
    FaultTable,
    check_random_faults,
    draw_scenario,
    parse_fault_list,
    resolve_scenario,
)

from conftest import SERIES


@pytest.fixture(scope="module")
def schema():
    env = gym.make(SERIES)
    yield env.unwrapped.schema
    env.close()


def resolve(schema, faults):
    return resolve_scenario(faults, schema, default_onset=400, default_duration=400)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration": -5}, r"FaultSpec.duration must be in \[1, inf\], got -5"),
        ({"duration": 0}, r"FaultSpec.duration must be in \[1, inf\]"),
        ({"onset": -1}, r"FaultSpec.onset must be in \[0, inf\]"),
        ({"magnitude": math.nan}, "FaultSpec.magnitude must be a finite number"),
        ({"profile": "sudden"}, "FaultSpec.profile must be one of 'abrupt', 'incipient', 'intermittent'"),
        ({"duty": 1.5}, r"FaultSpec.duty must be in \[0, 1\]"),
        ({"duty": 0.0}, "never on"),
        ({"rise": 0}, "FaultSpec.rise"),
    ],
)
def test_faultspec_rejects_bad_fields(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FaultSpec("tf1", "bias", **kwargs)


def test_resolve_fills_defaults(schema):
    (spec,) = resolve(schema, [{"component": "tf1", "mode": "gain", "profile": "incipient"}])
    assert (spec.onset, spec.duration, spec.magnitude, spec.rise) == (400, 400, 1.25, 200)
    (cut,) = resolve(schema, [FaultSpec("tf2", "bias", onset=900, duration=500)])
    assert cut.end == 1000  # cut at the episode end, not an error


@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ([FaultSpec("tf9", "bias")], "unknown component 'tf9'; allowed: tf1, tf2"),
        ([FaultSpec("tf1", "drift")], "component 'tf1' has no mode 'drift'; allowed: bias, gain"),
        ([FaultSpec("tf1", "healthy")], "'healthy' is not a fault mode"),
        ([FaultSpec("tf1", "bias", onset=1000)], r"onset 1000 is past the episode \(allowed 0..999\)"),
        ([FaultSpec("tf1", "gain", magnitude=7.0)], r"magnitude 7.0 outside \[0.0, 3.0\]"),
        ([FaultSpec("tf1", "bias", onset=100, duration=50), FaultSpec("tf1", "gain", onset=120)], "overlap"),
        ([{"component": "tf1"}], "needs 'component' and 'mode'"),
        ([{"component": "tf1", "mode": "bias", "size": 1}], r"unknown FaultSpec fields \['size'\]"),
        (FaultSpec("tf1", "bias"), "must be a list"),
        (["tf1.bias"], "must be a FaultSpec or a dict"),
    ],
)
def test_resolve_rejects(schema, faults, message):
    with pytest.raises(ValueError, match=message):
        resolve(schema, faults)


def test_several_faults_at_once_on_distinct_components(schema):
    faults = resolve(schema, [FaultSpec("tf1", "bias", onset=100), FaultSpec("tf2", "gain", onset=150, duration=10)])
    modes, values, on = FaultTable.build([faults], schema).state(np.array([0]), 1000, 2)
    assert (modes[0, 100:500, 0] == 1).all() and (modes[0, :100, 0] == 0).all()
    assert (modes[0, 150:160, 1] == 2).all() and modes[0, 160, 1] == 0
    assert np.allclose(values[0, 150:160, 1], 1.25)
    assert on.all()


def test_profiles_by_hand(schema):
    specs = resolve(
        schema,
        [
            FaultSpec("tf1", "gain", onset=10, duration=8, magnitude=2.0, profile="incipient", rise=4),
            FaultSpec("tf2", "bias", onset=10, duration=10, magnitude=0.5, profile="intermittent", period=4, duty=0.5),
        ],
    )
    modes, values, _ = FaultTable.build([specs], schema).state(np.array([8]), 14, 2)
    # incipient gain: neutral 1 -> 2 over 4 samples, then held; healthy outside [10, 18)
    np.testing.assert_allclose(values[0, :, 0], [0, 0, 1.25, 1.5, 1.75, 2, 2, 2, 2, 2, 0, 0, 0, 0])
    assert list(modes[0, :, 0]) == [0, 0] + [2] * 8 + [0] * 4
    # intermittent bias: on 2 of every 4 samples from 10 to 20; healthy (truth 0) when off
    assert list(modes[0, :, 1]) == [0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0]
    np.testing.assert_allclose(values[0, :, 1], 0.5 * modes[0, :, 1])


def test_table_handles_batches_with_different_slots(schema):
    table = FaultTable.build([(), resolve(schema, [FaultSpec("tf1", "bias", onset=0)])], schema)
    modes, _, _ = table.state(np.array([0, 0]), 5, 2)
    assert (modes[0] == 0).all() and (modes[1, :, 0] == 1).all()


def reference_state(table, t0, n, n_components):
    """The profiles of every (copy, sample, slot) at once in numpy: an independent reference."""
    modes, values = np.zeros((len(t0), n, n_components), np.int64), np.zeros((len(t0), n, n_components))
    t = t0[:, None, None] + np.arange(n)[None, :, None]
    since = t - table.onset[:, None, :]
    active = (table.mode[:, None, :] > 0) & (since >= 0) & (t < table.end[:, None, :])
    severity = np.where(table.profile[:, None, :] == 1, np.clip((since + 1) / table.rise[:, None, :], 0.0, 1.0), 1.0)
    active &= ~((table.profile[:, None, :] == 2) & ((since % table.period[:, None, :]) >= table.on_samples[:, None, :]))
    value = table.neutral[:, None, :] + severity * (table.magnitude[:, None, :] - table.neutral[:, None, :])
    b, k, s = np.nonzero(active)
    modes[b, k, table.component[b, s]] = table.mode[b, s]
    values[b, k, table.component[b, s]] = value[b, k, s]
    return modes, values, active.any(axis=1)


def random_scenarios(schema, count, seed=0):
    config = {"p_healthy": 0.2, "n_faults": (1, 2), "onset": (0, 900), "duration": (1, 300)}
    config = {**config, "magnitude_scale": (0.5, 2.0), "profiles": ("abrupt", "incipient", "intermittent")}
    config = check_random_faults({**RANDOM_FAULTS_DEFAULTS, **config}, schema)
    rng = np.random.default_rng(seed)
    return [resolve(schema, draw_scenario(rng, schema, config, 200)) for _ in range(count)]


def test_compiled_state_equals_the_array_reference(schema):
    table = FaultTable.build(random_scenarios(schema, 40), schema)
    rng = np.random.default_rng(1)
    for t0 in (np.zeros(40, np.int64), rng.integers(0, 1000, 40), np.full(40, 5000)):
        for n in (1, 7, 100):
            got, want = table.state(t0, n, 2), reference_state(table, t0, n, 2)
            for x, y in zip(got, want, strict=True):
                np.testing.assert_array_equal(x, y)


def test_with_rows_equals_a_fresh_build(schema):
    """Restarted copies' rows replaced, slots grown (1 slot to 2) and shrunk back."""
    one = [resolve(schema, [FaultSpec("tf1", "bias", onset=5)])] * 6
    two = random_scenarios(schema, 6, seed=2)
    scenarios = list(one)
    table = FaultTable.build(scenarios, schema)
    for idx, source in ((np.array([1, 4]), two), (np.array([0, 1, 4]), one), (np.arange(6), two)):
        for i in idx:
            scenarios[i] = source[i]
        table = table.with_rows(idx, [scenarios[i] for i in idx], schema)
        fresh = FaultTable.build(scenarios, schema)
        for name, want in vars(fresh).items():
            got = getattr(table, name)
            if got.ndim == 2:  # the table may keep more (unused) slots than a fresh build
                assert (table.mode[:, want.shape[1] :] == 0).all()
                got = got[:, : want.shape[1]]
            np.testing.assert_array_equal(got, want, err_msg=name)


def test_draw_scenario_deterministic_and_within_config(schema):
    config = {
        "p_healthy": 0.0,
        "n_faults": (1, 2),
        "onset": (100, 200),
        "duration": (10, 20),
        "magnitude_scale": (0.5, 2.0),
        "profiles": ("abrupt", "incipient"),
    }
    a = [draw_scenario(np.random.default_rng(s), schema, config, 400) for s in range(50)]
    b = [draw_scenario(np.random.default_rng(s), schema, config, 400) for s in range(50)]
    assert a == b
    for faults in a:
        assert 1 <= len(faults) <= 2 and len({f.component for f in faults}) == len(faults)
        for f in faults:
            assert 100 <= f.onset <= 200 and 10 <= f.duration <= 20 and f.profile in config["profiles"]
        assert resolve(schema, faults) == tuple(faults)  # valid, and drawn resolved
    late = {**config, "onset": (990, 999), "duration": (50, 60)}  # cut at the episode's end (1000)
    for s in range(20):
        faults = draw_scenario(np.random.default_rng(s), schema, late, 400)
        assert resolve(schema, faults) == tuple(faults) and all(f.end == 1000 for f in faults)
    healthy = {**config, "p_healthy": 1.0}
    assert draw_scenario(np.random.default_rng(0), schema, healthy, 400) == []


def test_one_pick_without_replacement_is_one_integer():
    """draw_scenario's shortcut: numpy's choice(C, 1, replace=False) is integers(0, C), and
    leaves the generator where integers does (so the scenarios of a seed are as before)."""
    for s in range(500):
        a, b = np.random.default_rng(s), np.random.default_rng(s)
        assert a.choice(5, size=1, replace=False)[0] == b.integers(5)
        assert a.random() == b.random()


def test_parse_fault_list(schema):
    assert [(f.component, f.mode) for f in parse_fault_list("all", schema)] == [
        ("tf1", "bias"), ("tf1", "gain"), ("tf2", "bias"), ("tf2", "gain"),
    ]  # fmt: skip
    assert [(f.component, f.mode) for f in parse_fault_list("tf2.gain, tf1.bias", schema)] == [
        ("tf2", "gain"),
        ("tf1", "bias"),
    ]
    with pytest.raises(ValueError, match="component.mode"):
        parse_fault_list("tf1-bias", schema)
    with pytest.raises(ValueError, match="no mode 'x'"):
        parse_fault_list("tf1.x", schema)
    with pytest.raises(ValueError, match="empty"):
        parse_fault_list(" , ", schema)
