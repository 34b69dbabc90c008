"""Sweeps: the grid and its seeds, backends giving identical results, resuming, failures, refusals."""

from __future__ import annotations

import contextlib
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
from benchmarks.sweep import Settings, accepted_params, build_grid, eval_seeds, variants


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


def test_a_constructor_passing_its_keywords_on_takes_its_base_class_arguments():
    """sb3-ppo's constructor is ``**params`` over Sb3Diagnoser's: its named arguments are those."""
    assert {"timesteps", "n_envs", "observation", "algorithm"} <= accepted_params("sb3-ppo")
    assert [v[2] for v in variants(Settings(agents=("sb3-ppo",), agent_params={"timesteps": 64}))] == [
        {"timesteps": 64}
    ]
    assert "timesteps" not in accepted_params("cusum")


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
    # A Ctrl-C's own default: a shell without job control starts its background jobs with SIGINT
    # ignored, and a child inherits that (Python then installs no KeyboardInterrupt handler).
    proc = subprocess.Popen(
        [*args, "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while _done(tmp_path) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 130
    assert _done(tmp_path) < 28


MISBEHAVES = ["sweep", "--agent", "sweep_helpers:Misbehaves", "always-healthy", "--seeds", "2", "--faults", "tf1.bias",
              "--no-oracle", *TINY[2:]]  # fmt: skip


def _by_status(folder, tasks: int = 8) -> dict[str, list[dict]]:
    with SweepStore(folder) as store:
        rows = list(store.rows())
    assert len(rows) == tasks  # every task has a row
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row["status"], []).append(row)
    return out


FAILURES = {
    "exit": "SystemExit: 4",
    "group": "BaseExceptionGroup: several",
    "interrupt": "KeyboardInterrupt",
    "die": "the worker died (exit code 3)",
    "hang": "timed out after {limit} s (--task-timeout)",
}


@pytest.mark.parametrize(
    ("backend", "ways", "limit"),
    [("serial", ["exit", "group", "hang"], "1"), ("process", list(FAILURES), "2")],  # a new worker starts cold
    ids=["serial", "process"],
)
def test_a_task_that_exits_dies_or_hangs_is_that_tasks_failure(tmp_path, backend, ways, limit):
    """Before: SystemExit ended the sweep (exit 4), a dead worker gave BrokenProcessPool and no
    rows (again on resume), a hang hung the sweep. (In the serial backend a KeyboardInterrupt
    is the user's and stops the sweep, and a task that kills its process kills the sweep.)"""
    args = [*MISBEHAVES, "--agent-grid", f"how={','.join(ways)}", "--backend", backend, "--workers", "2"]
    assert main([*args, "--task-timeout", limit, "--out", str(tmp_path)]) == 0
    status = _by_status(tmp_path, 4 * (len(ways) + 1))  # agents x (healthy, tf1.bias) x 2 seeds
    assert len(status["done"]) == 4 * len(ways) // 2 + 4
    for how in ways:
        failed = [r for r in status["failed"] if r["agent"] == f"sweep_helpers:Misbehaves[how={how}]"]
        assert len(failed) == 2 and all(r["seed_index"] == 1 for r in failed)
        assert all(FAILURES[how].format(limit=limit) in r["error"] for r in failed), failed[0]["error"]


def test_retry_failed_reruns_only_the_failed_tasks(tmp_path, capsys):
    args = [*MISBEHAVES, "--agent-param", "how=exit", "--out", str(tmp_path)]
    assert main(args) == 0
    before = {r["id"]: r["finished"] for rows in _by_status(tmp_path).values() for r in rows}
    assert main(args) == 0
    assert "8 already done (2 failed), 0 to run" in " ".join(capsys.readouterr().err.split())
    assert main([*args, "--retry-failed"]) == 0
    assert "6 already done, 2 failed to run again" in " ".join(capsys.readouterr().err.split())
    after = _by_status(tmp_path)
    assert len(after["failed"]) == 2
    rerun = {r["id"] for r in after["failed"] if r["finished"] != before[r["id"]]}
    assert rerun == {r["id"] for r in after["failed"]}
    assert all(r["finished"] == before[r["id"]] for r in after["done"])


def _processes_with(marker: str) -> list[int]:
    """Pids whose environment holds ``marker`` (a sweep and every process it started)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    if marker.encode() in f.read():
                        found.append(int(entry))
            except OSError:  # gone, or not ours to read
                continue
    return found


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads /proc")
def test_a_killed_process_sweep_leaves_no_process_behind(tmp_path):
    """Killed while both workers are busy (hung) in a task, the sweep leaves none of its
    processes (workers, forkserver, resource tracker) behind: each holds 100-200 MB."""
    marker = f"FDD_SWEEP_TEST={os.getpid()}-{time.monotonic_ns()}"
    tests = os.path.dirname(os.path.abspath(__file__))  # sweep_helpers, for the sweep's processes
    path = os.pathsep.join(p for p in (tests, os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, marker.split("=")[0]: marker.split("=")[1], "PYTHONPATH": path}
    args = [sys.executable, "-m", "benchmarks.cli", *MISBEHAVES, "--agent-param", "how=hang", "--backend", "process",
            "--workers", "2", "--out", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        # Both workers hang in a task once the row count stops growing (the others take milliseconds).
        deadline, count, since = time.monotonic() + 60, -1, time.monotonic()
        while time.monotonic() < deadline and (count < 1 or time.monotonic() - since < 2.0):
            if _done(tmp_path) != count:
                count, since = _done(tmp_path), time.monotonic()
            time.sleep(0.1)
        started = _processes_with(marker)
        # The precondition: the sweep, its forkserver and 2 workers (and a tracker) are up, mid-sweep.
        assert 1 <= count < 8 and len(started) >= 4, started
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 20
        while _processes_with(marker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _processes_with(marker) == []
    finally:  # whatever failed, leave nothing of it to the machine
        for pid in _processes_with(marker):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        proc.wait()


def test_a_full_disk_stops_the_sweep_in_one_line_and_leaves_the_store_intact(tmp_path, serial, monkeypatch, capsys):
    """SQLite's page limit stands in for a full disk: the write of some task fails."""
    put = SweepStore.put
    calls = []

    def fills_up(self, task, result):
        calls.append(task.id)
        if len(calls) == 5:  # no page to spare from here on
            pages = self.db.execute("PRAGMA page_count").fetchone()[0]
            self.db.execute(f"PRAGMA max_page_count = {pages}")
        put(self, task, result)

    monkeypatch.setattr(SweepStore, "put", fills_up)
    assert main([*ARGS, "--out", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("fdd-bench: error: ") and "database or disk is full" in lines[-1]
    assert "(the results stored before it are intact)" in lines[-1] and "Traceback" not in "".join(lines)
    with sqlite3.connect(tmp_path / "sweep.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        stored = db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0]
    assert 5 <= stored < 28
    monkeypatch.setattr(SweepStore, "put", put)
    assert main([*ARGS, "--out", str(tmp_path)]) == 0  # resumed: the rest
    assert results(tmp_path) == serial[1]


def test_a_store_that_cannot_be_written_is_refused_before_any_work(tmp_path, serial, monkeypatch, capsys):
    """A read-only store (query_only: what a read-only file or mount gives, also as root) and a
    garbage file: one line, before the training, and nothing changed."""
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "sweep.sqlite").write_bytes((serial[0] / "sweep.sqlite").read_bytes())
    connect = sqlite3.connect

    def read_only(*args, **kwargs):
        db = connect(*args, **kwargs)
        db.execute("PRAGMA query_only = ON")
        return db

    monkeypatch.setattr(sqlite3, "connect", read_only)
    trained = []
    monkeypatch.setattr("benchmarks.backends.train_job", lambda job: trained.append(job))
    more = [*ARGS, "--retry-failed", "--out", str(copy)]
    assert main(more) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep.sqlite cannot be written: attempt to write a readonly database" in err[0]
    assert trained == [] and results(copy) == serial[1]
    monkeypatch.setattr(sqlite3, "connect", connect)
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "sweep.sqlite").write_bytes(b"not a database at all" * 100)
    assert main([*ARGS, "--out", str(garbage)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep.sqlite cannot be read as a sweep store: file is not a database" in err[0]
    assert (garbage / "sweep.sqlite").read_bytes() == b"not a database at all" * 100


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "holds no sweep results (no manifest and tasks tables)"),
        (b"garbage" * 200, "cannot be read as a sweep store: file is not a database"),
        ("dir", "holds no sweep (sweep.sqlite is not a file)"),
        (None, "holds no sweep (sweep.sqlite is missing)"),
    ],
)
def test_report_on_an_empty_garbage_or_missing_store_is_one_line_and_creates_nothing(
    tmp_path, capsys, content, message
):
    """Before: an empty sweep.sqlite was made a database (and reported empty)."""
    file = tmp_path / "sweep.sqlite"
    if content == "dir":
        file.mkdir()
    elif content is not None:
        file.write_bytes(content)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if isinstance(content, bytes):
        assert file.read_bytes() == content


def test_report_reads_a_read_only_store(serial, tmp_path, monkeypatch):
    """The report only reads: it opens the store read-only, so a read-only file is reported."""
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "sweep.sqlite").write_bytes((serial[0] / "sweep.sqlite").read_bytes())
    os.chmod(copy / "sweep.sqlite", 0o444)
    connect = sqlite3.connect
    modes = []

    def spy(database, *args, **kwargs):
        modes.append(str(database))
        return connect(database, *args, **kwargs)

    monkeypatch.setattr(sqlite3, "connect", spy)
    assert main(["report", str(copy), "--out", str(tmp_path / "report")]) == 0
    assert modes and all(m.endswith("?mode=ro") for m in modes)
    assert sorted(p.name for p in copy.iterdir()) == ["sweep.sqlite"]


@pytest.mark.slow
def test_ray_records_a_dying_and_a_hanging_task(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    tests = os.path.dirname(os.path.abspath(__file__))  # sweep_helpers, for Ray's workers
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (tests, os.environ.get("PYTHONPATH")) if p))
    args = [*MISBEHAVES, "--agent-grid", "how=die,hang,exit", "--backend", "ray", "--workers", "2"]
    # Generous: a Ray worker's start and imports count in a task's time, and under another
    # tenant's load 5 s timed out tasks that finish (the hanging one waits the limit out either way).
    assert main([*args, "--task-timeout", "20", "--out", str(tmp_path)]) == 0
    status = _by_status(tmp_path, 16)
    assert len(status["done"]) == 10
    errors = {r["agent"]: r["error"] for r in status["failed"]}
    assert "the worker died" in errors["sweep_helpers:Misbehaves[how=die]"]
    assert FAILURES["hang"].format(limit=20) in errors["sweep_helpers:Misbehaves[how=hang]"]
    assert "SystemExit: 4" in errors["sweep_helpers:Misbehaves[how=exit]"]
