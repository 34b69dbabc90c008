"""Reports: the sweep's tables agree with `fdd-bench run`, hand-computed aggregates, files written, compare."""

from __future__ import annotations

import numpy as np
import pytest
from sweep_helpers import TINY

from benchmarks.cli import main
from benchmarks.cli.report import compare_markdown, write_report
from benchmarks.oracle import shift_run_length
from benchmarks.report import Sweep, fault_table, mse_by_seed, smallest_detectable
from benchmarks.runner import evaluate, train
from benchmarks.store import SweepStore
from benchmarks.sweep import Task, eval_seeds
from benchmarks.table import fault_row
from fdd_envs import FaultSpec

SERIES = "fdd_envs/SeriesPlant-v0"
KWARGS = {"episode_length": 200, "fault_onset": 80, "fault_duration": 100, "snr_db": 40.0}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    args = ["sweep", "--agent", "cusum", "always-healthy", "--snr", "40", "--magnitude", "0.3", "1", *TINY]
    assert main([*args, "--agent-grid", "false_alarm_rate=1e-3,1e-5", "--out", str(out)]) == 0
    return out


def test_sweep_tables_are_the_rows_of_fdd_bench_run(folder):
    trained = train("cusum", SERIES, KWARGS, params={"false_alarm_rate": 1e-3})
    schema = trained.diagnoser.schema
    scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states[1:])]
    records = evaluate(SERIES, trained.diagnoser, scenarios, eval_seeds(0, 2), KWARGS)
    expected = [fault_row(r, schema) for r in records]
    rows = fault_table(Sweep(folder), (SERIES, "cusum[false_alarm_rate=0.001]", 40.0), 1.0)
    ratios = [row.pop("oracle_ratio", None) for row in rows]
    assert rows == expected
    assert all(r is not None and r >= 1.0 for r in ratios[1:])  # nothing beats the bound


def test_report_writes_markdown_and_figures(folder, tmp_path):
    path = write_report(folder, tmp_path)
    text = path.read_text()
    assert "### cusum[false_alarm_rate=0.001], SNR 40 dB, magnitude x0.3" in text
    assert "| tf2.gain |" in text and "Smallest magnitude" in text
    pngs = {p.name for p in tmp_path.glob("*.png")}
    assert {"mse-fdd_envs_SeriesPlant-v0-1.0.png", "magnitude-fdd_envs_SeriesPlant-v0-40.0.png"} <= pngs
    assert "tradeoff-fdd_envs_SeriesPlant-v0-40.0-1.0.png" in pngs
    assert all(f"({name})" in text for name in pngs)
    assert main(["report", str(folder), "--out", str(tmp_path / "cli")]) == 0
    assert (tmp_path / "cli" / "report.md").exists()
    assert main(["report", str(tmp_path / "nothing")]) == 2


def _score(faulty, delay=None, accuracy=None, healthy=0, false=0):
    return {
        "faulty": faulty, "onset": 100 if faulty else None, "detection_delay": delay, "isolation_delay": delay,
        "accuracy": accuracy, "false_positive": False, "healthy_samples": healthy, "false_alarm_samples": false,
        "alarms": int(false > 0), "first_alarm": 60 if false else None,
    }  # fmt: skip


@pytest.fixture
def hand_made(tmp_path):
    """A store written by hand: agent `a`, tf1.bias of 100 samples at magnitudes 0.5, 1 and 2, two seeds."""
    store = SweepStore(tmp_path, {"env_params": {}, "magnitudes": [0.5, 1.0, 2.0]})
    spec = FaultSpec("tf1", "bias", onset=100, duration=100, magnitude=0.4, rise=50, period=25)

    def put(kind, magnitude, scenario, i, result):
        task = Task(kind, SERIES, None if kind == "oracle" else "a", "k", None, magnitude, scenario, i, i, {})
        store.put(task, {"status": "done", **result})

    for i in (0, 1):
        put("episode", None, (), i, {"scenario": [], "length": 400, "warmup": 50, "env_seconds": 0, "diagnose_seconds": 0,
            "scores": [_score(False, healthy=1000, false=10 * (i == 0)), _score(False, healthy=1000)]})  # fmt: skip
        delays = {0.5: (None, None), 1.0: (4, None), 2.0: (1, 2)}
        for magnitude, d in delays.items():
            scores = [_score(True, d[i], (90.0, 50.0)[i]), _score(False, healthy=500, false=5)]  # not in gamma
            put("episode", magnitude, (spec,), i, {"scenario": [spec.to_dict()], "length": 400, "warmup": 50,
                "env_seconds": 0, "diagnose_seconds": 0, "scores": scores})  # fmt: skip
            put("oracle", magnitude, (spec,), i, {"onset": 100, "info": list(np.cumsum(np.full(100, 0.5)))})
    store.close()
    return tmp_path


def test_hand_computed_aggregates(hand_made):
    sweep = Sweep(hand_made)
    group = (SERIES, "a", None)
    delay2, error2 = mse_by_seed(sweep, group, 1.0)
    np.testing.assert_allclose(delay2, [4.0**2, 100.0**2])  # a missed fault counts as its duration
    np.testing.assert_allclose(error2, [10.0**2, 50.0**2])
    # false-alarm rate 10 / 4000 healthy samples of the fault-free runs -> gamma 400; 0.5 nats a
    # sample is theta = 1, so the oracle's run length is the matched CUSUM's
    assert sweep.gamma(group) == (pytest.approx(400.0), True)
    rows = fault_table(sweep, group, 1.0)
    bound = shift_run_length(1.0, 400.0)
    assert rows[1]["oracle_ratio"] == pytest.approx(np.median([5 / bound, 100 / bound]))
    assert smallest_detectable(sweep, group) == {"tf1.bias": 2.0}


def test_compare_side_by_side(folder, hand_made):
    text = compare_markdown(folder, folder)
    assert "settings that differ" not in text
    assert "| fdd_envs/SeriesPlant-v0 | cusum[false_alarm_rate=0.001] | SNR 40 dB | x1 | tf1.bias |" in text
    with pytest.raises(ValueError, match="share no env, agent and SNR"):
        compare_markdown(folder, hand_made)
    assert main(["compare", str(folder), str(folder)]) == 0
