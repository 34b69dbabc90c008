"""Sweeps: the grid and its seeds, backends giving identical results, resuming, failures, refusals."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from sweep_helpers import TINY, results

from agents import TRAIN_SEED_BASE
from benchmarks.cli import main
from benchmarks.store import SweepStore
from benchmarks.sweep import Settings, build_grid, eval_seeds, variants


def test_eval_seeds_come_from_the_root_seed():
    a = eval_seeds(0, 20)
    assert a == eval_seeds(0, 20) and a[:5] == eval_seeds(0, 5)
    assert len(set(a)) == 20 and all(0 <= s < TRAIN_SEED_BASE for s in a)
    assert eval_seeds(1, 20) != a
    with pytest.raises(ValueError, match="seeds must be >= 1, got 0"):
        eval_seeds(0, 0)


def test_grid_counts_and_training_once_per_setting():
    settings = Settings(agents=("cusum", "always-healthy"), snrs=(40.0, 60.0), magnitudes=(0.5, 1.0), seeds=3)
    jobs, tasks = build_grid(settings)
    # per SNR: 2 agents x (healthy + 2 magnitudes x 4 faults) x 3 seeds, and the oracle 2 x 4 x 3
    assert len(tasks) == 2 * (2 * 9 * 3 + 24)
    assert len(jobs) == 4  # one diagnoser per agent and training SNR
    assert {t.train_key for t in tasks if t.kind == "episode"} == set(jobs)
    same = build_grid(
        Settings(agents=("cusum", "always-healthy"), snrs=(40.0, 60.0), magnitudes=(0.5, 1.0), seeds=3, train_snr=50.0)
    )[0]
    assert len(same) == 2  # trained at one SNR: one diagnoser per agent
    half = [
        t
        for t in tasks
        if t.magnitude == 0.5 and t.scenario and t.scenario[0].mode == "bias" and t.scenario[0].component == "tf1"
    ]
    assert half[0].scenario[0].magnitude == pytest.approx(0.2)  # half of the default bias 0.4


def test_agent_grid_variants_and_bad_parameters():
    s = Settings(agents=("cusum", "always-healthy"), agent_grid={"false_alarm_rate": [1e-3, 1e-5]})
    assert [v[0] for v in variants(s)] == [
        "cusum[false_alarm_rate=0.001]",
        "cusum[false_alarm_rate=1e-05]",
        "always-healthy",
    ]
    with pytest.raises(ValueError, match=r"agent parameters \['nope'\] are taken by none of the agents"):
        variants(Settings(agent_params={"nope": 1}))
    with pytest.raises(ValueError, match=r"--magnitude 20.0 gives tf1.bias magnitude 8, outside \[-4, 4\]"):
        build_grid(Settings(magnitudes=(20.0,)))
    with pytest.raises(ValueError, match="lists a task twice"):
        build_grid(Settings(snrs=(40.0, 40.0)))
    with pytest.raises(ValueError, match="unknown env 'nope'"):
        build_grid(Settings(envs=("nope",)))


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert main(["sweep", "--out", str(tmp_path), "--seeds", "0"]) == 2
    assert main(["sweep", "--out", str(tmp_path), "--agent-grid", "k"]) == 2
    assert main(["sweep", "--out", str(tmp_path), "--backend", "gpu"]) == 2
    assert "--seeds must be >= 1, got 0" in capsys.readouterr().err


ARGS = ["sweep", "--agent", "cusum", "always-healthy", "--snr", "40", *TINY]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The tiny sweep run uninterrupted on the serial backend: (folder, results)."""
    folder = tmp_path_factory.mktemp("serial")
    assert main([*ARGS, "--out", str(folder)]) == 0
    return folder, results(folder)


def test_serial_and_process_give_identical_results(tmp_path, serial):
    assert main([*ARGS, "--out", str(tmp_path), "--backend", "process", "--workers", "2"]) == 0
    assert len(serial[1]) == 2 * 10 + 8 and all(status == "done" for status, _ in serial[1].values())
    assert results(tmp_path) == serial[1]


def test_ray_gives_identical_results(tmp_path, serial):
    pytest.importorskip("ray")
    assert main([*ARGS, "--out", str(tmp_path), "--backend", "ray", "--workers", "2"]) == 0
    assert results(tmp_path) == serial[1]


def test_refuses_a_folder_started_with_other_settings(tmp_path, serial, capsys):
    tmp_path = serial[0]
    assert main([*ARGS, "--out", str(tmp_path)]) == 0  # same arguments: nothing left to run
    # rich wraps at the console width, so where a long tmp path breaks the line varies
    assert "28 already done, 0 to run" in " ".join(capsys.readouterr().err.split())
    assert main([*ARGS, "--seeds", "3", "--out", str(tmp_path)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "holds a sweep started with other settings (seeds: 2 there, 3 now)" in err
    with pytest.raises(ValueError, match="holds no sweep"):
        SweepStore(tmp_path / "empty")


@pytest.mark.parametrize("backend", ["serial", "process"])
def test_a_failing_diagnoser_is_recorded_and_the_sweep_goes_on(tmp_path, backend):
    agents = ["sweep_helpers:FailsOnHighInput", "sweep_helpers:FailsToFit", "always-healthy"]
    args = ["sweep", "--agent", *agents, "--seeds", "6", "--no-oracle", "--backend", backend, "--workers", "2"]
    assert main([*args, *TINY[2:], "--out", str(tmp_path)]) == 0
    with SweepStore(tmp_path) as store:
        rows = list(store.rows())
    assert len(rows) == 3 * 5 * 6
    by_agent = {a: [r for r in rows if r["agent"] == a] for a in agents}
    assert all(r["status"] == "done" for r in by_agent["always-healthy"])
    assert all(
        r["status"] == "failed" and "training sweep_helpers:FailsToFit failed" in r["error"]
        for r in by_agent[agents[1]]
    )
    assert all("no data" in r["error"] for r in by_agent[agents[1]])
    flaky = by_agent[agents[0]]
    failed = [r for r in flaky if r["status"] == "failed"]
    assert failed and "FailsOnHighInput.predict() failed" in failed[0]["error"] and "too high" in failed[0]["error"]
    assert len(failed) < len(flaky)  # the seeds where the input stays low finished


def _done(folder) -> int:
    try:
        with sqlite3.connect(folder / "sweep.sqlite") as db:
            return db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0]
    except sqlite3.OperationalError:  # not created yet
        return 0


def test_a_killed_sweep_resumes_to_the_same_results(tmp_path, serial):
    args = [sys.executable, "-m", "benchmarks.cli", *ARGS, "--out", str(tmp_path)]
    for kill_after in (1, 15):  # killed twice: early, then mid-way through the rest
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while _done(tmp_path) < kill_after and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert kill_after <= _done(tmp_path) < 28  # killed mid-way
    subprocess.run(args, check=True, capture_output=True)
    assert results(tmp_path) == serial[1]


@pytest.mark.slow
def test_ray_joins_an_existing_cluster(tmp_path, serial):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)  # the "cluster": this process's local Ray
    try:
        address = ray.get_runtime_context().gcs_address
        args = [sys.executable, "-m", "benchmarks.cli", *ARGS, "--out", str(tmp_path), "--backend", "ray"]
        subprocess.run([*args, "--ray-address", address], check=True, capture_output=True, timeout=300)
    finally:
        ray.shutdown()
    assert results(tmp_path) == serial[1]


@pytest.mark.slow
def test_ctrl_c_stops_a_process_sweep_at_once(tmp_path):
    args = [sys.executable, "-m", "benchmarks.cli", *ARGS, "--out", str(tmp_path), "--backend", "process"]
    proc = subprocess.Popen([*args, "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while _done(tmp_path) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 130
    assert _done(tmp_path) < 28
