"""The oracle bound against a Monte Carlo matched CUSUM, the signature of a known fault, and the
isolation bound against another fault that explains the samples as well."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from agents.cusum.stats import cusum_threshold
from benchmarks.oracle import (
    FIRST_SIZES,
    _bracket,
    _golden_search,
    _QuietRuns,
    accuracy_bound,
    information_run_length,
    isolation_information,
    shift_run_length,
    signature_information,
    transient_run_length,
    vector_run_length,
)
from fdd_envs import FaultSpec
from fdd_envs.core.schema import FaultMode

SERIES = "fdd_envs/SeriesPlant-v0"


def mc_run_length(
    theta: float, h: float, mu: float, runs: int, rng: np.random.Generator, limit: int = 100_000
) -> float:
    """Mean samples to alarm of the one-sided CUSUM (k = theta/2, threshold h) on N(mu, 1) data."""
    k = theta / 2
    g = np.zeros(runs)
    stop = np.zeros(runs, np.int64)
    alive = np.ones(runs, bool)
    for n in range(1, limit):
        g[alive] = np.maximum(0.0, g[alive] + rng.standard_normal(alive.sum()) + mu - k)
        hit = alive & (g > h)
        stop[hit] = n
        alive &= ~hit
        if not alive.any():
            break
    assert not alive.any()
    return float(stop.mean())


@pytest.mark.parametrize(("theta", "gamma"), [(1.0, 200.0), (0.5, 200.0), (2.0, 1000.0)])
def test_shift_bound_matches_monte_carlo_cusum(theta, gamma):
    rng = np.random.default_rng(1)
    h = cusum_threshold(theta / 2, gamma)
    arl0 = mc_run_length(theta, h, 0.0, 4000, rng)
    delay = mc_run_length(theta, h, theta, 20000, rng)
    assert arl0 == pytest.approx(gamma, rel=0.06)  # 4000 runs: ~1.6% standard error
    assert shift_run_length(theta, gamma) == pytest.approx(delay, rel=0.03)


def test_vector_bound_is_the_likelihood_ratio_cusum():
    d, cov = np.array([0.3, -0.2]), np.array([[0.04, 0.01], [0.01, 0.09]])
    theta = float(np.sqrt(d @ np.linalg.solve(cov, d)))
    assert vector_run_length(d, cov, 500.0) == pytest.approx(shift_run_length(theta, 500.0))
    # Monte Carlo: the CUSUM of the log-likelihood ratio of N(d, cov) against N(0, cov).
    rng = np.random.default_rng(2)
    w, runs = np.linalg.solve(cov, d), 20000
    h = cusum_threshold(theta / 2, 500.0)
    chol = np.linalg.cholesky(cov)
    g, stop, alive = np.zeros(runs), np.zeros(runs, np.int64), np.ones(runs, bool)
    for n in range(1, 10_000):
        x = d + rng.standard_normal((alive.sum(), 2)) @ chol.T
        g[alive] = np.maximum(0.0, g[alive] + (x @ w - 0.5 * d @ w) / theta)  # unit-variance LLR
        hit = alive & (g > h)
        stop[hit], alive = n, alive & ~hit
        if not alive.any():
            break
    assert vector_run_length(d, cov, 500.0) == pytest.approx(stop.mean(), rel=0.03)


def test_information_rule_hand_computed():
    info = np.cumsum(np.full(50, 0.5))  # 0.5 nats a sample
    assert information_run_length(info, np.exp(3.0)) == 6  # 6 * 0.5 = 3
    assert information_run_length(info, np.exp(3.01)) == 7
    assert information_run_length(info, np.exp(30.0)) is None  # never within the fault
    with pytest.raises(ValueError, match="gamma .* must be > 1, got 0.5"):
        information_run_length(info, 0.5)
    with pytest.raises(ValueError, match="theta .* must be > 0, got 0"):
        shift_run_length(0, 100.0)


def test_transient_bound_of_a_constant_signature_is_the_matched_cusum():
    # 0.5 nats a sample is a shift of theta = 1: the bound is Siegmund's, not the asymptotic log(gamma) / I
    info = np.cumsum(np.full(200, 0.5))
    assert transient_run_length(info, 200.0) == pytest.approx(shift_run_length(1.0, 200.0))
    assert transient_run_length(info, 200.0) < information_run_length(info, 200.0) == 11
    assert transient_run_length(info, np.exp(200.0)) is None
    # a huge shift: alarm at the first sample
    assert transient_run_length(np.cumsum(np.full(5, 1e4)), 1e6) == 1.0


def test_signature_of_an_output_bias_is_a_constant_shift():
    # A tf2 bias adds b to y2 only, at once: 0.5 (b / sigma_y2)^2 nats a sample from the onset.
    b, snr = 0.1, 40.0
    sigma = (16 / 3) * 10 ** (-snr / 20)  # y2 full scale: the DC gain 5.33
    kwargs = {"snr_db": snr, "episode_length": 300}
    info, onset = signature_information(
        SERIES, kwargs, [FaultSpec("tf2", "bias", onset=100, duration=50, magnitude=b)], 3
    )
    assert onset == 100 and len(info) == 50
    np.testing.assert_allclose(np.diff(info, prepend=0.0), 0.5 * (b / sigma) ** 2, rtol=1e-4)  # float32 observations
    # so the bound is the matched CUSUM's for theta = b / sigma
    assert transient_run_length(info, 1e4) == pytest.approx(shift_run_length(b / sigma, 1e4), rel=1e-4)


def test_signature_of_a_tf1_gain_grows_with_the_input():
    kwargs = {"snr_db": 60.0, "episode_length": 300}
    small, _ = signature_information(SERIES, kwargs, [FaultSpec("tf1", "gain", onset=100, magnitude=1.05)], 0)
    large, _ = signature_information(SERIES, kwargs, [FaultSpec("tf1", "gain", onset=100, magnitude=1.2)], 0)
    assert np.all(np.diff(small) >= 0)
    np.testing.assert_allclose(large, 16 * small, rtol=1e-4)  # the signature is linear in (g - 1)
    with pytest.raises(ValueError, match="at least one fault"):
        signature_information(SERIES, kwargs, [], 0)


def test_accuracy_bound_by_hand():
    gamma = 1e4
    detect = np.cumsum(np.full(40, 2.0))  # 2 nats a sample against no fault
    assert 4 < transient_run_length(detect, gamma) < 5  # the alarm's mean run length: samples 0-2 surely before it
    on = np.ones(40, bool)
    # Another fault that explains every sample as well: a coin flip from the detection on.
    assert accuracy_bound(detect, np.zeros(40), on, gamma) == pytest.approx(100 * 0.5 * 37 / 40)
    # Evidence against it growing by 0.5 nats a sample: Phi(sqrt(I / 2)) per sample.
    iso = np.cumsum(np.full(40, 0.5))
    p = ndtr(np.sqrt(iso / 2))
    p[:3] = 0
    assert accuracy_bound(detect, iso, on, gamma) == pytest.approx(100 * p.mean())
    assert ndtr(np.sqrt(iso[-1] / 2)) == pytest.approx(0.99922, abs=1e-5)  # 20 nats: Phi(3.16)
    # Only the samples where the fault is on count, from the end of a ramp on.
    on[10:20] = False
    assert accuracy_bound(detect, iso, on, gamma, start=5) == pytest.approx(100 * p[5:][on[5:]].mean())
    # Curves cut once sure hold their last value; never detected: nothing named.
    assert accuracy_bound(detect[:10], np.full(3, 400.0), np.ones(40, bool), gamma) == pytest.approx(100 * 37 / 40)
    assert accuracy_bound(np.zeros(40), iso, np.ones(40, bool), gamma) == 0.0
    assert accuracy_bound(detect, iso, np.zeros(40, bool), gamma) is None


def test_golden_search_and_its_brackets():
    # The least of a distance in log |multiple|, per bracket and sign, in one batch per step.
    calls = []

    def per_bracket(todo):
        targets = {0: 1.7, 1: 0.3}
        calls.append(len(todo))
        return [(np.log(abs(k)) - np.log(targets[n])) ** 2 for n, k in todo]

    found = _golden_search([(1.0, 2.0), (-0.22, -0.5)], per_bracket)
    assert found[0] == pytest.approx(1.7, rel=1e-3) and found[1] == pytest.approx(-0.3, rel=1e-3)
    assert calls[0] == 4 and set(calls[1:]) == {2}  # both points first, then one per bracket a step
    # A nearest size at the grid's last multiple: the bracket reaches the mode's range's end on
    # that side; at its first, a tenth of it towards no fault.
    gain = FaultMode("gain", 1.3, 0.0, 3.0, 1.0, "x")  # multiples of 0.3: -3.33 to 6.67
    ks = [0.5, 1.0, 2.0, -0.5, -1.0, -3.0]
    assert _bracket(ks, [5, 4, 3, 2, 1, 0], gain) == (-1.0, pytest.approx(-10 / 3))
    assert _bracket(ks, [0, 1, 2, 3, 4, 5], gain) == (0.05, 1.0)
    assert _bracket(ks, [3, 0, 3, 3, 3, 3], gain) == (0.5, 2.0)
    assert _bracket(ks, [3, 3, 0, 3, 3, 3], gain) == (1.0, pytest.approx(20 / 3))
    assert gain.multiples() == (pytest.approx(-10 / 3), pytest.approx(20 / 3))
    assert gain.magnitude_at(2.0) == pytest.approx(1.6) and gain.magnitude_at(-10 / 3) == pytest.approx(0.0)


def test_isolation_of_an_intermittent_fault_counts_its_on_samples():
    kwargs = {"snr_db": 40.0, "episode_length": 300}
    fault = FaultSpec(
        "tf2", "bias", onset=100, duration=100, magnitude=0.5, profile="intermittent", period=20, duty=0.5
    )
    detect, iso, onset, on = isolation_information(SERIES, kwargs, fault, 2)
    assert onset == 100 and len(on) == 100 and on.tolist() == ([True] * 10 + [False] * 10) * 5
    assert np.all(iso <= detect + 1e-9) and iso[-1] > 0


def test_isolation_of_a_tf1_gain_against_the_other_faults():
    kwargs = {"snr_db": 40.0, "episode_length": 300}
    fault = FaultSpec("tf1", "gain", onset=100, duration=80, magnitude=1.5)
    detect, iso, onset, on = isolation_information(SERIES, kwargs, fault, 5)
    info, _ = signature_information(SERIES, kwargs, [fault], 5)
    assert onset == 100 and len(iso) == len(detect) == len(on) == 80 and on.all()
    np.testing.assert_allclose(detect, info)
    assert np.all(np.diff(iso) >= -1e-9 * iso[-1]) and iso.min() >= 0
    # One sample of a gain fault is a bias of the right size (the plant is linear): no evidence
    # against it yet, while the fault itself is plain.
    assert iso[0] < 1e-6 * detect[0] and detect[0] > 1
    # Never more evidence than against any one alternative the bound tries, here tf1 biases of
    # the first pass's sizes.
    quiet = _QuietRuns(SERIES, kwargs)
    m = quiet.schema.component("tf1").fault("bias")
    specs = [[FaultSpec("tf1", "bias", 100, 80, m.neutral + k * (m.default - m.neutral))] for k in FIRST_SIZES[:4]]
    runs = quiet.collect([5] * (1 + len(specs)), [[fault], *specs])
    for k in range(len(specs)):
        assert np.all(iso <= quiet.information(runs.signals[0], runs.signals[1 + k], 100, 180) + 1e-9)
    # A gain and a bias differ over the input's changes: the evidence grows past any doubt.
    assert iso[-1] > 50
