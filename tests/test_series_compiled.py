"""SeriesPlant's compiled paths against the numpy ones they replace: the same bits."""

from dataclasses import asdict

import numpy as np
import scipy.linalg

from fdd_envs.core.plant import Plant, draw_params
from fdd_envs.series_plant import (
    SeriesPlant,
    SeriesPlantParams,
    _series_loop,
    _series_numpy,
    continuous_series,
    discretize,
)


def block(rng, b, n):
    """Random inputs, tf1/tf2 gains and biases (a third of the samples faulty) of a block."""
    u = rng.uniform(-1, 1, (b, n))
    gain = np.where(rng.random((b, n, 2)) < 0.3, rng.uniform(0.5, 2, (b, n, 2)), 1.0)
    bias = np.where(rng.random((b, n, 2)) < 0.3, rng.normal(size=(b, n, 2)), 0.0)
    return u, gain, bias


def test_the_compiled_series_loop_gives_the_numpy_loops_bits():
    """Bit for bit at the nominal plant (a fifth-order G2 too); a unit of other parameters
    within 2e-16 of the largest value (numpy's dot products add their terms in BLAS's order),
    and its float32 observations the same."""
    rng = np.random.default_rng(0)
    nominal = asdict(SeriesPlantParams())
    fifth = {**nominal, "num2": (1.0, 2.0, 1.0), "den2": (1.0, 3.0, 3.0, 1.0, 0.5)}
    units = [draw_params(nominal, dict.fromkeys(SeriesPlant.spread_params, 0.3), rng) for _ in range(3)]
    for k, params in enumerate([nominal, fifth, *units]):
        plant = SeriesPlant.from_config({"params": params})
        b, n = 4, 300
        u, gain, bias = block(rng, b, n)
        Ad, Bd, index = plant._matrices(gain[..., 0])
        state = rng.normal(size=(b, len(plant._c1)))
        args = (state, u, gain, bias, Ad, Bd, index)
        x1, m1 = _series_loop(*args, plant._c1[None], plant._c2[None], np.array([plant._d2]))
        x2, m2 = _series_numpy(*args, plant._c1, plant._c2, plant._d2)
        if k < 2:
            np.testing.assert_array_equal(m1, m2)
            np.testing.assert_array_equal(x1, x2)
        else:
            np.testing.assert_allclose(m1, m2, rtol=0, atol=2e-16 * np.abs(m2).max())
            np.testing.assert_array_equal(m1.astype(np.float32), m2.astype(np.float32))


def test_discretize_gives_each_gains_own_expm():
    p = SeriesPlantParams()
    gains = np.array([0.0, 0.5, 1.0, 1.37, 2.9])
    Ad, Bd = discretize(p, gains)
    for g, a, b in zip(gains, Ad, Bd, strict=True):
        A, B, *_ = continuous_series(p, float(g))
        M = np.zeros((5, 5))
        M[:3, :3], M[:3, 3:] = A, B
        E = scipy.linalg.expm(M * p.dt)
        np.testing.assert_array_equal(a, E[:3, :3])
        np.testing.assert_array_equal(b, E[:3, 3:])


def test_units_in_one_call_are_each_unit_on_its_own():
    """SeriesPlant.simulate_units (one compiled call) against the one-call-per-unit default."""
    rng = np.random.default_rng(1)
    nominal = asdict(SeriesPlantParams())
    units = [SeriesPlant.from_config({"params": draw_params(nominal, {"k1": 0.2, "den2": 0.2}, rng)}) for _ in range(5)]
    b, n = len(units), 12
    state = rng.normal(size=(b, 3))
    exo = rng.uniform(-1, 1, (b, n, 1))
    modes = rng.integers(0, 3, (b, n, 2))
    modes[:2, :, 0] = np.where(modes[:2, :, 0] == 2, 1, modes[:2, :, 0])  # two copies with tf1's own gain
    values = np.where(modes == 2, rng.uniform(0.5, 2, (b, n, 2)), rng.normal(size=(b, n, 2)))
    noise = rng.normal(size=(b, n, 3)) * 1e-3
    one = SeriesPlant.simulate_units(units, state, exo, modes, values, noise)
    each = Plant.simulate_units.__func__(SeriesPlant, units, state, exo, modes, values, noise)
    for got, want in zip(one, each, strict=True):
        np.testing.assert_array_equal(got, want)
