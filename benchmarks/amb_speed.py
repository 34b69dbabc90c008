"""``fdd-bench speed --amb-detail`` (and ``amb-speed``): simulated samples per second of AMB-v0 on one core.

Times, side by side in one run, the plant physics alone (``AMB.simulate`` on blocks of one
decision interval with the noise it draws in its loop, compiled numba loop and plain numpy;
and numba without noise, the noise's cost) and the whole env step (physics plus the core's
faults, windows and reward) for the single env and the vector env at 1, 64
and 1024 copies; prints samples/s and the real-time factor (a real AMB runs at 100 kHz), each
the median of ``--repeats`` runs. The single env runs on through its episodes (resets
included); the vector env rows time the steps that follow the previous run's (the fault-free
stretch after a reset), and "whole episodes" two full episodes from a reset, faults and
restarts included: what a training loop sees. Also the first-call cost of the compiled loop, cold (empty
numba cache) and cached, each in a fresh interpreter.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import fdd_envs  # noqa: F401
from fdd_envs.amb.env import AMB
from fdd_envs.amb.physics import SIGNALS
from fdd_envs.core.rng import NormalStreams

AMB_ID = "fdd_envs/AMB-v0"
BATCHES = (1, 64, 1024)
_FIRST_CALL = (
    "import time; t = time.perf_counter(); import gymnasium as gym, fdd_envs; "
    "env = gym.make('fdd_envs/AMB-v0'); env.reset(seed=0); print(time.perf_counter() - t)"
)


def median_rate(run: Callable[[], int], repeats: int) -> tuple[float, float]:
    """Medians over ``repeats`` of samples per second of wall time and of this process's CPU
    time (on a shared machine the second is the fairer figure), ``run`` returning its samples."""
    run()  # warm: compiled code loaded, arrays allocated
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        n = run()
        wall.append(n / (time.perf_counter() - t0))
        cpu.append(n / max(time.process_time() - c0, 1e-9))
    return float(np.median(wall)), float(np.median(cpu))


def physics(batch: int, backend: str, samples: int, noisy: bool = True) -> Callable[[], int]:
    """Blocks of K samples through ``AMB.simulate`` alone: no faults; the noise (drawn in the
    plant's loop) at the default SNR, or none."""
    env = gym.make(AMB_ID, backend=backend, snr_db=None if not noisy else AMB.default_config()["snr_db"])
    plant, sigma = env.unwrapped.plant, env.unwrapped._sim.sigma
    K = 100
    steps = max(1, samples // (batch * K))
    exo = np.zeros((batch, K, 1))
    modes, values = np.zeros((batch, K, 5), np.int64), np.zeros((batch, K, 5))
    noise = NormalStreams.empty(batch, sigma)
    noise.restart(np.arange(batch), list(range(batch)))

    def run() -> int:
        state = plant.initial_state(batch)
        for _ in range(steps):
            state, _, _ = plant.simulate(state, exo, modes, values, noise)
        return steps * batch * K

    return run


def single_env(samples: int, K: int = 100) -> Callable[[], int]:
    env = gym.make(AMB_ID, decision_interval=K)
    env.reset(seed=0)
    action = np.zeros(5, np.int64)
    steps = max(1, samples // K)

    def run() -> int:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return steps * K

    return run


def _no_physics(state, r, modes, values, noise, P, sick=None):
    return state, np.zeros((*r.shape, len(SIGNALS)))


def vector_env(batch: int, samples: int, K: int = 100, physics: bool = True) -> Callable[[], int]:
    """The vector env; ``physics=False`` swaps the plant step for a no-op: what is left is
    the core's own cost, the ceiling for any plant."""
    env = gym.make_vec(AMB_ID, num_envs=batch, vectorization_mode="vector_entry_point", decision_interval=K)
    if not physics:
        env.unwrapped.plant._simulate = _no_physics
    env.reset(seed=0)
    actions = np.zeros((batch, 5), np.int64)
    steps = max(1, samples // (batch * K))

    def run() -> int:
        for _ in range(steps):
            env.step(actions)  # NEXT_STEP autoreset restarts finished copies
        return steps * batch * K

    return run


def vector_episodes(batch: int, episodes: int = 2, K: int = 100) -> Callable[[], int]:
    """Whole episodes of the vector env from a reset, its default random faults and all: the
    fault stretch, copies dropping (a touchdown ends an episode) and restarting out of step,
    the autoresets. Counts the samples simulated: a copy's final step re-shows its window."""
    env = gym.make_vec(AMB_ID, num_envs=batch, vectorization_mode="vector_entry_point", decision_interval=K)
    steps = episodes * (env.unwrapped.schema.episode_length // K + 1)
    actions = np.zeros((batch, 5), np.int64)
    seeds = iter(range(0, 10**9, batch))

    def run() -> int:
        env.reset(seed=next(seeds))
        n = batch * K
        for _ in range(steps):
            truncated = env.step(actions)[3]
            n += K * (batch - int(truncated.sum()))
        return n

    return run


def first_call_seconds() -> dict[str, float]:
    """Import, make, reset in a fresh interpreter: with an empty numba cache, then cached."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = {}
        for name in ("cold", "cached"):
            done = subprocess.run(
                [sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True
            )
            out[name] = float(done.stdout.strip())
        return out


def measure(repeats: int, samples: int) -> list[dict]:
    rows = []

    def add(what: str, copies: int, run: Callable[[], int]) -> None:
        wall, cpu = median_rate(run, repeats)
        rows.append({"what": what, "copies": copies, "samples_per_s": wall, "samples_per_cpu_s": cpu})
        print(f"{what:>22} x{copies:<5} {wall:10.3g} samples/s ({cpu:.3g} per CPU s)", file=sys.stderr)

    for b in BATCHES:
        add("physics numba", b, physics(b, "numba", samples))
    add("physics numba, no noise", BATCHES[-1], physics(BATCHES[-1], "numba", samples, noisy=False))
    for b in BATCHES:  # the plain-numpy reference is far slower at one copy: fewer samples
        add("physics numpy", b, physics(b, "numpy", max(b * 100, samples // 200 * (1 if b == 1 else 10))))
    add("single env", 1, single_env(samples // 4))
    for b in BATCHES:
        add("vector env", b, vector_env(b, samples))
    add("vector env, whole episodes", BATCHES[-1], vector_episodes(BATCHES[-1]))
    # The core's work per step (faults, noise, windows, reward) is fixed: a longer decision
    # interval spreads it over more samples.
    add("single env K=1000", 1, single_env(samples, 1000))
    add("vector env K=1000", 1024, vector_env(1024, samples * 2, 1000))
    add("core only (no-op plant)", 1024, vector_env(1024, samples, physics=False))
    return rows


def render(rows: list[dict], first: dict[str, float]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="AMB-v0 speed, one core (median of runs); real time = 100 kHz")
    for col in ("what", "copies", "samples/s", "x real time", "samples/CPU s", "x real time (CPU)"):
        table.add_column(col, justify="right")
    for r in rows:
        wall, cpu = r["samples_per_s"], r["samples_per_cpu_s"]
        table.add_row(r["what"], str(r["copies"]), f"{wall:.3g}", f"{wall / 1e5:.3g}", f"{cpu:.3g}", f"{cpu / 1e5:.3g}")
    console = Console(width=120)
    console.print(table)
    by = {(r["what"], r["copies"]): r["samples_per_s"] for r in rows}
    for b in BATCHES:
        console.print(
            f"numba / numpy physics at {b} copies (wall): {by['physics numba', b] / by['physics numpy', b]:.0f}x"
        )
    console.print(
        f"first make+reset in a fresh interpreter: {first['cold']:.2f} s cold (compiles), "
        f"{first['cached']:.2f} s with the numba cache"
    )


if __name__ == "__main__":  # the breakdown with the speed table: ``fdd-bench amb-speed``
    from benchmarks.cli import main

    sys.exit(main(["amb-speed", *sys.argv[1:]]))
