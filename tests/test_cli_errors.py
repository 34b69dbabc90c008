"""Bad input to fdd-bench: every invocation below exits 2 with one line on stderr, no traceback,
and before any work (training is patched to fail the test if it is reached where it must not be)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import benchmarks.cli.run
import benchmarks.cli.sweep
from benchmarks.cli import main

UNWRITABLE = Path("/sys/fdd-bench-test")  # not even root may write there
needs_sys = pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs a read-only /sys")


@pytest.fixture
def place(tmp_path: Path) -> dict[str, str]:
    """Paths of the cases: a file, a folder, a file inside a folder where a file is wanted, garbage."""
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    (tmp_path / "out" / "results.json").mkdir(parents=True)
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "sweep.sqlite").write_bytes(b"no database" * 50)
    (tmp_path / "garbage" / "config.json").write_text("{oops")
    (tmp_path / "bad.json").write_text("[1, 2")
    return {k: str(tmp_path / k) for k in ("file", "dir", "out", "garbage", "bad.json")} | {"tmp": str(tmp_path)}


# (argv, message regex); {file}, {dir}, {out}, {garbage}, {bad.json}, {tmp} are the fixture's paths.
CASES = [
    # run: arguments
    (["run", "--env", "Nope-v0"], "unknown env 'Nope-v0'"),
    (["run", "--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["run", "--seeds", "x"], "invalid int value: 'x'"),
    (["run", "--budget", "0"], "--budget must be >= 1, got 0"),
    (["run", "--faults", "tf1.drift"], "component 'tf1' has no mode 'drift'"),
    (["run", "--faults", "tf1"], "fault 'tf1' must be written component.mode"),
    (["run", "--faults", ","], "the fault list is empty"),
    (["run", "--snr", "-4"], r"snr_db must be in \[0, 200\], got -4"),
    (["run", "--snr", "nan"], "snr_db must be a finite number, got nan"),
    (["run", "--agent", "nope"], "unknown diagnoser 'nope'"),
    (["run", "--agent", "nomodule:Nope"], "cannot import module 'nomodule'"),
    (["run", "--agent-param", "windoww=3"], "does not take these parameters"),
    (["run", "--agent-param", "false_alarm_rate=abc"], "false_alarm_rate must be a number, got 'abc'"),
    (["run", "--agent-param", "cap=0.5"], r"cap must be in \[1, inf\], got 0.5"),
    (["run", "--agent", "intruder"], "the intruder diagnoser plays fdd_envs/IntruderWall-v0 only, not SeriesPlant"),
    (["run", "--agent", "sb3:{tmp}/none"], "holds no saved diagnoser"),
    (["run", "--agent", "sb3:{garbage}"], r"config.json is not valid JSON: Expecting property name"),
    # run: env parameters
    (["run", "--env-param", "oops"], "--env-param takes key=value, got 'oops'"),
    (["run", "--env-param", "episode_lenght=10"], "unknown SeriesPlant option 'episode_lenght'"),
    (["run", "--env-param", "reward=5"], "SeriesPlant option 'reward' must be a dict of false_alarm, missed; got 5"),
    (["run", "--env-param", "params=5"], "SeriesPlant option 'params' must be a dict"),
    (["run", "--env-param", "random_faults=5"], "SeriesPlant option 'random_faults' must be a dict"),
    (["run", "--env-param", 'params={"num2": 5}'], "params.num2 must be a list of coefficients"),
    (["run", "--env-param", 'params={"k1": 1e308}'], r"params.k1 must be in \[-1e\+06, 1e\+06\], got 1e\+308"),
    (["run", "--env-param", 'params={"k1": -2, "a1": Infinity}'], "params.a1 must be a finite number, got inf"),
    (["run", "--env-param", 'params={"dt": NaN}'], "params.dt must be a finite number, got nan"),
    (["run", "--env-param", 'params={"den2": [1, -2, 3]}'], "must give a stable G2"),
    (
        ["run", "--env-param", "episode_length=100000000000"],
        r"episode_length must be in \[2, 1e\+07\], got 100000000000",
    ),
    (["run", "--env-param", "decision_interval=7"], "must be a multiple of decision_interval 7"),
    (["run", "--env-param", "faults=5"], "faults must be a list of FaultSpecs or dicts, got 5"),
    (
        ["run", "--env", "fdd_envs/AMB-v0", "--env-param", 'params={"mass": 1e-300}'],
        r"params.mass must be in \[0.01, 1000\]",
    ),
    (["run", "--env", "fdd_envs/AMB-v0", "--env-param", 'params={"k_c": 1e300}'], r"params.k_c must be in"),
    (
        ["run", "--env", "fdd_envs/AMB-v0", "--env-param", 'params={"dt": 0.001}'],
        r"params.dt must be in \[1e-08, 0.0001\]",
    ),
    (
        ["run", "--env", "fdd_envs/IntruderWall-v0", "--env-param", "light=sunny"],
        "light must be one of .*'random'; got 'sunny'",
    ),
    # run: outputs, refused before the training
    (["run", "--out", "{file}"], "--out .*/file is a file, not a folder"),
    (["run", "--out", "{out}"], "--out .*/out/results.json is a folder; give a file name"),
    (["run", "--out", str(UNWRITABLE)], "--out /sys/fdd-bench-test cannot be written: /sys: Permission denied"),
    (["run", "--json", "{dir}"], "--json .*/dir is a folder; give a file name"),
    (["run", "--json", "{file}/r.json"], "--json .*/file/r.json: .*/file is a file, so no file can be made under it"),
    (["run", "--json", f"{UNWRITABLE}/r.json"], "--json /sys/fdd-bench-test/r.json cannot be written"),
    # train
    (["train", "--timesteps", "0"], "--timesteps must be >= 1, got 0"),
    (["train", "--timesteps", "10", "--eval-every", "0"], "--eval-every must be >= 1, got 0"),
    (["train", "--timesteps", "10", "--out", "{file}"], "--out .*/file is a file, not a folder"),
    (["train", "--timesteps", "10", "--out", str(UNWRITABLE)], "cannot be written: /sys: Permission denied"),
    (["train", "--timesteps", "10", "--window", "3"], "window must be >= decision_interval 10, got 3"),
    (["train", "--timesteps", "10", "--agent-param", "gamma=abc"], "gamma must be a number, got 'abc'"),
    # sweep
    (["sweep", "--out", "{file}"], "--out .*/file is a file, not a folder"),
    (["sweep", "--out", str(UNWRITABLE)], "cannot be written: /sys: Permission denied"),
    (["sweep", "--out", "{garbage}"], "sweep.sqlite cannot be read as a sweep store: file is not a database"),
    (["sweep", "--out", "{dir}", "--root-seed", "-1"], "--root-seed must be >= 0, got -1"),
    (["sweep", "--out", "{dir}", "--task-timeout", "0"], "--task-timeout must be a positive number of seconds, got 0"),
    (
        ["sweep", "--out", "{dir}", "--task-timeout", "nan"],
        "--task-timeout must be a positive number of seconds, got nan",
    ),
    (["sweep", "--out", "{dir}", "--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["sweep", "--out", "{dir}", "--workers", "0"], "--workers must be >= 1, got 0"),
    (["sweep", "--out", "{dir}", "--agent-grid", "k"], "--agent-grid takes KEY=V1,V2,..., got 'k'"),
    (["sweep", "--out", "{dir}", "--backend", "gpu"], "invalid choice: 'gpu'"),
    (
        ["sweep", "--out", "{dir}", "--magnitude", "20"],
        r"--magnitude 20.0 gives tf1.bias magnitude 8, outside \[-4, 4\]",
    ),
    (["sweep", "--out", "{dir}", "--agent-param", "nope=1"], r"agent parameters \['nope'\] are taken by none"),
    (["sweep"], "the following arguments are required: --out"),
    # report, compare
    (["report", "{tmp}/none"], "holds no sweep"),
    (["report", "{garbage}"], "cannot be read as a sweep store: file is not a database"),
    (["report", "{garbage}", "--out", "{file}"], "--out .*/file is a file, not a folder"),
    (["compare", "{dir}", "{dir}", "--out", "{dir}"], "--out .*/dir is a folder; give a file name"),
    # reproduce and the others
    (["reproduce", "table-4.3", "--json", "{dir}"], "--json .*/dir is a folder; give a file name"),
    (["reproduce", "figure-4.5", "--json", "{tmp}/f.json"], "unrecognized arguments: --json"),
    (["reproduce", "figure-5.7", "--from", "{bad.json}"], r"--from .*/bad.json is not valid JSON: Expecting"),
    (["reproduce", "table-4.1", "--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["reproduce", "table-9.9"], "invalid choice: 'table-9.9'"),
    (["amb-speed", "--json", "{dir}"], "--json .*/dir is a folder; give a file name"),
    (["amb-signatures", "--out", "{file}"], "--out .*/file is a file, not a folder"),
    (["fly"], "invalid choice: 'fly'"),
    ([], "the following arguments are required: command"),
]


@pytest.fixture
def no_work(monkeypatch):
    """Training or a sweep's run would mean the input was not refused first."""

    def work(*args, **kwargs):
        raise AssertionError("the work began before the input was refused")

    for module, name in ((benchmarks.cli.run, "evaluate"), (benchmarks.cli.sweep, "run_tasks")):
        monkeypatch.setattr(module, name, work)
    monkeypatch.setattr("agents.rl.sb3.Sb3Diagnoser.train", work)
    monkeypatch.setattr("agents.cusum.CusumDiagnoser.train", work)
    monkeypatch.setattr("benchmarks.reproduce.chapter4.run", work)


@pytest.mark.parametrize(("argv", "message"), CASES, ids=[" ".join(a) or "no-args" for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_no_work(argv, message, place, no_work, capsys):
    if any(str(UNWRITABLE) in a for a in argv) and not Path("/sys").is_dir():
        pytest.skip("needs a read-only /sys")
    for key, path in place.items():
        argv = [a.replace(f"{{{key}}}", path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("fdd-bench: error: ")
    assert re.search(message, lines[0]), lines[0]


def test_there_are_at_least_40_cases():
    assert len(CASES) >= 40 and len({json.dumps(a) for a, _ in CASES}) == len(CASES)
