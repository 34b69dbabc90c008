"""Scores against traces computed by hand."""

import numpy as np
import pytest

from benchmarks.metrics import (
    arl0,
    false_alarm_rate,
    mean_squared_errors,
    score_component,
    score_episode,
    squared_delay,
)

# index:      0  1  2  3  4  5  6  7  8  9
TRUTH = [0, 0, 0, 0, 2, 2, 2, 2, 0, 0]


def test_detection_isolation_accuracy_by_hand():
    s = score_component(TRUTH, [0, 0, 0, 0, 0, 1, 2, 2, 2, 0], warmup=2)
    assert (s.faulty, s.onset) == (True, 4)
    assert s.detection_delay == 1  # first non-healthy label in the window at t=5
    assert s.isolation_delay == 2  # first correct label at t=6
    assert s.accuracy == pytest.approx(50.0)  # t=6, 7 right of 4..7
    assert not s.false_positive
    assert (s.healthy_samples, s.false_alarm_samples, s.alarms) == (2, 0, 0)  # t=2, 3; t=8 is post-fault


def test_no_fault_and_false_positive():
    s = score_component([0] * 10, [1, 1, 0, 0, 0, 3, 3, 0, 1, 0], warmup=2)
    assert not s.faulty and s.detection_delay is None and s.accuracy is None
    assert s.false_positive
    assert (s.healthy_samples, s.false_alarm_samples, s.alarms, s.first_alarm) == (8, 3, 2, 5)
    quiet = score_component([0] * 10, [1, 1, 0, 0, 0, 0, 0, 0, 0, 0], warmup=2)
    assert not quiet.false_positive  # labels in the warm-up are not scored


def test_never_detected():
    s = score_component(TRUTH, [0] * 10, warmup=0)
    assert s.detection_delay is None and s.isolation_delay is None and s.accuracy == 0.0


def test_detected_but_never_isolated():
    s = score_component(TRUTH, [0, 0, 0, 0, 1, 1, 3, 1, 0, 0], warmup=0)
    assert s.detection_delay == 0 and s.isolation_delay is None and s.accuracy == 0.0


def test_label_flicker():
    s = score_component(TRUTH, [0, 0, 0, 0, 2, 0, 2, 0, 0, 0], warmup=0)
    assert s.detection_delay == 0 and s.isolation_delay == 0 and s.accuracy == pytest.approx(50.0)
    flicker = score_component([0] * 8, [0, 1, 0, 1, 0, 1, 1, 0], warmup=0)
    assert (flicker.false_alarm_samples, flicker.alarms) == (4, 3)


def test_fault_at_the_last_sample():
    truth = [0] * 9 + [1]
    assert score_component(truth, [0] * 9 + [1], warmup=0).detection_delay == 0
    s = score_component(truth, [0] * 10, warmup=0)
    assert s.detection_delay is None and s.accuracy == 0.0


def test_intermittent_window_and_alarm_before_onset():
    truth = [0, 0, 1, 1, 0, 0, 1, 1, 0, 0]
    s = score_component(truth, [0, 1, 0, 0, 0, 1, 1, 1, 0, 0], warmup=0)
    assert s.onset == 2 and s.detection_delay == 4  # first flagged sample inside W is t=6
    assert s.accuracy == pytest.approx(50.0)
    assert (s.healthy_samples, s.false_alarm_samples) == (2, 1)  # t=1 flagged before the onset


def test_episode_pooling_and_arl0():
    truth = np.zeros((10, 2), int)
    labels = np.zeros((10, 2), int)
    labels[6, 1] = 2
    episode = score_episode(truth, labels, warmup=2)
    assert false_alarm_rate(episode) == pytest.approx(1 / 16)
    clean = score_episode(truth, np.zeros((10, 2), int), warmup=2)
    # first run ends at its alarm (5 samples watched: 2..6), the second is cut at 8 samples
    assert arl0([episode, clean], warmup=2) == pytest.approx((5 + 8) / 1)
    assert arl0([clean], warmup=2) == float("inf")
    with pytest.raises(ValueError, match="fault-free"):
        arl0([score_episode(np.ones((10, 2), int), labels, 2)], 2)


def test_bad_traces():
    with pytest.raises(ValueError, match="same length|one length"):
        score_component([0, 1], [0], 0)
    with pytest.raises(ValueError, match="warmup"):
        score_component([0, 1], [0, 1], 5)
    with pytest.raises(ValueError, match=r"\(T, C\)"):
        score_episode(np.zeros(3), np.zeros(3), 0)


def test_squared_delay():
    assert squared_delay(3, 4000) == 9.0 and squared_delay(None, 4000) == 4000.0**2


def test_mean_squared_errors_by_hand():
    # delays 3, ND (-> its duration 4000), 10; accuracies 90, 0, 100
    delay2, error2 = mean_squared_errors([(3, 90.0, 4000), (None, 0.0, 4000), (10, 100.0, 4000)])
    assert delay2 == pytest.approx((9 + 4000**2 + 100) / 3)
    assert error2 == pytest.approx((10**2 + 100**2 + 0) / 3)
    assert mean_squared_errors([(None, 50.0, 7)]) == (49.0, 2500.0)  # the duration is the run's own
    with pytest.raises(ValueError, match="at least one run"):
        mean_squared_errors([])
