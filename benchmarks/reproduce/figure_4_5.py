"""Figure 4.5: distributed pattern recognition, classifier output and plant output per component."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

from benchmarks.plots import plot_diagnosis
from benchmarks.runner import run_episode, train
from fdd_envs import FaultSpec

WRITES_JSON = False  # the figure (PNG) is the output: no rows to write

ENV = "fdd_envs/SeriesPlant-v0"
#: Faults in both blocks, as in the dissertation's figures: an abrupt bias, then an incipient gain fault.
SCENARIO = [
    FaultSpec("tf1", "bias", onset=250, duration=250),
    FaultSpec("tf2", "gain", onset=600, duration=300, profile="incipient", rise=100),
]
AGENT, TITLE = "pattern", "Figure 4.5: distributed pattern recognition"


def plot_pattern_episode(diagnoser, path: Path, title: str, seed: int = 0) -> Path:
    """Play :data:`SCENARIO` with a trained diagnoser and draw it the dissertation's way."""
    record = run_episode(gym.make(ENV, disable_env_checker=True), diagnoser, SCENARIO, seed)
    return plot_diagnosis(record, diagnoser.schema, path, f"{title} (seed {seed})")


def figure(agent: str, title: str, out: Path | None) -> Path:
    name = title.split(":")[0].lower().replace(" ", "-").replace(".", "-")
    return plot_pattern_episode(train(agent, ENV, {}).diagnoser, (out or Path("results")) / f"{name}.png", title)


def run(args: argparse.Namespace) -> int:
    print(f"wrote {figure(AGENT, TITLE, args.out)}")
    return 0
