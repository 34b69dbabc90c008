"""The held-out suite: its files, its episodes and their seeds, its score card, its CLI."""

from __future__ import annotations

import copy
import json
import math
from importlib import resources

import gymnasium as gym
import numpy as np
import pytest

import fdd_envs
from agents import HELD_OUT_SEED_BASE, TRAIN_SEED_BASE, EnvMaker, make_diagnoser
from benchmarks.cli import main
from benchmarks.metrics import score_episode
from benchmarks.store import SweepStore
from benchmarks.suite import SuiteSettings, check_suite, draw_episodes, load_suite, parse_suite, plan, read_suite
from benchmarks.suite.episodes import GROUP_BASE, Episode
from benchmarks.suite.score import FORMAT, agent_card, episode_detail, healthy_labelled_faulty, km_median, proportion
from benchmarks.suite.spec import BUILTIN, GROUPS
from benchmarks.sweep import eval_seeds
from fdd_envs import FaultSpec, schema_of
from fdd_envs.core.faults import PROFILES

SERIES = "fdd_envs/SeriesPlant-v0"


def schema(env_id, **kwargs):
    env = gym.make(env_id, disable_env_checker=True, **kwargs)
    try:
        return schema_of(env)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", fdd_envs.ENV_IDS)
def test_every_env_has_a_versioned_suite_that_fits_it(env_id):
    suite = load_suite(env=env_id)
    assert suite.env == env_id and suite.version and suite.label.endswith(f"v{suite.version}")
    checked = check_suite(suite, schema(env_id, **suite.env_kwargs))
    for name, size in checked.sizes.items():
        mode = schema(env_id).component(name.split(".")[0]).fault(name.split(".")[1])
        for near, far in size.intervals:
            assert abs(near - mode.neutral) < abs(far - mode.neutral)  # ordered from the end nearest no fault


def test_suite_sizes_cover_both_directions_where_the_physics_allows():
    for env_id in (SERIES, "fdd_envs/AMB-v0"):
        suite, s = load_suite(env=env_id), schema(env_id)
        assert set(suite.sizes) == {f"{c}.{m}" for c, m in s.system_states[1:]}  # every mode has a declared range
        for name, size in suite.sizes.items():
            if name.endswith(("bias", "gain")):
                neutral = s.component(name.split(".")[0]).fault(name.split(".")[1]).neutral
                assert {np.sign(a - neutral) for a, _ in size.intervals} == {-1.0, 1.0}, name


BAD = {
    "unknown key": ({"colour": 1}, "unknown keys \\['colour'\\]"),
    "no episodes": ({"episodes": None}, "missing \\[episodes\\]"),
    "bad scale": (
        {"sizes": {"tf1.bias": {"scale": "cubic", "intervals": [[0.2, 1.0]]}}},
        "scale must be one of linear, log",
    ),
    "bad pair": (
        {"sizes": {"tf1.bias": {"scale": "log", "intervals": [0.2, 1.0]}}},
        "must be a list of \\[a, b\\] pairs",
    ),
    "bad duty": ({"intermittent": {"period_min": 20, "duty": [0.7, 0.3]}}, "low <= high"),
    "no odds": ({"profiles": {"abrupt": 0, "incipient": 0, "intermittent": 0}}, "profile odds > 0"),
    "negative varied": (
        {
            "episodes": {
                "single_per_mode": 4,
                "double": 2,
                "fault_free": 3,
                "healthy_variation": 2,
                "varied_per_mode": -1,
            }
        },
        r"episodes.varied_per_mode must be in \[0, inf\], got -1",
    ),
    "unknown group": (
        {"episodes": {"single_per_mode": 4, "double": 2, "fault_free": 3, "healthy_variation": 2, "varied": 2}},
        r"unknown keys in \[episodes\]: \['varied'\]; allowed: .*varied_per_mode",
    ),
}


def _data(**changes):
    data = read_suite(env=SERIES)
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    return data


@pytest.mark.parametrize("case", BAD)
def test_bad_suite_data_is_refused_with_its_key(case):
    change, message = BAD[case]
    with pytest.raises(ValueError, match=message):
        parse_suite(_data(**change))


@pytest.mark.parametrize(
    ("sizes", "message"),
    [
        ({"tf1.bias": {"scale": "linear", "intervals": [[-0.5, 0.5]]}}, "one side of the neutral value 0"),
        ({"tf1.gain": {"scale": "log", "intervals": [[1.1, 9.0]]}}, "outside the mode's range \\[0, 3\\]"),
        ({"tf1.drift": {"scale": "log", "intervals": [[1.1, 2.0]]}}, "has no mode 'drift'"),
        ({"tf1": {"scale": "log", "intervals": [[1.1, 2.0]]}}, "must be component.mode"),
    ],
)
def test_suite_checked_against_its_env(sizes, message):
    with pytest.raises(ValueError, match=message):
        check_suite(parse_suite(_data(sizes=sizes)), schema(SERIES))


def test_two_faults_must_fit_one_episode():
    data = _data()
    data["timing"] = {**data["timing"], "min_duration": 480}  # 50 + 2 * 480 > 1000
    with pytest.raises(ValueError, match="two faults of at least 480 samples each"):
        check_suite(parse_suite(data), schema(SERIES))
    data["timing"]["min_duration"] = 475  # 50 + 2 * 475 = 1000: fits
    check_suite(parse_suite(data), schema(SERIES))


def test_a_suite_file_on_disk_and_its_errors(tmp_path):
    good = tmp_path / "mine.toml"
    text = resources.files("benchmarks.suite").joinpath("data", "seriesplant.toml").read_text()
    good.write_text(text.replace('version = "2"', 'version = "2-mine"'))
    assert load_suite(good).version == "2-mine"
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(ValueError, match="bad.toml is not valid TOML"):
        load_suite(bad)
    with pytest.raises(ValueError, match="cannot read suite file"):
        load_suite(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="no built-in suite for env 'CartPole-v1'"):
        load_suite(env="CartPole-v1")


@pytest.fixture(scope="module")
def series_episodes():
    suite = load_suite(env=SERIES)
    s = schema(SERIES)
    return suite, s, draw_episodes(check_suite(suite, s), s, 60.0)


def test_episodes_are_deterministic_and_a_smaller_suite_is_a_prefix(series_episodes):
    suite, s, full = series_episodes
    suite = check_suite(suite, s)
    assert draw_episodes(suite, s, 60.0) == full
    small = draw_episodes(suite, s, 60.0, scale=0.25)
    by_index = {e.index: e for e in full}
    assert small and all(by_index[e.index] == e for e in small)
    assert {e.group for e in small} == {"single", "double", "fault_free", "healthy_variation", "varied"}


def test_the_varied_group_leaves_every_other_episode_as_it_was():
    """Version 2 adds the varied plant's faults; a suite without them draws version 1's episodes."""
    s = schema(SERIES)
    data = read_suite(env=SERIES)
    without = copy.deepcopy(data)
    del without["episodes"]["varied_per_mode"]
    new, old = (draw_episodes(check_suite(parse_suite(d), s), s, 60.0) for d in (data, without))
    assert {e.group for e in old} == set(GROUPS) - {"varied"}
    assert [e for e in new if e.group != "varied"] == old


def test_episodes_span_what_the_plant_can_do(series_episodes):
    suite, s, episodes = series_episodes
    T, warmup = s.episode_length, s.warmup
    single = [e for e in episodes if e.group == "single"]
    assert len(single) == 4 * suite.episodes["single"]  # every mode equally often
    for name, size in check_suite(suite, s).sizes.items():
        component, mode = name.split(".")
        drawn = [
            e.faults[0].magnitude for e in single if (e.faults[0].component, e.faults[0].mode) == (component, mode)
        ]
        lows = [min(a, b) for a, b in size.intervals]
        highs = [max(a, b) for a, b in size.intervals]
        assert all(any(lo <= m <= hi for lo, hi in zip(lows, highs, strict=True)) for m in drawn)
        assert len({np.sign(m - (1.0 if mode == "gain" else 0.0)) for m in drawn}) == 2  # both directions
    faults = [f for e in episodes for f in e.faults]
    onsets = np.array([f.onset for f in faults])
    assert onsets.min() >= warmup and len(set(onsets % 10)) == 10  # any sample, not a grid
    assert {f.profile for f in faults} == set(PROFILES)
    durations = np.array([f.duration for f in faults])
    assert (onsets + durations == T).mean() > 0.1 and durations.min() < 50  # to the end, and short ones
    rises = [f.rise for f in faults if f.profile == "incipient"]
    assert min(rises) < 20 and max(rises) > 200
    double = [e for e in episodes if e.group == "double"]
    assert all(len(e.faults) == 2 and e.faults[0].component != e.faults[1].component for e in double)
    overlap = [e.faults[1].onset < e.faults[0].end for e in double]
    assert 0.2 < np.mean(overlap) < 0.8  # overlapping and one after the other
    variation = [e for e in episodes if e.group == "healthy_variation"]
    snrs = np.array([e.env_kwargs["snr_db"] for e in variation])
    assert all(not e.faults and e.env_kwargs["params_spread"] == 0.05 for e in variation)
    assert np.abs(snrs - 60.0).max() <= 10.0 and snrs.min() < 53 and snrs.max() > 67
    varied = [e for e in episodes if e.group == "varied"]
    assert len(varied) == 4 * suite.episodes["varied"] and all(len(e.faults) == 1 for e in varied)
    assert {(e.faults[0].component, e.faults[0].mode) for e in varied} == set(s.system_states[1:])
    assert all(e.env_kwargs["params_spread"] == 0.05 and abs(e.env_kwargs["snr_db"] - 60.0) <= 10.0 for e in varied)
    assert {f.profile for e in varied for f in e.faults} == set(PROFILES)


def test_suite_seeds_are_held_out_by_construction(series_episodes):
    suite, s, episodes = series_episodes
    seeds = [e.seed for e in episodes]
    assert len(set(seeds)) == len(seeds) and min(seeds) >= HELD_OUT_SEED_BASE
    assert max(seeds) < HELD_OUT_SEED_BASE + (len(GROUP_BASE) << 24)
    dev = draw_episodes(check_suite(suite, s), s, 60.0, validation=True)
    assert TRAIN_SEED_BASE < min(e.seed for e in dev) and max(e.seed for e in dev) < HELD_OUT_SEED_BASE
    assert [e.faults for e in dev] != [e.faults for e in episodes]  # other draws too
    assert max(eval_seeds(0, 1000)) < TRAIN_SEED_BASE < HELD_OUT_SEED_BASE  # sweeps; `run` uses 0..N-1
    env = EnvMaker(SERIES)()
    env.reset(seed=HELD_OUT_SEED_BASE - 1)
    with pytest.raises(ValueError, match="held-out suite's, which no diagnoser may train"):
        env.reset(seed=HELD_OUT_SEED_BASE)
    with pytest.raises(ValueError, match="held-out suite's"):
        EnvMaker(SERIES).vector(2).reset(seed=[1, HELD_OUT_SEED_BASE + 5])


CHEAP = {
    "cusum": {"train_episodes": 2, "calib_episodes": 2, "signature_episodes": 1},
    "bank": {"episodes": 2, "calib_episodes": 1, "epochs": 5},
    "bank-collected": {"episodes": 2, "calib_episodes": 1, "epochs": 5},
    "pattern": {"episodes": 2, "epochs": 5, "classifier_epochs": 5},
    "pattern-collected": {"episodes": 2, "epochs": 5, "classifier_epochs": 5},
    "sb3-ppo": {
        "timesteps": 256,
        "n_envs": 2,
        "residual_episodes": 2,
        "algo_kwargs": {"n_steps": 64, "batch_size": 64},
        "bank_evidence": {"episodes": 2, "calib_episodes": 1, "epochs": 5, "band_episodes": 2},
        "train_nominal": 0.5,
    },
    "intruder": {"train_games": 4, "epochs": 10},
}


def test_no_built_in_diagnoser_trains_on_a_held_out_seed(monkeypatch):
    """Every reset seed a built-in diagnoser's fit asks for, single or vector, lies below the suite's."""
    from fdd_envs.core.env import FaultEnv
    from fdd_envs.core.vector_env import FaultVectorEnv
    from fdd_envs.intruder.env import IntruderWallEnv, IntruderWallVectorEnv

    seen: list[int] = []
    for cls in (FaultEnv, FaultVectorEnv, IntruderWallEnv, IntruderWallVectorEnv):
        original = cls.reset

        def spy(self, *, seed=None, options=None, _original=original):
            n = getattr(self, "num_envs", 1)
            if isinstance(seed, (int, np.integer)):
                seen.extend(range(int(seed), int(seed) + n))
            elif seed is not None:
                seen.extend(int(s) for s in seed if s is not None)
            return _original(self, seed=seed, options=options)

        monkeypatch.setattr(cls, "reset", spy)
    for agent, params in CHEAP.items():
        env_id = "fdd_envs/IntruderWall-v0" if agent == "intruder" else SERIES
        before = len(seen)
        make_diagnoser(agent, **params).fit(env_id)
        assert len(seen) > before, agent  # it did train on env episodes
    assert max(seen) < HELD_OUT_SEED_BASE


# -- scoring by hand --------------------------------------------------------------------------


def test_episode_detail_by_hand():
    s = schema(SERIES, episode_length=12, warmup=2)
    truth = np.zeros((12, 2), np.int64)
    truth[4:10, 0] = 2  # tf1 gain on samples 4..9
    labels = np.zeros((12, 2), np.int64)
    labels[5:7, 0] = 3  # unknown
    labels[7:12, 0] = 2  # right from 7 (and two samples after the end)
    labels[1:3, 1] = 1  # tf2: one sample in the warm-up, one after
    spec = FaultSpec("tf1", "gain", onset=4, duration=6, magnitude=1.3, profile="incipient", rise=4)
    d = episode_detail(truth, labels, [spec], s)
    assert d["span"] == [6, None]
    assert d["after_ramp"] == [100.0, None]  # samples 8, 9 (from onset + rise), both right
    tf1 = np.array(d["confusion"][0])
    assert tf1.shape == (3, 4) and tf1.sum() == 10  # samples 2..11
    assert tf1[0, 0] == 2 and tf1[0, 2] == 2 and tf1[2, 3] == 2 and tf1[2, 0] == 1 and tf1[2, 2] == 3
    assert np.array(d["confusion"][1])[0, 1] == 1  # the one after the warm-up


def test_km_median_and_proportions_by_hand():
    assert km_median([1, 2, 2, 5, 9, None, None, None], [0, 0, 0, 0, 0, 3, 10, 10]) == 5.0  # S: .875 .625 .469
    assert km_median([None, None, 4], [10, 10, 10]) is None  # S stays above 1/2
    assert km_median([], []) is None
    p = proportion(0, 300)
    assert p["rate"] == 0 and p["ci95"][0] == 0 and p["ci95"][1] == pytest.approx(1 - 0.025 ** (1 / 300))
    assert proportion(3, 300)["ci95"] == pytest.approx([0.00207, 0.02894], abs=1e-5)


def _result(truth, labels, scenario, s):
    return {
        "status": "done",
        "scores": [vars(c) for c in score_episode(truth, labels, s.warmup)],
        "detail": episode_detail(truth, labels, scenario, s),
        "diagnose_seconds": 0.01,
    }


def test_score_card_by_hand():
    """Two faults of tf1.bias (one found at 3 samples and right from 5; one missed), one of
    tf2.gain found at once but labelled bias; two fault-free runs (one false alarm), one
    healthy-variation run. Every figure below is counted by hand."""
    s = schema(SERIES, episode_length=40, warmup=10)
    data = _data()
    data["timing"] = {**data["timing"], "min_duration": 15}  # two faults fit 40 samples
    suite = check_suite(parse_suite(data), s)
    T, C = 40, 2

    def ep(index, group, faults, sizes=()):
        return Episode(index, group, HELD_OUT_SEED_BASE + index, tuple(faults), {}, tuple(sizes))

    def traces():
        return np.zeros((T, C), np.int64), np.zeros((T, C), np.int64)

    episodes, results = [], {}
    a = FaultSpec("tf1", "bias", onset=20, duration=20, magnitude=0.5)
    truth, lab = traces()
    truth[20:, 0] = 1
    lab[23:25, 0] = 3
    lab[25:, 0] = 1
    episodes.append(ep(0, "single", [a], [0.2]))
    results[0] = _result(truth, lab, [a], s)  # delay 3, right 15/20 = 75%
    b = FaultSpec("tf1", "bias", onset=30, duration=10, magnitude=-0.5)
    truth, lab = traces()
    truth[30:, 0] = 1
    episodes.append(ep(4, "single", [b], [0.8]))
    results[4] = _result(truth, lab, [b], s)  # missed: 0%
    g = FaultSpec("tf2", "gain", onset=15, duration=25, magnitude=1.3)
    truth, lab = traces()
    truth[15:, 1] = 2
    lab[15:, 1] = 1
    episodes.append(ep(1, "single", [g], [0.5]))
    results[1] = _result(truth, lab, [g], s)  # detected at 0, never isolated
    for i, alarm in ((GROUP_BASE["fault_free"], True), (GROUP_BASE["fault_free"] + 1, False)):
        truth, lab = traces()
        if alarm:
            lab[12:14, 1] = 1
        episodes.append(ep(i, "fault_free", []))
        results[i] = _result(truth, lab, [], s)
    truth, lab = traces()
    episodes.append(ep(GROUP_BASE["healthy_variation"], "healthy_variation", []))
    results[GROUP_BASE["healthy_variation"]] = _result(truth, lab, [], s)
    v = FaultSpec("tf2", "bias", onset=20, duration=20, magnitude=1.0)
    truth, lab = traces()
    truth[20:, 1] = 1
    lab[30:, 1] = 1
    episodes.append(ep(GROUP_BASE["varied"], "varied", [v], [0.3]))
    results[GROUP_BASE["varied"]] = _result(truth, lab, [v], s)  # on a varied plant: right from 10, 50%
    episodes.append(ep(GROUP_BASE["fault_free"] + 2, "fault_free", []))  # never played (failed)
    results[GROUP_BASE["fault_free"] + 2] = {"status": "failed", "error": "boom"}
    episodes.append(ep(GROUP_BASE["fault_free"] + 3, "fault_free", []))  # not run yet

    card = agent_card(suite, s, episodes, results, oracle={})
    bias, gain = card["modes"]["tf1.bias"], card["modes"]["tf2.gain"]
    assert bias["episodes"] == 2 and bias["detection_rate"] == 0.5 and bias["isolation_rate"] == 0.5
    assert bias["diagnostic_accuracy"] == pytest.approx(37.5)
    assert bias["detected_within"] == {"1": 0.0, "10": 0.5, "100": 0.5}
    assert bias["delay_km_median"] == 3.0  # S(3) = 1/2: one of two detected at 3
    assert gain["detection_rate"] == 1.0 and gain["isolation_rate"] == 0.0 and gain["diagnostic_accuracy"] == 0.0
    assert card["modes"]["tf1.gain"]["episodes"] == 0
    o = card["overall"]
    assert o["diagnostic_accuracy"] == pytest.approx(18.75)  # each mode once: (37.5 + 0) / 2
    assert o["worst_mode"] == "tf2.gain"
    ff = card["false_positives"]["fault_free"]
    assert (ff["count"], ff["episodes"], ff["rate"]) == (1, 2, 0.5)
    assert card["false_positives"]["healthy_variation"]["count"] == 0
    assert card["false_alarm_rate"]["fault_free"] == pytest.approx(2 / (2 * 2 * 30))  # 2 of 120 component-samples
    assert card["oracle_gamma"] == pytest.approx(60.0) and card["oracle_gamma_exact"]
    varied = card["varied"]  # scored on its own: none of the figures above counts it
    assert varied["episodes"] == 1 and varied["diagnostic_accuracy"] == pytest.approx(50.0)
    assert varied["modes"]["tf2.bias"] == pytest.approx(50.0) and varied["modes"]["tf1.bias"] is None
    assert varied["delay_km_median"] == 10.0 and varied["worst_mode"] == "tf2.bias"
    assert card["episodes_played"] == 7 and card["episodes_failed"] == 1 and card["errors"] == ["boom"]
    assert card["episodes_missing"] == 1
    sizes = {r["key"]: r for r in card["by_size"]}
    assert set(sizes) == {"+1", "-4", "+3"} and sizes["-4"]["detection_rate"] == 0.0
    conf = np.array(card["confusion"]["tf2"]["counts"])
    assert conf[2, 1] == 25 and conf[0, 1] == 2  # the gain's samples labelled bias; the false alarm
    # Healthy component-samples after the warm-up in the played runs but the varied plant's:
    # 40 + 50 + 35 + 3 * 60 = 305; labelled a fault: the fault-free run's 2 (the tf1.bias run's
    # early label 3 is on a faulty sample).
    assert healthy_labelled_faulty(card) == pytest.approx(2 / 305)
    assert np.array(card["confusion"]["tf2"]["counts"])[1].sum() == 0  # the varied plant's tf2.bias counts in none
    assert healthy_labelled_faulty({"confusion": {}}) is None


# -- running ----------------------------------------------------------------------------------

TINY = {"episode_length": 300, "warmup": 50, "fault_onset": 100, "fault_duration": 100}


def _settings(tmp_path, **kwargs):
    data = _data(env_kwargs=TINY)
    data["timing"] = {**data["timing"], "min_duration": 10}
    data["episodes"] = {
        "single_per_mode": 2,
        "double": 2,
        "fault_free": 3,
        "healthy_variation": 2,
        "varied_per_mode": 1,
    }
    return SuiteSettings(suite=data, agents=("cusum", "always-healthy"), agent_params={}, budget=4, **kwargs)


def test_plan_lays_out_one_training_per_agent_and_every_episode(tmp_path):
    p = plan(_settings(tmp_path))
    assert len(p.episodes) == 8 + 2 + 3 + 2 + 4 and len(p.jobs) == 2
    suite_tasks = [t for t in p.tasks if t.kind == "suite"]
    assert len(suite_tasks) == 2 * len(p.episodes) and len({t.id for t in p.tasks}) == len(p.tasks)
    assert len([t for t in p.tasks if t.kind == "oracle"]) == 14  # the faulty episodes
    variation = [t for t in suite_tasks if t.seed_index >= GROUP_BASE["healthy_variation"]]
    assert all(t.env_kwargs["params_spread"] == 0.05 and t.env_kwargs["episode_length"] == 300 for t in variation)
    varied = [t for t in suite_tasks if t.seed_index >= GROUP_BASE["varied"]]
    assert len(varied) == 2 * 4 and all(len(t.scenario) == 1 for t in varied)
    assert not [t for t in p.tasks if t.kind == "bound"] and "bound" not in _settings(tmp_path).to_dict()
    bounded = plan(_settings(tmp_path, bound=True))
    assert sorted(t.seed_index for t in bounded.tasks if t.kind == "bound") == list(range(8))  # single faults only
    assert _settings(tmp_path, bound=True).to_dict()["bound"] is True


def test_a_decision_interval_over_the_suites_labels_the_same_episodes_every_k_samples(tmp_path):
    base, every5 = plan(_settings(tmp_path)), plan(_settings(tmp_path, decision_interval=5))
    assert base.schema.decision_interval == 1 and every5.schema.decision_interval == 5
    assert [(e.seed, e.faults, e.env_kwargs) for e in every5.episodes] == [
        (e.seed, e.faults, e.env_kwargs) for e in base.episodes
    ]
    assert all(t.env_kwargs["decision_interval"] == 5 for t in every5.tasks)
    assert every5.keys != base.keys  # trained for the new interval: another job
    # A store of a run without the setting resumes: the default leaves it out of the manifest.
    assert "decision_interval" not in _settings(tmp_path).to_dict()
    assert _settings(tmp_path, decision_interval=5).to_dict()["decision_interval"] == 5
    with pytest.raises(ValueError, match="episode_length 300 must be a multiple of decision_interval 7"):
        plan(_settings(tmp_path, decision_interval=7))


def test_score_card_isolation_bound_by_hand():
    """Two tf1.bias runs, one another fault explains as well throughout (a coin flip: 50%), one
    named at once (100%); an incipient tf2.gain that another fault explains until its ramp ends
    (100% from there, where the card counts it; 80% over its whole window). Each mode counts once."""
    s = schema(SERIES, episode_length=40, warmup=10)
    data = _data()
    data["timing"] = {**data["timing"], "min_duration": 15}  # two faults fit 40 samples
    suite = check_suite(parse_suite(data), s)
    a = FaultSpec("tf1", "bias", onset=20, duration=20, magnitude=0.5)
    g = FaultSpec("tf2", "gain", onset=15, duration=25, magnitude=1.3, profile="incipient", rise=10)
    episodes, results = [], {}
    for index, spec, c in ((0, a, 0), (4, a, 0), (1, g, 1)):
        truth, lab = np.zeros((40, 2), np.int64), np.zeros((40, 2), np.int64)
        truth[spec.onset :, c] = 1 if c == 0 else 2
        lab[spec.onset + 5 :, c] = truth[spec.onset + 5 :, c]
        episodes.append(Episode(index, "single", HELD_OUT_SEED_BASE + index, (spec,), {}, (0.2,)))
        results[index] = _result(truth, lab, [spec], s)
    sure = np.full(25, 400.0)
    sure[:10] = 0.0
    bounds = {
        0: (np.full(20, 1e3), np.zeros(20), np.ones(20, bool)),
        4: (np.full(20, 1e3), np.full(20, 400.0), np.ones(20, bool)),
        1: (np.full(25, 1e3), sure, np.ones(25, bool)),
    }
    card = agent_card(suite, s, episodes, results, oracle={}, bounds=bounds)
    bias, gain = card["modes"]["tf1.bias"], card["modes"]["tf2.gain"]
    assert bias["bound_after_ramp"] == pytest.approx(75.0) and bias["bound_episodes"] == 2
    assert gain["bound_after_ramp"] == pytest.approx(100.0) and gain["accuracy_after_ramp"] == pytest.approx(100.0)
    assert card["overall"]["bound_after_ramp"] == pytest.approx(87.5)  # (75 + 100) / 2, not (50 + 100 + 100) / 3
    assert card["modes"]["tf1.gain"] == {"episodes": 0}
    assert "bound_after_ramp" not in agent_card(suite, s, episodes, results, oracle={})["overall"]


STATS = {"episodes", "detection_rate", "isolation_rate", "diagnostic_accuracy", "accuracy_after_ramp", "detected_within",
         "delay_km_median", "detected_within_curve", "oracle_ratio_median", "oracle_episodes", "false_positive_episodes"}  # fmt: skip
CARD = {"params", "train_seconds", "train_error", "episodes_played", "episodes_failed", "episodes_missing", "errors",
        "diagnose_seconds_per_episode", "overall", "modes", "double", "false_positives", "false_alarm_rate",
        "oracle_gamma", "oracle_gamma_exact", "by_size", "by_onset_phase", "by_profile", "confusion", "varied"}  # fmt: skip


def check_card_format(card, schema):
    """The layout documented in benchmarks.suite.score, key for key."""
    assert set(card) == {"format", "started", "complete", "versions", "suite", "agents"}
    assert set(card["suite"]) == {
        "name",
        "version",
        "env",
        "env_kwargs",
        "snr_db",
        "decision_interval",
        "scale",
        "split",
        "episodes",
        "distribution",
    }
    assert set(card["suite"]["episodes"]) == {"single", "double", "fault_free", "healthy_variation", "varied"}
    for agent in card["agents"].values():
        assert set(agent) == CARD
        assert set(agent["overall"]) == STATS | {"worst_mode"}
        assert set(agent["modes"]) == {f"{c}.{m}" for c, m in schema.system_states[1:]}
        assert all(set(m) == STATS for m in agent["modes"].values())
        varied = agent["varied"]
        if varied["episodes"]:
            assert set(varied) == STATS | {"worst_mode", "modes"} and set(varied["modes"]) == set(agent["modes"])
        for group in ("fault_free", "healthy_variation"):
            assert set(agent["false_positives"][group]) == {"episodes", "count", "rate", "ci95"}
        for key in ("by_size", "by_onset_phase", "by_profile"):
            assert all(set(r) == {"key", "episodes", "detection_rate", "isolation_rate", "diagnostic_accuracy",
                                  "accuracy_after_ramp", "delay_km_median"} for r in agent[key])  # fmt: skip
        for c in schema.components:
            counts = np.array(agent["confusion"][c.name]["counts"])
            assert counts.shape == (len(c.modes), len(c.labels)) and counts.dtype.kind == "i"


def _card_without_timing(folder):
    card = json.loads((folder / "scorecard.json").read_text())
    for agent in card["agents"].values():
        agent.pop("train_seconds")
        agent.pop("diagnose_seconds_per_episode")
    card.pop("started")
    return card


def test_suite_cli_end_to_end_resumes_and_agrees_across_backends(tmp_path, capsys):
    data = _settings(tmp_path).suite
    file = tmp_path / "tiny.toml"
    file.write_text(_toml(data))
    args = ["suite", "--suite", str(file), "--agent", "cusum", "always-healthy", "--budget", "4"]
    assert main([*args, "--out", str(tmp_path / "serial")]) == 0
    card = json.loads((tmp_path / "serial" / "scorecard.json").read_text())
    assert card["format"] == FORMAT and card["complete"]
    assert card["suite"]["version"] == "2" and card["suite"]["distribution"]["name"] == "SeriesPlant"
    assert card["suite"]["decision_interval"] == 1
    assert set(card["agents"]) == {"cusum", "always-healthy"}
    check_card_format(card, schema(SERIES))
    summary = (tmp_path / "serial" / "scorecard.md").read_text().split("\n")
    assert summary[0].startswith(
        "## suite SeriesPlant v2 on fdd_envs/SeriesPlant-v0, SNR 60.0 dB, a decision every sample,"
    )
    assert summary[2].split("|")[-2].strip() == "varied plant: after ramp %"
    row = next(line for line in summary if line.startswith("| cusum |"))
    assert row.split("|")[-2].strip() == f"{card['agents']['cusum']['varied']['accuracy_after_ramp']:.1f}"
    healthy = card["agents"]["always-healthy"]
    assert healthy["overall"]["detection_rate"] == 0.0 and healthy["false_positives"]["fault_free"]["count"] == 0
    for name in ("scorecard.md", "scorecard.png", "confusion-cusum.png"):
        assert (tmp_path / "serial" / name).stat().st_size > 0
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "serial")]) == 0  # resumed: nothing left to run
    assert "0 to run" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "process"), "--backend", "process", "--workers", "2"]) == 0
    assert _card_without_timing(tmp_path / "process") == _card_without_timing(tmp_path / "serial")


def _toml(data) -> str:
    """A suite's data as TOML (the few shapes suite files use)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict) or k == "env_kwargs"]
    for k, v in data.items():
        if isinstance(v, dict) and k != "env_kwargs":
            lines.append(f"[{k}]")
            lines += [f"{json.dumps(kk)} = {value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_suite_cli_isolation_bound(tmp_path, capsys):
    data = _settings(tmp_path).suite
    file = tmp_path / "tiny.toml"
    file.write_text(_toml(data))
    out = tmp_path / "bound"
    assert main(["suite", "--suite", str(file), "--agent", "always-healthy", "--bound", "--out", str(out)]) == 0
    card = json.loads((out / "scorecard.json").read_text())["agents"]["always-healthy"]
    bounds = [m["bound_after_ramp"] for m in card["modes"].values()]
    assert all(0 <= b <= 100 for b in bounds) and card["overall"]["bound_after_ramp"] > 50
    assert all(m["accuracy_after_ramp"] == 0 for m in card["modes"].values())  # it names nothing
    assert "isolation bound %" in (out / "scorecard.md").read_text()
    with SweepStore(out) as store:
        stored = [r["result"] for r in store.rows() if r["kind"] == "bound"]
    assert len(stored) == 8 and all(len(r["iso"]) and r["on"] for r in stored)
    assert any(r["iso"][0] < 1e-3 * r["info"][0] for r in stored)  # a gain's first sample: a bias's
    capsys.readouterr()
    args = ["suite", "--suite", str(file), "--agent", "always-healthy", "--bound", "--out", str(out), "--retry-failed"]
    assert main(args) == 0
    assert "0 failed to run again, 0 to run" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scale", "0"], "--scale must be > 0"),
        (["--budget", "0"], "--budget must be >= 1"),
        (["--decision-interval", "0"], "--decision-interval must be >= 1, got 0"),
        (["--decision-interval", "7"], "must be a multiple of decision_interval 7"),
        (["--env", "CartPole-v1"], "no built-in suite for env 'CartPole-v1'"),
        (["--suite", "/nonexistent.toml"], "cannot read suite file"),
        (["--agent", "cusum", "cusum"], "an agent is listed twice"),
        (["--agent-param", "nope=1"], "agent parameters ['nope'] are taken by none of the agents ['cusum']"),
    ],
)
def test_suite_cli_bad_arguments(args, message, capsys, tmp_path):
    assert main(["suite", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_suite_cli_refuses_an_output_that_is_a_file(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("x")
    assert main(["suite", "--scale", "0.01", "--out", str(out)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_suite_show_prints_the_distribution(capsys):
    assert main(["suite", "--env", "fdd_envs/AMB-v0", "--show"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["version"] == "2" and "sensor.bias" in shown["sizes"]
    assert math.isclose(shown["variation"]["params_spread"], 0.05)
    assert set(BUILTIN) == set(fdd_envs.ENV_IDS)


def test_suite_show_says_what_the_run_would_play(capsys):
    argv = ["suite", "--env", "fdd_envs/SeriesPlant-v0", "--show", "--scale", "0.5", "--snr", "50"]
    assert main([*argv, "--decision-interval", "5", "--validation"]) == 0
    run = json.loads(capsys.readouterr().out)["run"]
    assert (run["snr_db"], run["decision_interval"], run["split"]) == (50.0, 5, "validation")
    assert run["episodes"]["fault_free"] == 150 and run["episodes"]["single"] == 4 * 20  # 20 per mode
    assert main(argv) == 0
    run = json.loads(capsys.readouterr().out)["run"]
    assert run["decision_interval"] == 1 and run["split"] == "held-out"
