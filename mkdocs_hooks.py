"""MkDocs hooks: the pages that are generated rather than written.

- ``<!-- cli-reference -->`` becomes every ``fdd-bench`` subcommand's ``--help``, from the
  argparse parser itself (so the reference cannot drift from the code);
- ``<!-- scorecard: FILE -->`` becomes the markdown of a suite score card, from the JSON that
  ``fdd-bench suite`` wrote (``FILE`` relative to ``docs/``), with its date and versions;
- env frames are rendered into ``docs/generated/`` before the build, for the env pages.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from datetime import UTC, datetime
from pathlib import Path

DOCS = Path(__file__).resolve().parent / "docs"
GENERATED = DOCS / "generated"


def on_pre_build(config, **kwargs) -> None:
    GENERATED.mkdir(exist_ok=True)
    _frames()


def on_page_markdown(markdown: str, page, config, files) -> str:
    if "<!-- cli-reference -->" in markdown:
        markdown = markdown.replace("<!-- cli-reference -->", _cli_reference())
    return re.sub(r"<!-- scorecard: (\S+) -->", lambda m: _scorecard(DOCS / m.group(1)), markdown)


def _cli_reference() -> str:
    from benchmarks.cli import build_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal's width: a fixed one here
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parts = ["```text", parser.format_help().rstrip(), "```"]
    seen: set[int] = set()
    for name, child in sub.choices.items():
        if id(child) in seen:  # an alias (amb-speed for speed): documented under its command
            continue
        seen.add(id(child))
        parts += [f"## `fdd-bench {name}`", "", "```text", child.format_help().rstrip(), "```", ""]
    return "\n".join(parts)


def _scorecard(path: Path) -> str:
    from benchmarks.suite.report import markdown

    cards = json.loads(path.read_text())
    started = cards.get("started")
    when = datetime.fromtimestamp(started, UTC).strftime("%Y-%m-%d") if started else "unknown date"
    versions = ", ".join(f"{k} {v}" for k, v in cards.get("versions", {}).items())
    text = markdown(cards).replace("## suite", "### suite", 1)
    return f"*Run on {when}; {versions}. Source: `{path.relative_to(DOCS)}`.*\n\n{text}"


def _frames() -> None:
    """One rendered frame per env, as its page shows it."""
    import gymnasium as gym
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fdd_envs
    from fdd_envs import FaultSpec

    shots = {
        "seriesplant.png": ("fdd_envs/SeriesPlant-v0", [FaultSpec("tf2", "gain", onset=400, magnitude=1.5)], 600),
        "amb.png": ("fdd_envs/AMB-v0", [FaultSpec("act1", "short_circuit", onset=6000)], 80),
        "intruderwall.png": ("fdd_envs/IntruderWall-v0", [FaultSpec("pos2", "colour_mismatch")], 1),
    }
    for name, (env_id, faults, steps) in shots.items():
        target = GENERATED / name
        if target.exists():
            continue
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0, options={"faults": faults})
        labels = np.zeros(len(env.unwrapped.components), np.int64)
        for _ in range(steps):
            env.step(labels)
        plt.imsave(target, env.render())
        env.close()
    del fdd_envs
