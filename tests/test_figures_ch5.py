"""The dissertation's chapter-5 figures (5.4, 5.5, 5.7, 5.8): each run() draws a PNG; 5.7/5.8's numbers by hand."""

import json
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from agents import make_diagnoser
from benchmarks.cli import main
from benchmarks.metrics import score_episode
from benchmarks.reproduce import chapter5, table_5_1
from benchmarks.runner import EpisodeRecord, Trained
from fdd_envs import FaultSpec, schema_of

PNG = b"\x89PNG\r\n\x1a\n"
TINY = {"episodes": 1, "calib_episodes": 1, "epochs": 10}


def _png(path, min_bytes=10_000):
    assert path.read_bytes()[:8] == PNG and path.stat().st_size > min_bytes


@pytest.fixture(scope="module")
def tiny_bank():
    return chapter5.train_bank("5.1", TINY)


@pytest.mark.parametrize("figure", ["5.4", "5.5"])
def test_episode_figures_are_drawn(figure, tiny_bank, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(chapter5, "train_bank", lambda table, params=None, sensor_origin="rest": tiny_bank)
    assert main(["reproduce", f"figure-{figure}", "--out", str(tmp_path)]) == 0
    _png(tmp_path / f"figure-{figure.replace('.', '-')}.png")
    assert "wrote" in capsys.readouterr().out


# (delay or None = ND, labelled right after detection) per scenario and seed; onset 50, duration 40
DELAYS = {("sensor", "bias"): [2, None], ("act2", "open_circuit"): [4, 4]}


def _fake_table(table, seeds, params=None, sensor_origin="rest"):
    """A TableRun of hand-made traces: a fault-free run, then the faults of DELAYS."""
    ORIGINS.append(sensor_origin)
    schema = schema_of(gym.make(table_5_1.ENV))
    names, T = schema.component_names, 100
    records = [[]]
    for (component, mode), delays in DELAYS.items():
        spec = FaultSpec(component, mode, onset=50, duration=40)
        row = []
        for seed, delay in zip(seeds, delays, strict=False):
            truth, labels = np.zeros((T, len(names)), np.int64), np.zeros((T, len(names)), np.int64)
            c, m = names.index(component), schema.components[names.index(component)].labels.index(mode)
            truth[50:90, c] = m
            if delay is not None:
                labels[50 + delay : 90, c] = m
            scores = score_episode(truth, labels, 10)
            row.append(EpisodeRecord(seed, (spec,), np.zeros((T, 1)), truth, labels, T, 0.0, 0.0, scores))
        records.append(row)
    trained = Trained("bank", SimpleNamespace(schema=schema), 1.5)
    return table_5_1.TableRun(table, *table_5_1.PRESETS[table], trained, records, [], list(seeds))


ORIGINS: list[str] = []  # the sensor origins _fake_table was run with


def test_mse_figures_by_hand(tmp_path, monkeypatch):
    monkeypatch.setattr(table_5_1, "run_table", _fake_table)
    ORIGINS.clear()
    argv = ["reproduce", "figure-5.7", "--seeds", "2", "--out", str(tmp_path), "--sensor-origin", "rest"]
    assert main(argv) == 0
    _png(tmp_path / "figure-5-7.png")
    data = json.loads((tmp_path / "figures-5-7-5-8.json").read_text())
    assert [s["table"] for s in data["settings"]] == ["5.1", "5.2", "5.3"]
    assert ORIGINS == ["rest"] * 3 and data["env_kwargs"] == table_5_1.env_kwargs("rest")
    s = data["settings"][0]
    assert len(s["runs"]) == 4 and s["runs"][1] == {
        "scenario": "sensor.bias", "seed": 1, "delay": None, "accuracy": 0.0, "duration": 40}  # fmt: skip
    # delays 2, ND (-> 40), 4, 4; accuracies 95, 0, 90, 90
    assert s["mse_delay"] == pytest.approx((4 + 1600 + 16 + 16) / 4)
    assert s["mse_error"] == pytest.approx((25 + 10000 + 100 + 100) / 4)
    assert s["mse_delay_by_seed"] == pytest.approx([10.0, 808.0])
    assert s["mse_error_by_seed"] == pytest.approx([62.5, 5050.0])
    assert s["seed_mse_delay"] == pytest.approx(chapter5.seed_mse("5.1")[0])
    # fig 5.8 from those numbers, without running anything
    monkeypatch.setattr(table_5_1, "run_table", None)
    out = tmp_path / "again"
    assert main(["reproduce", "figure-5.8", "--from", str(tmp_path / "figures-5-7-5-8.json"), "--out", str(out)]) == 0
    _png(out / "figure-5-8.png")


def test_mse_bars_decades_apart_are_drawn_on_a_log_scale(tmp_path, monkeypatch):
    from benchmarks.reproduce import figure_5_7

    drawn = []
    monkeypatch.setattr(figure_5_7, "save_figure", lambda fig, path: drawn.append(fig) or path)

    def data(ours: float, seed: float) -> dict:
        s = {"table": "5.1", "mse_delay": ours, "mse_delay_by_seed": [ours], "seed_mse_delay": seed,
             "nd_runs": 0, "runs": [{}], "onset_runs": 0}  # fmt: skip
        return {"settings": [s], "seeds": [0], "env": "fdd_envs/AMB-v0"}

    figure_5_7.plot_mse(data(150.0, 3.99e4), "delay", tmp_path / "a.png", "t")
    figure_5_7.plot_mse(data(150.0, 900.0), "delay", tmp_path / "b.png", "t")
    assert [fig.axes[0].get_yscale() for fig in drawn] == ["log", "linear"]


def test_seed_mse_matches_its_text():
    # section 5.4.2: trained at 55 the delay MSE is "almost half" that of trained at 80, both at SNR 55
    (d1, e1), (d2, e2), (d3, e3) = (chapter5.seed_mse(t) for t in ("5.1", "5.2", "5.3"))
    assert d1 < d3 < d2 and 0.4 < d3 / d2 < 0.6 and e1 < e3 < e2
    assert e1 == pytest.approx(100.0**2 / 13)  # one fault (sensor bias) at 0 %, the rest at 100 %


def test_table_json_is_refused(tmp_path, capsys):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"table": "5.1", "rows": []}))
    assert main(["reproduce", "figure-5.7", "--from", str(path), "--out", str(tmp_path)]) == 2
    assert "no per-run scores" in capsys.readouterr().err
    assert main(["reproduce", "figure-5.8", "--from", str(tmp_path / "none.json"), "--out", str(tmp_path)]) == 2
    assert "none.json: no such file" in capsys.readouterr().err


def test_unknown_fault_mode_is_refused_before_training(monkeypatch, capsys):
    monkeypatch.setattr(chapter5, "train_bank", None)  # would fail if reached
    assert main(["reproduce", "figure-5.5", "--fault", "bias"]) == 2
    assert "allowed: open_circuit, short_circuit" in capsys.readouterr().err
    assert chapter5.check_fault("act2", "act2.short_circuit") == chapter5.check_fault("act2", "short_circuit")


class _Stop(Exception):
    pass


@pytest.mark.parametrize(("flag", "expected"), [([], {}), (["--collected"], table_5_1.COLLECTED_PARAMS)])
def test_table_collected_flag_picks_the_whole_plant_bank(flag, expected, monkeypatch):
    seen = []

    def fake(table, seeds, params=None, quiet=False, sensor_origin="rest"):
        seen.append(params)
        raise _Stop

    monkeypatch.setattr(table_5_1, "run_table", fake)
    with pytest.raises(_Stop):
        main(["reproduce", "table-5.2", "--seeds", "1", *flag])
    assert seen == [expected]
    assert not expected or {**table_5_1.AMB_PARAMS, **expected}["unit_taps"] == {}  # no per-component taps


def test_reproduce_json_is_written_or_refused(monkeypatch, tmp_path, capsys):
    """table-4.3 --json and figure-4.5 --json exited 0 and wrote nothing."""
    from benchmarks.reproduce import chapter4

    fake = chapter4.Approach("bank", make_diagnoser("bank"), 1.0, {})
    monkeypatch.setattr(chapter4, "run", lambda agents, seeds, score=True: [fake])
    monkeypatch.setattr(chapter4.Approach, "learned_numbers", property(lambda self: 7))
    out = tmp_path / "t.json"
    assert main(["reproduce", "table-4.3", "--agents", "bank", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["agent"], r["learned_numbers"]) for r in rows] == [("bank", 7)] and "TDNN" in rows[0]["ours"]
    capsys.readouterr()
    for figure in ("figure-4.5", "figure-4.6", "figure-5.4", "figure-5.5"):
        assert main(["reproduce", figure, "--json", str(tmp_path / "f.json")]) == 2
        assert "unrecognized arguments: --json" in capsys.readouterr().err
    assert not (tmp_path / "f.json").exists()
