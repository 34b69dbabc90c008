import numpy as np
import pytest

from fdd_envs.core.noise import NoiseBank, resolve_snr, snr_to_sigma


def test_sigma_from_snr():
    assert snr_to_sigma(4.0, 60.0) == pytest.approx(4e-3)
    assert snr_to_sigma(1.0, 20.0) == pytest.approx(0.1)
    assert snr_to_sigma(2.0, None) == 0.0


def test_resolve_snr_forms_and_errors():
    assert resolve_snr(40, ("input", "sensor")) == {"input": 40.0, "sensor": 40.0}
    assert resolve_snr({"sensor": 30}, ("input", "sensor")) == {"input": None, "sensor": 30.0}
    with pytest.raises(ValueError, match=r"unknown noise groups \['amp'\]; allowed: input, sensor"):
        resolve_snr({"amp": 30}, ("input", "sensor"))
    with pytest.raises(ValueError, match=r"snr_db must be in \[0, 200\], got -5"):
        resolve_snr(-5, ("sensor",))
    with pytest.raises(ValueError, match="snr_db must be a number"):
        resolve_snr("loud", ("sensor",))
    with pytest.raises(ValueError, match="finite"):
        resolve_snr(float("nan"), ("sensor",))


def test_noise_does_not_depend_on_block_size_chunk_or_neighbours():
    """A copy's noise is its generator's normals in order, however the bank cuts them."""
    reference = np.random.default_rng(3).standard_normal((60, 2))
    for block, rows in ((1, 7), (5, 12), (6, 1024)):
        bank = NoiseBank(3, 2, block, rows)
        bank.restart(np.arange(3), [9, 3, 4])
        got = np.concatenate([bank.take(slice(None))[1] for _ in range(60 // block)])
        np.testing.assert_array_equal(got, reference)
    bank = NoiseBank(3, 2, 5, 12)  # copies out of step: one restarted later
    bank.restart(np.arange(3), [9, 3, 4])
    bank.take(slice(None))
    bank.restart(np.array([1]), [3])
    got = np.concatenate([bank.take(np.array([0, 1]))[1] for _ in range(12)])
    np.testing.assert_array_equal(got, reference)
