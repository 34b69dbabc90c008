"""Saved diagnosers read back checked: every corruption is one ValueError naming the file and the key."""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents import BaseDiagnoser, make_diagnoser
from agents.bank import ModelBankDiagnoser
from agents.cusum import CusumDiagnoser
from benchmarks.runner import run_episode
from fdd_envs import FaultSpec

from conftest import SERIES

TINY_BANK = {"epochs": 5, "episodes": 2, "calib_episodes": 1}


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, Path]:
    """A fitted CUSUM and a small fault model bank, saved."""
    root = tmp_path_factory.mktemp("saved")
    return {
        "cusum": make_diagnoser("cusum").fit(SERIES).save(root / "cusum"),
        "bank": make_diagnoser("bank", **TINY_BANK).fit(SERIES).save(root / "bank"),
    }


def _state(folder: Path) -> dict[str, np.ndarray]:
    with np.load(folder / "state.npz") as data:
        return {k: data[k] for k in data.files}


def _set_array(key: str, change: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    def corrupt(folder: Path) -> None:
        state = _state(folder)
        state[key] = change(state[key])
        np.savez(folder / "state.npz", **state)

    return corrupt


def _drop_array(key: str) -> Callable[[Path], None]:
    def corrupt(folder: Path) -> None:
        state = _state(folder)
        del state[key]
        np.savez(folder / "state.npz", **state)

    return corrupt


def _config(change: Callable[[dict], object]) -> Callable[[Path], None]:
    def corrupt(folder: Path) -> None:
        meta = json.loads((folder / "config.json").read_text())
        change(meta)
        (folder / "config.json").write_text(json.dumps(meta))

    return corrupt


def _write(name: str, data: bytes | str) -> Callable[[Path], None]:
    def corrupt(folder: Path) -> None:
        path = folder / name
        path.unlink()
        if data == "dir":
            path.mkdir()
        elif data == "fifo":
            os.mkfifo(path)
        else:
            path.write_bytes(data)

    return corrupt


def _object_array(folder: Path) -> None:
    state = _state(folder)
    state["h"] = np.array([{"a": 1}, None], dtype=object)
    np.savez(folder / "state.npz", **state)


def _nested(folder: Path) -> None:
    (folder / "config.json").write_text("[" * 100_000 + "]" * 100_000)


CORRUPTIONS = [
    ("cusum", _set_array("h", lambda a: a * np.nan), "state.npz: array 'h' holds non-finite values"),
    ("cusum", _set_array("theta0", lambda a: a + np.inf), "state.npz: array 'theta0' holds non-finite values"),
    ("cusum", _drop_array("signature1"), "state.npz: array 'signature1' is missing"),
    (
        "cusum",
        _set_array("signature0", lambda a: a[:1]),
        "state.npz: array 'signature0' is <f8 (1, 2), saved as <f8 (2, 2)",
    ),
    ("cusum", _set_array("h", lambda a: a.astype(np.float32)), "state.npz: array 'h' is <f4 (2,), saved as <f8 (2,)"),
    ("cusum", _object_array, "state.npz cannot be read (array 'h'): Object arrays cannot be loaded"),
    ("cusum", _write("state.npz", b"garbage"), "state.npz cannot be read: not an npz archive"),
    ("cusum", _write("state.npz", b""), "state.npz cannot be read: not an npz archive"),
    ("cusum", _write("state.npz", "dir"), "state.npz is not a regular file"),
    ("cusum", _write("state.npz", "fifo"), "state.npz is not a regular file"),
    ("cusum", _write("config.json", "fifo"), "config.json is not a regular file"),
    ("cusum", _write("config.json", b"{not json"), "config.json is not valid JSON: Expecting property name"),
    ("cusum", _write("config.json", b"\xff\xfe"), "config.json is not valid JSON"),
    ("cusum", _nested, "config.json is not valid JSON: maximum recursion depth"),
    ("cusum", _write("config.json", b"[]"), "config.json must hold a JSON object, got list"),
    ("cusum", _config(lambda m: m.update(params=5)), "config.json: 'params' must be an object"),
    ("cusum", _config(lambda m: m["params"].update(windoww=3)), "config.json: 'params' do not make a CusumDiagnoser"),
    (
        "cusum",
        _config(lambda m: m.update(schema=None)),
        "config.json: 'schema' is missing: the diagnoser was saved unfitted",
    ),
    ("cusum", _config(lambda m: m["schema"].pop("signals")), "config.json: the saved 'schema' has no 'signals'"),
    (
        "cusum",
        _config(lambda m: m["schema"]["signals"][1].update(full_scale=-4.0)),
        "full_scale must be a positive finite number",
    ),
    (
        "cusum",
        _config(lambda m: m["schema"].update(dt="fast")),
        "config.json: the saved 'schema' is not valid: dt must be",
    ),
    ("bank", _drop_array("signature"), "state.npz: array 'signature' is missing"),
    (
        "bank",
        _config(lambda m: m["params"].update(prior=float("nan"))),
        "config.json is not valid JSON: a non-finite number NaN",
    ),
    ("bank", _config(lambda m: m["params"].update(prior="big")), "prior must be a number, got 'big'"),
    ("bank", _set_array("net.lin_w", lambda a: a * np.inf), "state.npz: array 'net.lin_w' holds non-finite values"),
]


@pytest.mark.parametrize(("which", "corrupt", "message"), CORRUPTIONS)
def test_a_corrupted_saved_diagnoser_is_one_value_error(saved, tmp_path, which, corrupt, message):
    """Before: NaN or inf arrays, a NaN prior and a missing signature loaded (and scored 0%); the
    others raised KeyError, TypeError, BadZipFile, EOFError, IsADirectoryError or RecursionError,
    and a FIFO hung the load."""
    folder = shutil.copytree(saved[which], tmp_path / which)
    corrupt(folder)
    cls = CusumDiagnoser if which == "cusum" else ModelBankDiagnoser
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        cls.load(folder)
    assert str(folder) in str(info.value) and "\n" not in str(info.value)


def test_a_changed_full_scale_is_refused_on_load(saved, tmp_path):
    """A full scale sets the noise units a diagnoser computes in: one edited loaded and scored 0%."""
    folder = shutil.copytree(saved["cusum"], tmp_path / "cusum")
    _config(lambda m: m["schema"]["signals"][1].update(full_scale=8.0))(folder)
    with pytest.raises(ValueError, match=r"config.json: the saved 'schema' was changed after saving"):
        CusumDiagnoser.load(folder)


def test_every_builtin_diagnoser_saves_and_loads_through_the_checks(saved, tmp_path):
    env = gym.make(SERIES)
    for name, folder in saved.items():
        original = make_diagnoser(name, **({} if name == "cusum" else TINY_BANK))
        loaded = type(original).load(folder)
        assert isinstance(loaded, BaseDiagnoser) and loaded.schema is not None
        record = run_episode(env, loaded, [], seed=1)
        assert record.length == 1000


def test_a_bank_saved_under_the_old_module_path_loads(saved, tmp_path):
    folder = shutil.copytree(saved["bank"], tmp_path / "bank")
    config = json.loads((folder / "config.json").read_text())
    assert config["class"] == "agents.bank.diagnoser:ModelBankDiagnoser"
    old = {**config, "class": "agents.model_bank:ModelBankDiagnoser"}  # as saved in the layout before the packages
    (folder / "config.json").write_text(json.dumps(old))
    env, faults = gym.make(SERIES), [FaultSpec("tf1", "bias")]
    want = run_episode(env, ModelBankDiagnoser.load(saved["bank"]), faults, seed=2).labels
    np.testing.assert_array_equal(run_episode(env, ModelBankDiagnoser.load(folder), faults, seed=2).labels, want)


def test_a_bank_without_ramps_saves_and_loads(tmp_path):
    """Without ramps it has no ramp band (inf): a bound the load's checks allow, as the joint band's."""
    bank = make_diagnoser("bank", ramps=False, **TINY_BANK).fit(SERIES)
    assert np.isinf(bank.models.bands.band_ramp).all()
    env, faults = gym.make(SERIES), [FaultSpec("tf2", "gain")]
    want = run_episode(env, bank, faults, seed=3).labels
    loaded = ModelBankDiagnoser.load(bank.save(tmp_path / "bank"))
    np.testing.assert_array_equal(run_episode(env, loaded, faults, seed=3).labels, want)


def test_a_bank_saved_before_the_ramp_band_loads_without_it(saved, tmp_path):
    """A bank saved before the ramp band has none (inf): it names no fault by a ramp's size, as it did
    not then, and its other bands are as saved."""
    folder = shutil.copytree(saved["bank"], tmp_path / "bank")
    _drop_array("band.band_ramp")(folder)
    config = json.loads((folder / "config.json").read_text())
    del config["state"]["band.band_ramp"]  # nor in the layout saved with it
    (folder / "config.json").write_text(json.dumps(config))
    old, new = ModelBankDiagnoser.load(folder), ModelBankDiagnoser.load(saved["bank"])
    assert np.isinf(old.models.bands.band_ramp).all() and np.isfinite(new.models.bands.band_ramp).all()
    np.testing.assert_array_equal(old.models.bands.band, new.models.bands.band)
    record = run_episode(gym.make(SERIES), old, [FaultSpec("tf1", "gain")], seed=4)
    assert record.length == 1000


class FitsItsOwnWay(BaseDiagnoser):
    """Overrides fit without recording the schema."""

    def fit(self, env, budget=None):
        return self

    def predict(self, obs):
        return np.zeros(2, np.int64)


def test_a_diagnoser_without_a_schema_is_not_saved(tmp_path):
    """It was saved with "schema": null and loaded back unfitted, silently."""
    with pytest.raises(RuntimeError, match=r"FitsItsOwnWay has no schema to save: fit it first \(a fit\(\) of its own"):
        FitsItsOwnWay().fit(SERIES).save(tmp_path / "own")
    assert not (tmp_path / "own").exists()
