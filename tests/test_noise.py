import numpy as np
import pytest

from fdd_envs.core.noise import NoiseStream, resolve_snr, snr_to_sigma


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


def test_stream_is_independent_of_block_sizes():
    a = NoiseStream(np.random.default_rng(3), 2, chunk=7)
    b = NoiseStream(np.random.default_rng(3), 2, chunk=7)
    blocks = np.concatenate([a.take(n) for n in (1, 5, 9, 2, 13)])
    np.testing.assert_array_equal(blocks, b.take(30))
