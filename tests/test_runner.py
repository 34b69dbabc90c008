"""The runner: labels as the decisions were held (causal), and the scores it attaches."""

import gymnasium as gym
import numpy as np
import pytest

from agents import BaseDiagnoser, EnvMaker
from benchmarks.runner import DiagnoserError, evaluate, run_episode
from benchmarks.table import fault_row
from fdd_envs import FaultSpec

from conftest import SERIES


class SeesTheOnset(BaseDiagnoser):
    """Labels tf1 biased once the last sample it has seen is at or after ``onset``."""

    def __init__(self, onset: int):
        super().__init__(onset=onset)

    def reset(self):
        self.seen = 0

    def predict(self, obs):
        self.seen += self.schema.decision_interval
        return np.array([1 if self.seen - 1 >= self.params["onset"] else 0, 0])


def test_labels_are_causal_at_decision_interval_5():
    config = {"decision_interval": 5, "episode_length": 50, "warmup": 0}
    env = gym.make(SERIES, **config)
    diagnoser = SeesTheOnset(onset=12).fit(EnvMaker(SERIES, **config))
    record = run_episode(env, diagnoser, [FaultSpec("tf1", "bias", onset=12, duration=20)], seed=0)
    # windows 0-4, 5-9, 10-14: the onset is first seen after sample 14, which that decision labels
    assert list(record.labels[10:20, 0]) == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    assert record.scores[0].detection_delay == 2
    assert record.truth[12, 0] == 1 and record.truth[11, 0] == 0
    assert np.isfinite(record.signals).all() and record.length == 50


class Broken(BaseDiagnoser):
    def predict(self, obs):
        raise ZeroDivisionError("boom")


class OutOfRange(BaseDiagnoser):
    def predict(self, obs):
        return np.array([9, 0])


@pytest.mark.parametrize(
    ("cls", "message"), [(Broken, "predict.. failed after sample 0: ZeroDivisionError"), (OutOfRange, "invalid action")]
)
def test_diagnoser_errors_are_reported(cls, message):
    env = gym.make(SERIES)
    with pytest.raises(DiagnoserError, match=message):
        run_episode(env, cls().fit(SERIES), [], seed=0)


def test_rows_aggregate_over_seeds():
    diagnoser = SeesTheOnset(onset=400).fit(SERIES)
    records = evaluate(SERIES, diagnoser, [[], [FaultSpec("tf1", "bias")]], seeds=[0, 1, 2])
    healthy, bias = (fault_row(r, diagnoser.schema) for r in records)
    assert bias["detected_runs"] == 3 and bias["detection_delay"] == 0.0 and bias["diagnostic_accuracy"] == 100.0
    assert bias["false_positives"] == [] and bias["false_alarm_rate"] == 0.0
    # healthy runs: tf1 is labelled bias from sample 400 on, a false positive
    assert healthy["false_positives"] == ["tf1"] and healthy["arl0"] == pytest.approx(351.0)
    assert healthy["false_alarm_rate"] == pytest.approx(600 / (2 * 950))


def test_a_diagnoser_fit_on_another_plant_is_refused():
    diagnoser = SeesTheOnset(onset=1).fit(SERIES)
    with pytest.raises(ValueError, match="decision_interval 1 != 5"):
        evaluate(SERIES, diagnoser, [[]], [0], {"decision_interval": 5})
