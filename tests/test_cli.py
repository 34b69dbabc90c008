"""fdd-bench as a user runs it: in a subprocess, with their own diagnoser."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from benchmarks.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_diagnoser() -> str:
    """README's own example diagnoser: the python block of its "Your own diagnoser" section."""
    section = README.read_text().split("## Your own diagnoser", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


USER_DIAGNOSER = readme_diagnoser()


def run_cli(*args, cwd=None, env_extra=None):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.run(
        [sys.executable, "-m", "benchmarks.cli", *args], capture_output=True, text=True, cwd=cwd, env=env
    )


@pytest.fixture
def user_dir(tmp_path: Path) -> Path:
    (tmp_path / "mymodule.py").write_text(USER_DIAGNOSER)
    return tmp_path


def test_custom_diagnoser_runs_through_the_cli(user_dir):
    out = user_dir / "res.json"
    proc = run_cli("run", "--agent", "mymodule:MyDiagnoser", "--seeds", "1", "--faults", "tf1.bias", "--json", str(out),
                   cwd=user_dir, env_extra={"PYTHONPATH": f"{user_dir}{os.pathsep}{os.getcwd()}"})  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["agent"] == "mymodule:MyDiagnoser" and result["seeds"] == [0]
    healthy, bias = result["rows"]
    assert healthy["mode"] == "healthy" and healthy["false_alarm_rate"] == 0.0
    assert (bias["component"], bias["mode"], bias["runs"], bias["detected_runs"]) == ("tf1", "bias", 1, 0)
    assert bias["detection_delay"] is None and bias["diagnostic_accuracy"] == 0.0


def test_readmes_diagnoser_keeps_one_contract_from_python(user_dir, monkeypatch):
    """README's example fits on what the CLI passes (an EnvMaker and a Budget) and on what a user
    passes from Python (an env id: it called ``env()`` on the string, a factory)."""
    monkeypatch.syspath_prepend(str(user_dir))
    monkeypatch.delitem(sys.modules, "mymodule", raising=False)
    from agents import Budget, EnvMaker, make_diagnoser

    for env, budget in (("fdd_envs/SeriesPlant-v0", None), (EnvMaker("fdd_envs/SeriesPlant-v0"), Budget())):
        diagnoser = make_diagnoser("mymodule:MyDiagnoser").fit(env, budget)
        assert diagnoser.n == 2
    diagnoser = make_diagnoser("mymodule:MyDiagnoser").fit(lambda **kw: gym.make("fdd_envs/AMB-v0", **kw))
    assert diagnoser.n == 5
    diagnoser.reset()
    assert diagnoser.predict(np.zeros((100, 8))).tolist() == [0] * 5


def test_entry_point_diagnoser(user_dir):
    dist = user_dir / "mypkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mypkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[fdd_bench.diagnosers]\nmine = mymodule:MyDiagnoser\n")
    extra = {"PYTHONPATH": f"{user_dir}{os.pathsep}{os.getcwd()}"}
    listed = run_cli("list", cwd=user_dir, env_extra=extra)
    assert listed.returncode == 0 and "mine" in listed.stdout and "mymodule:MyDiagnoser" in listed.stdout
    ran = run_cli("run", "--agent", "mine", "--seeds", "1", "--faults", "tf2.gain", cwd=user_dir, env_extra=extra)
    assert ran.returncode == 0, ran.stderr


def test_run_writes_json_png_and_table(tmp_path, capsys):
    assert (
        main(["run", "--agent", "cusum", "--seeds", "2", "--faults", "tf1.bias,tf2.gain", "--out", str(tmp_path)]) == 0
    )
    printed = capsys.readouterr().out
    assert "tf1.bias" in printed and "healthy" in printed
    result = json.loads((tmp_path / "results.json").read_text())
    assert result["env"] == "fdd_envs/SeriesPlant-v0" and result["snr_db"] == 60.0
    rows = {r["scenario"]: r for r in result["rows"]}
    assert set(rows) == {"healthy", "tf1.bias", "tf2.gain"}
    for key in (
        "runs",
        "detected_runs",
        "detection_delay",
        "isolation_delay",
        "diagnostic_accuracy",
        "false_positives",
    ):
        assert key in rows["tf1.bias"]
    assert rows["tf1.bias"]["detected_runs"] == 2
    assert (tmp_path / "episode.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--env", "Nope-v0"], "unknown env 'Nope-v0'"),
        (["run", "--seeds", "0"], "--seeds must be >= 1"),
        (["run", "--seeds", "x"], "invalid int value"),
        (["run", "--faults", "tf1.drift"], "no mode 'drift'"),
        (["run", "--snr", "-4"], r"snr_db must be in \[0, 200\]"),
        (["run", "--agent", "nope"], "unknown diagnoser 'nope'"),
        (["run", "--agent-param", "windoww=3"], "does not take these parameters"),
        (["run", "--env-param", "oops"], "--env-param takes key=value"),
        (["run", "--env-param", "episode_lenght=10"], "unknown SeriesPlant option 'episode_lenght'"),
        (["fly"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, message):
    proc = run_cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("fdd-bench: error:")
    import re

    assert re.search(message, lines[0]), lines[0]


def test_list_shows_envs_and_diagnosers():
    proc = run_cli("list", env_extra={"COLUMNS": "200"})  # a wide table: no wrapped ids or modes
    assert proc.returncode == 0
    for text in ("SeriesPlant", "tf1", "healthy, bias, gain", "cusum", "always-healthy"):
        assert text in proc.stdout


class InterruptsOnTheThirdEpisode:
    """Stands in for a user pressing Ctrl-C part-way through a run."""

    episodes = 0

    def fit(self, env, budget=None):
        pass

    def reset(self):
        type(self).episodes += 1
        if type(self).episodes == 3:
            raise KeyboardInterrupt

    def predict(self, obs):
        return [0, 0]


def test_an_interrupt_keeps_the_finished_rows(tmp_path):
    code = main(
        [
            "run",
            "--agent",
            f"{__name__}:InterruptsOnTheThirdEpisode",
            "--seeds",
            "1",
            "--json",
            str(tmp_path / "r.json"),
        ]
    )
    assert code == 130
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["complete"] is False
    assert [r["scenario"] for r in result["rows"]] == ["healthy", "tf1.bias"]
