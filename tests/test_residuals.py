"""Causal residual filters, the batched TDNN and the Mamdani classifier."""

import numpy as np
import pytest
import pywt
import torch
from numpy.lib.stride_tricks import sliding_window_view

from agents.bank.fuzzy import INF, Mamdani, rule, trapezoid
from agents.bank.fuzzy_decisions import FUZZY_INPUTS, FUZZY_OUTPUT, FUZZY_RULES
from agents.common import networks
from agents.common.networks import BatchedTDNN, robust_lstsq, tapped, train_bank
from agents.common.residuals import Ewma, MovingMean, Trend, WaveletDenoiser, noise_gain, step_lag


@pytest.mark.parametrize("make", [lambda: WaveletDenoiser(16, "haar", 2), lambda: Ewma(4.0), lambda: MovingMean(5)])
def test_filters_are_causal_and_stream_like_one_pass(make):
    x = np.random.default_rng(0).standard_normal((2, 60, 3))
    whole = make().step(x)
    f = make()
    parts = np.concatenate([f.step(x[:, i : i + 7]) for i in range(0, 60, 7)], axis=1)
    np.testing.assert_allclose(parts, whole, atol=1e-12)
    changed = x.copy()
    changed[:, 40:] += 100.0  # the future must not move the past
    np.testing.assert_allclose(make().step(changed)[:, :40], whole[:, :40], atol=1e-12)


def test_moving_mean_by_hand_and_restart():
    m = MovingMean(3)
    np.testing.assert_allclose(m.step(np.array([[[3.0], [6.0], [9.0], [12.0]]]))[0, :, 0], [1, 3, 6, 9])
    m.restart(np.array([True]))
    np.testing.assert_allclose(m.step(np.array([[[2.0], [4.0], [6.0], [8.0]]]))[0, :, 0], [2, 3, 4, 6])
    m.restart(np.array([True]))  # only at some samples: the same means there
    np.testing.assert_allclose(m.step(np.array([[[2.0], [4.0], [6.0], [8.0]]]), at=np.array([1, 3]))[0, :, 0], [3, 6])


def test_ewma_and_trend_by_hand():
    np.testing.assert_allclose(Ewma(2.0).step(np.ones((1, 3, 1)))[0, :, 0], [0.5, 0.75, 0.875])
    doubling = 2.0 ** np.arange(0.0, 40.0, 2.0)[None, :, None]  # every 2nd sample of +1 octave a sample
    trend = Trend(2, gap=2)  # one value back
    np.testing.assert_allclose(trend.step(doubling[:, :5])[0, :, 0], [0, 2, 2, 2, 2])  # 2 octaves per span
    np.testing.assert_allclose(trend.step(doubling[:, 5:] / 2**8)[0, :2, 0], [-6, 2])  # carried across calls
    np.testing.assert_allclose(
        Trend(5, gap=5).step(np.array([[[1.0], [0.5], [1e-9]]]))[0, :, 0], [0, -1, -np.log2(500)]
    )  # floor 1e-3
    np.testing.assert_allclose(Trend(4, gap=2).step(doubling[:, :4])[0, :, 0], [0, 2, 4, 4])  # 2 values back
    per_sample = Trend(4)  # four values back: the slope over the last span
    np.testing.assert_allclose(
        per_sample.step(2.0 ** np.array([[[0.0], [1], [2], [3], [4], [6]]]))[0, :, 0], [0, 1, 2, 3, 4, 5]
    )


def test_wavelet_denoiser_beats_an_ewma_of_equal_noise_on_a_large_step():
    wavelet, ewma = WaveletDenoiser(32, "haar", 4), Ewma(8.0)
    assert noise_gain(wavelet) == pytest.approx(noise_gain(ewma), abs=0.03)  # both ~0.25
    assert step_lag(wavelet, 10.0) == 0 < step_lag(ewma, 10.0) == 5


def test_filter_arguments_are_checked():
    with pytest.raises(ValueError, match="wavelet window length must be an integer >= 4, got 2"):
        WaveletDenoiser(2)
    with pytest.raises(ValueError, match="unknown discrete wavelet 'nope'"):
        WaveletDenoiser(16, "nope")
    with pytest.raises(ValueError, match=r"wavelet level must be in \[1, 4\] for length 16, got 9"):
        WaveletDenoiser(16, "haar", 9)
    with pytest.raises(ValueError, match="EWMA span must be >= 1 sample, got 0.5"):
        Ewma(0.5)
    with pytest.raises(ValueError, match="moving-mean length must be an integer >= 1, got 0"):
        MovingMean(0)


def test_tapped_rows():
    s = np.arange(12.0).reshape(4, 3)  # columns u, y1, y2
    f = tapped(s, np.array([0]), np.array([2]), [0, 1], [2])
    np.testing.assert_allclose(f[3], [9.0, 6.0, 5.0])
    assert np.isnan(f[1]).sum() == 1 and np.isnan(f[0]).sum() == 2


def test_batched_tdnn_learns_two_different_maps_at_once_and_round_trips():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (2, 800, 2))
    y = np.stack([x[0] @ [[1.0], [-2.0]] + 0.3, np.tanh(3 * x[1, :, :1]) * x[1, :, 1:]])
    net = BatchedTDNN(2, 2, 12, 1, seed=0)
    mse = train_bank(net, x, y, np.ones((2, 1)), epochs=400, lr=1e-2)
    assert mse[0] < 1e-8  # linear: exact from the least-squares start
    assert mse[1] < 0.02 * y[1].var()  # nonlinear: the hidden layer does the work
    copy = BatchedTDNN.from_arrays(net.arrays("n."), "n.")
    np.testing.assert_array_equal(copy.predict(x), net.predict(x))
    assert torch.get_num_threads() == 1


def test_trapezoid_and_mamdani_by_hand():
    np.testing.assert_allclose(trapezoid(np.array([0, 1, 2, 3, 4, 5]), 1, 2, 3, 4), [0, 0, 1, 1, 0, 0])
    np.testing.assert_allclose(trapezoid(np.array([-9.0, 1.5, 9.0]), -INF, -INF, 1, 2), [1, 0.5, 0])
    fz = Mamdani(
        {"r": {"small": (-INF, -INF, 0.0, 1.0)}},
        {"low": (-INF, -INF, 0.0, 0.0), "high": (1.0, 1.0, INF, INF)},
        ["r small -> high", "r not small -> low"],
        resolution=3,
    )
    out, w = fz.infer(r=np.array([0.0, 1.0, 0.5]))
    np.testing.assert_allclose(w, [[1, 0], [0, 1], [0.5, 0.5]])
    np.testing.assert_allclose(out, [1.0, 0.0, 0.5])  # universe {0, .5, 1}: centroids by hand
    assert str(rule("a x and b not y -> z")) == "IF a is x AND b is not y THEN likelihood is z"
    with pytest.raises(ValueError, match="unknown input term r.big"):
        Mamdani({"r": {"small": (0, 0, 1, 1)}}, {"low": (0, 0, 1, 1)}, ["r big -> low"])
    with pytest.raises(ValueError, match="needs '-> term'"):
        rule("r small")


def reference_infer(fz: Mamdani, **values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mamdani inference in numpy, set by set over the universe."""
    w = fz.strengths(**values)
    terms = list(dict.fromkeys(r.consequent for r in fz.rules))
    per_term = np.stack([w[..., [r.consequent == t for r in fz.rules]].max(axis=-1) for t in terms], axis=-1)
    sets = np.stack([trapezoid(fz.universe, *fz.output[t]) for t in terms])
    merged = np.minimum(per_term[..., None], sets).max(axis=-2)
    area = merged.sum(axis=-1)
    return np.where(area > 0, (merged @ fz.universe) / np.where(area > 0, area, 1.0), 0.0), w


def test_compiled_mamdani_equals_the_numpy_reference():
    fz = Mamdani(FUZZY_INPUTS, FUZZY_OUTPUT, FUZZY_RULES)
    rng = np.random.default_rng(0)
    values = {
        k: rng.choice([0.0, 1.0, 2.0, 4.0, 8.0, -1.0, -0.25, 0.25, INF, -INF], (50, 7))
        + rng.normal(0, 0.3, (50, 7)) * (k != "trend")
        for k in fz.inputs
    }
    values["residual"] = np.abs(values["residual"])
    like, w = fz.infer(**values)
    want_like, want_w = reference_infer(fz, **values)
    np.testing.assert_allclose(w, want_w, atol=1e-15)
    np.testing.assert_allclose(like, want_like, atol=1e-12)
    assert like.shape == (50, 7) and w.shape == (50, 7, len(FUZZY_RULES)) and 0.1 < like.mean() < 0.9


@pytest.mark.parametrize(("length", "level"), [(16, 2), (8, 3), (32, 1)])
def test_haar_closed_form_equals_the_full_decomposition(length, level):
    rng = np.random.default_rng(level)
    x = rng.standard_normal((2, 200, 3)) * 2
    x[:, 120:] += 5.0  # a step, so some details pass the threshold
    filt = WaveletDenoiser(length, "haar", level)
    fast = np.concatenate([filt.step(x[:, :70]), filt.step(x[:, 70:])], axis=1)  # streamed in two blocks
    padded = np.concatenate([np.zeros((2, length - 1, 3)), x], axis=1)
    windows = sliding_window_view(padded, length, axis=1)
    coeffs = pywt.wavedec(windows, "haar", mode="smooth", level=level, axis=-1)
    coeffs[1:] = [pywt.threshold(c, filt.threshold, mode="soft") for c in coeffs[1:]]
    reference = pywt.waverec(coeffs, "haar", mode="smooth", axis=-1)[..., length - 1]
    np.testing.assert_allclose(fast, reference, atol=1e-12)


@pytest.mark.parametrize(
    ("in_lags", "out_lags"),
    [([0, 1, 2, 5], [7, 8]), (list(range(60)), []), ([0], [3]), (list(range(20)), [10, 11, 12])],
)
def test_tapped_matches_a_loop_over_the_taps(in_lags, out_lags):
    s = np.random.default_rng(0).standard_normal((2, 50, 4))
    inputs, outputs = np.array([0, 2]), np.array([3])
    expected = []
    for idx, lags in ((inputs, in_lags), (outputs, out_lags)):
        for lag in lags:
            block = np.full((2, 50, len(idx)), np.nan)
            block[:, lag:] = s[:, : 50 - lag, idx] if lag < 50 else block[:, lag:]
            expected.append(block)
    np.testing.assert_array_equal(tapped(s, inputs, outputs, in_lags, out_lags), np.concatenate(expected, axis=-1))
    np.testing.assert_array_equal(
        tapped(s[0], inputs, outputs, in_lags, out_lags), np.concatenate(expected, axis=-1)[0]
    )


def test_saturated_outputs_are_clipped_and_the_linear_range_fitted_exactly():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (1, 2000, 2))
    y = np.clip(4.0 * x[..., :1] - 2.0 * x[..., 1:], -1.0, 1.0)  # an amplifier at its rails
    plain, clipped = BatchedTDNN(1, 2, 0, 1), BatchedTDNN(1, 2, 0, 1)
    train_bank(plain, x, y, np.ones((1, 1)), epochs=0)
    train_bank(clipped, x, y, np.ones((1, 1)), epochs=0, clip=True)
    assert np.abs(clipped.predict(x) - y).max() < 1e-5  # exact, rails included
    assert np.abs(plain.predict(x) - y).max() > 0.3  # a line through a clip fits neither part


def test_robust_fit_ignores_outlying_rows_and_readout_refit_is_exact():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (1, 1000, 1))
    y = 2.0 * x + 0.5
    y[0, :50] += 10.0  # 5 % of rows from somewhere else
    robust = BatchedTDNN(1, 1, 4, 1)
    train_bank(robust, x, y, np.ones((1, 1)), epochs=50, lr=1e-2, trim=4.0)
    np.testing.assert_allclose(robust.predict(x)[0, 50:], y[0, 50:], atol=1e-4)  # Adam's jitter gone too
    with pytest.raises(ValueError, match="trend span and gap must be integers >= 1, got 10, 0"):
        Trend(10, gap=0)


def test_linear_taps_equal_the_tapped_rows():
    """Lags not contiguous, two groups, outputs clipped, a subset of the models."""
    signals = np.random.default_rng(3).normal(size=(200, 4))
    taps = [(np.array([0, 2]), [0, 1, 4]), (np.array([3]), [2, 3])]
    rows = tapped(signals, taps[0][0], taps[1][0], taps[0][1], taps[1][1])  # (200, 8)
    net = BatchedTDNN(3, 8, 0, 2, seed=0)
    with torch.no_grad():
        net.lin_w.normal_(generator=torch.Generator().manual_seed(0))
        net.lin_b.fill_(0.3), net.y_lo.fill_(-1.5), net.y_hi.fill_(2.0)
    want = net.predict_groups([np.nan_to_num(rows)], np.zeros(3, np.int64))[[0, 2]]
    got = net.predict_linear_taps(signals, np.array([0, 2]), taps)
    np.testing.assert_allclose(got[:, 4:], want[:, 4:], atol=1e-5)  # from the oldest tap on (float32 rows)
    assert (got == 2.0).any() and (got == -1.5).any()  # the clip reached
    gap = signals.copy()
    gap[100, 3] = np.nan  # an output tapped at lags 2, 3: rows 102, 103 lost, no other
    lost = np.isnan(net.predict_linear_taps(gap, np.array([0, 2]), taps)).any(axis=(0, 2))
    assert np.flatnonzero(lost[4:]).tolist() == [98, 99]
    short = net.predict_linear_taps(signals[:4], np.array([0]), taps)  # no row reaches the oldest tap
    assert short.shape == (1, 4, 2)
    with pytest.raises(ValueError, match="without hidden units"):
        BatchedTDNN(1, 8, 2, 1).predict_linear_taps(signals, np.array([0]), taps)


def test_linear_taps_follow_the_weights_as_they_change():
    """The weights laid out once for a step-by-step run are laid out again when the network
    changes: trained in place, given another's state, new weights, or its clip set."""
    signals = np.random.default_rng(4).normal(size=(120, 2))
    taps = [(np.array([0, 1]), [0, 2, 5])]
    net, other = BatchedTDNN(2, 6, 0, 1, seed=0), BatchedTDNN(2, 6, 0, 1, seed=0)
    with torch.no_grad():
        net.lin_w.normal_(generator=torch.Generator().manual_seed(0))
        other.lin_w.normal_(generator=torch.Generator().manual_seed(1))
    first = net.predict_linear_taps(signals, np.arange(2), taps)
    np.testing.assert_array_equal(net.predict_linear_taps(signals, np.arange(2), taps), first)
    with torch.no_grad():
        net.lin_w.mul_(2.0)
    np.testing.assert_allclose(net.predict_linear_taps(signals, np.arange(2), taps)[:, 5:], 2 * first[:, 5:])
    net.load_state_dict(other.state_dict())
    np.testing.assert_array_equal(
        net.predict_linear_taps(signals, np.arange(2), taps), other.predict_linear_taps(signals, np.arange(2), taps)
    )
    net.lin_w.data = 3 * other.lin_w.data  # another storage
    np.testing.assert_allclose(
        net.predict_linear_taps(signals, np.arange(2), taps)[:, 5:],
        3 * other.predict_linear_taps(signals, np.arange(2), taps)[:, 5:],
        rtol=1e-5,  # (3 w rounded to float32)
    )
    with torch.no_grad():
        net.y_hi.fill_(0.0)
    assert net.predict_linear_taps(signals, np.arange(2), taps).max() <= 0.0
    assert net.predict_linear_taps(signals, np.array([1]), taps).shape == (1, 120, 1)  # another set of models


@pytest.mark.parametrize("shape", [(2, 60, 18, 1), (1, 40, 14, 8), (8, 3, 14, 8), (3, 20, 2, 1)])
def test_linear_taps_of_a_short_history_are_the_whole_episodes_bit_for_bit(shape, monkeypatch):
    """What keeps step-by-step labels those of the batch path: a history of one to a hundred rows
    past the oldest tap predicts exactly what the whole episode does at those rows (the AMB coils'
    two inputs with 60 taps, the collected bank's eight outputs, ...)."""
    J, L, M, n_out = shape
    rng = np.random.default_rng(7)
    signals = rng.normal(size=(3000, J))
    net = BatchedTDNN(M, J * L, 0, n_out, seed=0)
    with torch.no_grad():
        net.lin_w.normal_(generator=torch.Generator().manual_seed(1))
    taps = [(np.arange(J), list(range(L)))]
    whole = net.predict_linear_taps(signals, np.arange(M), taps)
    for rows in (1, 2, 10, 100):
        for end in range(L - 1 + rows, len(signals), 373):
            part = net.predict_linear_taps(signals[end - (L - 1 + rows) : end], np.arange(M), taps)
            np.testing.assert_array_equal(part[:, L - 1 :], whole[:, end - rows : end], err_msg=f"{rows} rows to {end}")
    monkeypatch.setattr(networks, "TAP_BLOCK", 7)  # the compiled loop's blocks of rows: any size, the same bits
    np.testing.assert_array_equal(net.predict_linear_taps(signals, np.arange(M), taps)[:, L - 1 :], whole[:, L - 1 :])


def test_robust_fit_from_a_trusted_subset_admits_the_rows_it_explains():
    """Nearly half the rows from a regime the line cannot represent: a fit of all is tilted,
    one started from a tenth of the others finds the line and admits exactly its rows."""
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (1, 1000, 1))
    line = rng.random(1000) < 0.55
    y = np.where(line[None, :, None], 2.0 * x + 0.5, -1.0 * x + 3.0) + rng.normal(0, 0.01, (1, 1000, 1))
    a, yt = torch.from_numpy(np.concatenate([x, np.ones_like(x)], axis=2)), torch.from_numpy(y)
    trusted = torch.from_numpy(line & (rng.random(1000) < 0.2))[None]
    tilted, _ = robust_lstsq(a, yt, trim=3.0)
    theta, kept = robust_lstsq(a, yt, trim=3.0, start=trusted)
    np.testing.assert_allclose(theta[0, :, 0].numpy(), [2.0, 0.5], atol=5e-3)
    assert np.abs(tilted[0, :, 0].numpy() - [2.0, 0.5]).max() > 0.5
    # a model with no start rows starts from all it may use: the plain trimmed fit
    both, _ = robust_lstsq(
        a.repeat(2, 1, 1), yt.repeat(2, 1, 1), trim=3.0, start=torch.stack([trusted[0], trusted[0] & False])
    )
    np.testing.assert_allclose(both[0].numpy(), theta[0].numpy())
    np.testing.assert_allclose(both[1].numpy(), tilted[0].numpy())
    kept = kept[0].numpy().astype(bool)
    assert kept[line].all()
    assert np.abs(3.0 * x[0, kept & ~line, 0] - 2.5).max() < 0.1  # only where the two cross
    # train_bank passes it on, and Adam then learns from the kept rows only
    net = BatchedTDNN(1, 1, 4, 1)
    train_bank(net, x, y, np.ones((1, 1)), epochs=50, lr=1e-2, trim=3.0, start=trusted.numpy())
    np.testing.assert_allclose(net.predict(x)[0, line], y[0, line], atol=0.05)
