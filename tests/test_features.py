import numpy as np
import pytest

from agents.pattern.features import n_features, window_features

T = 300
Y = (2 * np.sin(np.arange(T) / 10) + 1)[:, None]


def test_bias_and_gain_residuals_by_hand():
    bias = window_features(np.full((T, 1), 0.3), Y, 32)
    gain = window_features(0.25 * Y, Y, 32)
    assert np.isnan(bias[:31]).all() and np.isfinite(bias[31:]).all()
    # columns: mean, std, slope, wavelet energies (approx, details...), a, b
    np.testing.assert_allclose(bias[100, [0, 1, 2, -2, -1]], [0.3, 0.0, 0.0, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(gain[100, [-2, -1]], [0.0, 0.25], atol=1e-12)
    assert bias.shape[1] == n_features(1, 32)


def test_slope_and_causality():
    ramp = (0.01 * np.arange(T))[:, None]
    f = window_features(ramp, Y, 16)
    np.testing.assert_allclose(f[50, 2], 0.01)
    changed = ramp.copy()
    changed[200:] += 5.0  # a change at 200 leaves every earlier row alone
    g = window_features(changed, Y, 16)
    np.testing.assert_array_equal(f[:200], g[:200])
    assert not np.allclose(f[200], g[200])


def test_nan_inputs_and_bad_arguments():
    r = np.zeros((T, 1))
    r[100] = np.nan
    f = window_features(r, Y, 8)
    assert np.isnan(f[100:108]).all() and np.isfinite(f[108]).all()
    with pytest.raises(ValueError, match=">= 4"):
        window_features(r, Y, 2)
    with pytest.raises(ValueError, match=r"\(..., T, n_out\)"):
        window_features(r[:, 0], Y, 8)


def test_leading_axes_are_episodes():
    r = np.stack([np.full((T, 1), 0.3), 0.25 * Y])
    f = window_features(r, np.stack([Y, Y]), 32)
    np.testing.assert_array_equal(f[1], window_features(0.25 * Y, Y, 32))
