"""The batched ARX paths (every window of a vector env at once) against the per-window ones."""

import gymnasium as gym
import numpy as np
import pytest
from scipy.signal import lfilter, lfiltic

from agents import EnvMaker
from agents.common.arx import all_pole_zi
from agents.common.rollout import collect
from agents.rl.residual_models import ArxResiduals
from fdd_envs import FaultSpec, schema_of

from conftest import SERIES

AMB = "fdd_envs/AMB-v0"
AMB_SHORT = {"episode_length": 3000, "warmup": 1000}


def close(batch: np.ndarray, loop: np.ndarray) -> None:
    """Equal to 1e-12 of each channel's scale, NaN in the same places. Not elementwise relative:
    a residual is ``y - y_hat``, so where it cancels, a last-bit difference of ``y`` from another
    summation order is a larger part of it."""
    assert batch.shape == loop.shape
    scale = np.nanmax(np.abs(loop), axis=(0, 1), initial=1.0)
    np.testing.assert_allclose(batch / scale, loop / scale, rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module", params=["series", "amb"])
def plant(request):
    """A fitted ArxResiduals of each plant (two fault-free runs) and three faulty runs' signals."""
    env_id, kw = (SERIES, {}) if request.param == "series" else (AMB, AMB_SHORT)
    make = EnvMaker(env_id, **kw)
    env = gym.make(env_id, **kw)
    schema = schema_of(env)
    env.close()
    faults = [[FaultSpec(c.name, c.modes[1], onset=schema.warmup + 200)] for c in schema.components[:3]]
    signals = collect(make, range(5, 5 + len(faults)), faults).signals
    return schema, make, signals


def windows(signals: np.ndarray, W: int, nan: bool) -> np.ndarray:
    """Windows of ``W`` samples around the faults' onsets, one per run and offset; ``nan``: with
    NaN in the first rows (the simulation's initial state) and scattered through the rest."""
    T = signals.shape[1]
    starts = np.linspace(T // 4, T - W, 4).astype(int)
    out = np.stack([s[t : t + W] for s in signals for t in starts])
    if nan:
        rng = np.random.default_rng(W)
        out[rng.random(out.shape) < 0.03] = np.nan
        out[1, 0] = np.nan
        out[2, :, 0] = np.nan
    return out


@pytest.mark.parametrize(("na", "nb"), [(2, 2), (3, 1), (1, 0), (0, 2)])
@pytest.mark.parametrize("W", [1, 2, 3, 40])
@pytest.mark.parametrize("nan", [False, True])
def test_residuals_batch_equals_residuals_per_window(plant, na, nb, W, nan):
    schema, make, signals = plant
    arx = ArxResiduals(schema, na, nb).fit(make, range(2_000_000, 2_000_002))
    ws = windows(signals, W, nan)
    close(arx.residuals_batch(ws), np.stack([arx.residuals(w) for w in ws]))


@pytest.mark.parametrize("start", [0, 1, 2, 5, 39, 40, 41])
def test_arx_model_batch_methods_equal_the_per_window_ones(plant, start):
    schema, make, signals = plant
    arx = ArxResiduals(schema, na=3, nb=2).fit(make, range(2_000_000, 2_000_002))
    ws = windows(signals, 40, nan=True)
    for model, x, y in zip(arx.models, arx._x, arx._y, strict=True):
        inputs, outputs = ws[..., x], ws[..., y]
        pairs = list(zip(inputs, outputs, strict=True))
        close(model.residual_batch(inputs, outputs), np.stack([model.residual(a, b) for a, b in pairs]))
        close(model.simulate_batch(inputs, outputs, start), np.stack([model.simulate(a, b, start) for a, b in pairs]))


@pytest.mark.parametrize("na", [1, 2, 3, 5])
@pytest.mark.parametrize("L", [0, 1, 3, 7])
def test_all_pole_zi_is_lfiltic_row_by_row(na, L):
    rng = np.random.default_rng(10 * na + L)
    a = np.concatenate([[1.0], 0.3 * rng.standard_normal(na)])
    past = rng.standard_normal((6, L))
    if L > 1:
        past[0, -1] = np.nan  # lfiltic reads the newest na only: ignored past them, spread within
    zi = all_pole_zi(a, past)
    expected = np.stack([lfiltic([1.0], a, p) for p in past])
    np.testing.assert_array_equal(zi, expected)
    # ... and it is the state lfilter takes along axis 1: the batched filter is the per-row one.
    x = rng.standard_normal((6, 20))
    out = lfilter([1.0], a, x, axis=1, zi=zi)[0]
    rows = np.stack([lfilter([1.0], a, r, zi=lfiltic([1.0], a, p))[0] for r, p in zip(x, past, strict=True)])
    np.testing.assert_array_equal(out, rows)
