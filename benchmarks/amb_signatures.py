"""``fdd-bench amb-signatures``: the 13 AMB-v0 faults beside the healthy run, as one figure.

Each row is a fault at its default magnitude (onset 6000, to the episode's end, noise-free, the
episode run on after a touchdown); the columns are the signals a diagnoser tells the faults
apart by: position, coil currents, amplifier voltages, commands. The healthy run is grey.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import fdd_envs  # noqa: F401
from benchmarks.results import check_output
from fdd_envs import FaultSpec

AMB_ID = "fdd_envs/AMB-v0"
COLUMNS = (("x_m", 1e6, "um"), ("i1", 1, "A"), ("i2", 1, "A"), ("v1", 1, "V"), ("v2", 1, "V"), ("u1", 1, "V"))


def episode(env: gym.Env, faults: list[FaultSpec]) -> np.ndarray:
    """Signals of one whole episode, ``(T, n_signals)``."""
    obs, _ = env.reset(seed=0, options={"faults": faults})
    K = env.unwrapped.schema.decision_interval
    rows, done = [obs[-K:]], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(np.zeros(5, np.int64))
        done = terminated or truncated
        if not done:
            rows.append(obs[-K:])
    return np.concatenate(rows).astype(np.float64)


def plot(out: Path, start: int = 5000) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    env = gym.make(AMB_ID, snr_db=None, terminate_on_touchdown=False)
    schema = env.unwrapped.schema
    faults = [(c.name, f.name) for c in schema.components for f in c.faults]
    healthy = episode(env, [])
    t = np.arange(len(healthy))[start:] * schema.dt * 1e3
    cols = schema.signal_index([c[0] for c in COLUMNS])
    fig = Figure(figsize=(2.6 * len(COLUMNS), 1.5 * len(faults)), dpi=80)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(faults), len(COLUMNS), sharex=True, squeeze=False)
    for row, (component, mode) in enumerate(faults):
        faulty = episode(env, [FaultSpec(component, mode, onset=6000, duration=9000)])
        for col, ((name, scale, unit), k) in enumerate(zip(COLUMNS, cols, strict=True)):
            ax = axes[row, col]
            ax.plot(t, healthy[start:, k] * scale, color="0.6", lw=1)
            ax.plot(t, faulty[start:, k] * scale, color="tab:red", lw=1)
            ax.axvline(6000 * schema.dt * 1e3, color="k", ls=":", lw=0.8)
            if row == 0:
                ax.set_title(f"{name} [{unit}]")
            if col == 0:
                ax.set_ylabel(f"{component}\n{mode}", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [ms]")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "amb_signatures.png"
    fig.savefig(path)
    return path


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("amb-signatures", help="plot the 13 AMB-v0 faults beside the healthy run (PNG)")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="folder (default results)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_output(args.out, "--out", folder=True)
    print(f"wrote {plot(args.out)}")
    return 0
