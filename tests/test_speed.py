"""``fdd-bench speed --quick``: every row and its reference in the table and the JSON (the
shape only: its figures come from runs far too short to mean anything)."""

import json

import numpy as np

from benchmarks.cli import build_parser, main


def test_speed_quick_prints_and_writes_every_row(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["speed", "--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    rows = {r["what"].split(",")[0]: r for r in data["rows"]}
    assert list(rows) == [
        "SeriesPlant-v0 step",
        "AMB-v0 single env",
        "IntruderWall-v0 game",
        "AMB-v0 vector env",
        "bank on AMB-v0",
        "pattern on AMB-v0",
        "cusum on SeriesPlant-v0",
        "sb3-ppo training on SeriesPlant-v0",
        "sb3-ppo training on SeriesPlant-v0 (beside its spaces alone)",
        "process backend",
    ]
    for what in (
        "SeriesPlant-v0 step",
        "AMB-v0 single env",
        "AMB-v0 vector env",
        "bank on AMB-v0",
        "pattern on AMB-v0",
        "cusum on SeriesPlant-v0",
        "process backend",
    ):
        row = rows[what]
        assert row["reference"] and all(row[k] > 0 for k in ("value", "value_cpu", "reference_value", "ratio"))
    assert rows["SeriesPlant-v0 step"]["reference"] == "CartPole-v1 step"
    assert "render mode" in rows["AMB-v0 single env"]["reference"]
    assert rows["AMB-v0 single env"]["unit"] == rows["bank on AMB-v0"]["unit"] == "x real time"
    assert rows["pattern on AMB-v0"]["unit"] == "x real time"
    assert "CartPoleVectorEnv" in rows["AMB-v0 vector env"]["reference"]
    assert rows["process backend"]["reference"] == "serial backend" and rows["process backend"]["unit"] == "tasks/s"
    ppo = rows["sb3-ppo training on SeriesPlant-v0"]  # rates from the difference of two short runs
    assert ppo["reference"].startswith("SB3 PPO on CartPole-v1") and ppo["unit"] == "timesteps/s"
    assert all(np.isfinite(ppo[k]) for k in ("value", "reference_value", "ratio"))
    twin = rows["sb3-ppo training on SeriesPlant-v0 (beside its spaces alone)"]
    assert twin["reference"].startswith("SB3 PPO, same settings, on an env of its spaces") and twin["ratio"] > 0
    assert rows["IntruderWall-v0 game"]["unit"] == "games/s" and rows["IntruderWall-v0 game"]["value"] > 0
    assert data["quick"] and len(data["load_before"]) == len(data["load_after"]) == 3
    printed = capsys.readouterr().out
    assert "CartPole-v1 step" in printed and "load average (1, 5, 15 min): before" in printed


def test_amb_speed_is_the_speed_command():
    parser = build_parser()
    alias, command = parser.parse_args(["amb-speed", "--repeats", "3"]), parser.parse_args(["speed"])
    assert alias.func is command.func and alias.repeats == 3 and alias.samples == command.samples


def test_the_spaces_twin_is_an_env_of_those_spaces_and_nothing_else():
    from gymnasium import spaces
    from gymnasium.utils.env_checker import check_env

    from benchmarks.speed import SpacesTwin

    env = SpacesTwin(spaces.Box(-1.0, 1.0, (7,)), spaces.MultiDiscrete([3, 2]), length=5)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    ends = [env.step(env.action_space.sample())[3] for _ in range(5)]
    assert ends == [False] * 4 + [True]
