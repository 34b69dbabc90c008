"""``fdd-bench speed`` (alias ``amb-speed``): the everyday loop's speed beside a reference, in one run.

Each row of the speed table with its reference measured in the same run:

- ``SeriesPlant-v0`` single-env step via ``gym.make`` (its default wrappers), against
  ``CartPole-v1``'s step: steps/s and their ratio;
- ``AMB-v0`` single env at K=100: samples/s as a multiple of real time (the plant's own ``dt``),
  against the same env with a render mode, which calls the plant once a decision rather than once
  a run of decisions alike;
- ``IntruderWall-v0`` games via ``gym.make`` (a reset and its few steps), games/s;
- the ``AMB-v0`` vector env of 1024 copies, samples/s, against gymnasium's ``CartPoleVectorEnv``
  of 1024 copies, steps/s (one AMB step is K samples);
- the band bank on ``AMB-v0`` (the suite's preset): ``predict_episode`` over played episodes
  (what the runner and the suite call) as a multiple of real time per core, against its
  step-by-step ``predict``; and the CUSUM diagnoser's on ``SeriesPlant-v0`` likewise, in samples/s;
- ``fdd-bench train --agent sb3-ppo``'s training on ``SeriesPlant-v0`` against SB3's PPO on
  ``CartPole-v1`` with the same PPO settings and number of envs, timesteps/s; and against SB3's
  PPO on an env with the diagnoser's observation and action spaces and no plant behind them
  (what learning those spaces costs, whatever the env);
- the process backend with 2 workers against the serial one on a CPU-bound sweep (long
  ``AMB-v0`` episodes of the ``random`` diagnoser): tasks per wall second (what a user waits) and
  per CPU second of the tasks themselves (the work), their ratios.

A figure is the median of ``--repeats`` runs of about ``--seconds`` each; a row's runs alternate
with its reference's, so a change of the machine's load falls on both. Wall and CPU time of this
process are both kept: the machine may be shared, and the ratios are taken on CPU time (the
wall-time ones beside them); the load average before and after the run is printed with them.
``--amb-detail`` adds the AMB breakdown (physics alone, numpy and numba, 1/64/1024 copies, the
first call) that ``amb-speed`` printed before; ``amb-speed`` still prints it, after the table. ``--quick`` is a small run to check the output's
shape: its figures mean nothing.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fdd_envs  # noqa: F401
from benchmarks.results import check_output, write_json

SERIES_ID, AMB_ID, CARTPOLE_ID = "fdd_envs/SeriesPlant-v0", "fdd_envs/AMB-v0", "CartPole-v1"
INTRUDER_ID = "fdd_envs/IntruderWall-v0"
COPIES = 1024
AMB_K = 100

Runner = Callable[[int], int]  # run(n) does n units of work and returns what it counts (steps, samples)


def _timed(run: Runner, n: int) -> tuple[int, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    count = run(n)
    return count, time.perf_counter() - t0, time.process_time() - c0


def size_for(run: Runner, seconds: float) -> int:
    """The ``n`` for which ``run(n)`` takes about ``seconds`` of wall time (its first call warms it)."""
    n = 1
    _timed(run, n)  # compiled code loaded, arrays allocated
    while True:
        _, wall, _ = _timed(run, n)
        if wall >= min(0.05, seconds / 4) or n >= 1 << 30:
            return max(1, round(n * seconds / max(wall, 1e-9)))
        n *= 4


def paired_rates(runs: dict[str, Runner], repeats: int, seconds: float) -> dict[str, dict[str, float]]:
    """Per runner the medians over ``repeats`` of its count per wall second and per CPU second,
    the runners' repeats interleaved."""
    sizes = {name: size_for(run, seconds) for name, run in runs.items()}
    wall: dict[str, list[float]] = {name: [] for name in runs}
    cpu: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            count, w, c = _timed(run, sizes[name])
            wall[name].append(count / max(w, 1e-9))
            cpu[name].append(count / max(c, 1e-9))
    return {name: {"wall": float(np.median(wall[name])), "cpu": float(np.median(cpu[name]))} for name in runs}


# -- what is timed ------------------------------------------------------------------------------
def single_steps(env_id: str, **kwargs: Any) -> Runner:
    """Steps of one env made by ``gym.make`` with its default wrappers, on through its episodes
    (the resets counted in), the actions drawn beforehand from its action space."""
    env, actions = _env_and_actions(env_id, **kwargs)

    def run(n: int) -> int:
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i & 255])
            if terminated or truncated:
                env.reset()
        return n

    return run


def _env_and_actions(env_id: str, **kwargs: Any) -> tuple[gym.Env, list[Any]]:
    """An env made by ``gym.make`` (its default wrappers), reset, and 256 actions drawn
    beforehand from its action space (so that drawing them is not timed)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    return env, [env.action_space.sample() for _ in range(256)]


def games(env_id: str, **kwargs: Any) -> Runner:
    """Whole episodes (a reset and its steps until the end) of one env made by ``gym.make``:
    the intruder game's unit of work, a few steps each."""
    env, actions = _env_and_actions(env_id, **kwargs)

    def run(n: int) -> int:
        for g in range(n):
            env.reset()
            for i in range(1 << 16):
                _, _, terminated, truncated, _ = env.step(actions[(g + i) & 255])
                if terminated or truncated:
                    break
        return n

    return run


def vector_steps(env_id: str, copies: int, per_step: int, **kwargs: Any) -> Runner:
    """Steps of ``copies`` copies in one vector env (its own autoreset), counting ``per_step``
    per copy and step (1: steps; K: samples)."""
    env = gym.make_vec(env_id, num_envs=copies, vectorization_mode="vector_entry_point", **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(16)]

    def run(n: int) -> int:
        for i in range(n):
            env.step(actions[i & 15])
        return n * copies * per_step

    return run


def played_episodes(env_id: str, episodes: int, **kwargs: Any) -> list[np.ndarray]:
    """The signals of ``episodes`` episodes of the env's own random scenarios, labelled healthy."""
    from agents import EnvMaker
    from agents.baselines import AlwaysHealthy
    from benchmarks.runner import run_episode

    healthy = AlwaysHealthy().fit(EnvMaker(env_id, **kwargs))
    env = gym.make(env_id, disable_env_checker=True, **kwargs)
    records = [run_episode(env, healthy, None, seed=1000 + i, batch=False) for i in range(episodes)]
    return [r.signals[: r.length] for r in records]


def diagnosis_runners(diagnoser: Any, episodes: list[np.ndarray]) -> dict[str, Runner]:
    """A fitted diagnoser over played episodes in turn, counting samples: ``batch``, its
    ``predict_episode`` (what the runner and the suite call), and ``steps``, ``predict`` a
    decision at a time (what they called before, and the labels it must equal)."""
    K = diagnoser.schema.decision_interval

    def batch(n: int) -> int:
        samples = 0
        for i in range(n):
            signals = episodes[i % len(episodes)]
            diagnoser.predict_episode(signals)
            samples += len(signals) // K * K
        return samples

    def steps(n: int) -> int:
        samples = 0
        for i in range(n):
            signals = episodes[i % len(episodes)]
            diagnoser.reset()
            for b in range(len(signals) // K):
                diagnoser.predict(signals[b * K : (b + 1) * K])
            samples += len(signals) // K * K
        return samples

    return {"batch": batch, "steps": steps}


def bank_runners(quick: bool) -> tuple[dict[str, Runner], float]:
    """The suite's band bank on AMB-v0 (its preset), fitted, over played episodes; and the
    plant's ``dt``. ``quick``: shorter episodes and a bank fitted in a fraction of the time."""
    from agents import EnvMaker
    from agents.bank import ModelBankDiagnoser
    from agents.presets import preset

    kwargs: dict[str, Any] = {"episode_length": 8000, "fault_onset": 6000, "fault_duration": 1500} if quick else {}
    params = preset("bank", "AMB") | ({"band_episodes": 2, "epochs": 0} if quick else {})
    bank = ModelBankDiagnoser(**params).fit(EnvMaker(AMB_ID, **kwargs))
    return diagnosis_runners(bank, played_episodes(AMB_ID, 1 if quick else 4, **kwargs)), bank.schema.dt


def pattern_runners(quick: bool) -> tuple[dict[str, Runner], float]:
    """Pattern recognition on AMB-v0 (the suite's preset), fitted, over played episodes; and
    the plant's ``dt``. ``quick``: shorter episodes and a small training."""
    from agents import EnvMaker
    from agents.pattern import PatternDiagnoser
    from agents.presets import preset

    kwargs: dict[str, Any] = {"episode_length": 8000, "fault_onset": 6000, "fault_duration": 1500} if quick else {}
    small = {"episodes": 2, "epochs": 20, "classifier_epochs": 20, "max_rows": 200, "spread_factor": 1}
    pattern = PatternDiagnoser(**preset("pattern", "AMB") | (small if quick else {}))
    pattern.fit(EnvMaker(AMB_ID, **kwargs))
    return diagnosis_runners(pattern, played_episodes(AMB_ID, 1 if quick else 4, **kwargs)), pattern.schema.dt


def cusum_runners(quick: bool) -> dict[str, Runner]:
    """The CUSUM diagnoser on SeriesPlant-v0, fitted, over played episodes."""
    from agents.cusum import CusumDiagnoser

    cusum = CusumDiagnoser().fit(SERIES_ID)
    return diagnosis_runners(cusum, played_episodes(SERIES_ID, 1 if quick else 8))


# -- the table ----------------------------------------------------------------------------------
def _row(what: str, unit: str, value: dict, reference: str | None = None, ref: dict | None = None, **extra) -> dict:
    row: dict[str, Any] = {"what": what, "unit": unit, "value": value["wall"], "value_cpu": value["cpu"]}
    if reference is not None and ref is not None:
        row |= {
            "reference": reference,
            "reference_value": ref["wall"],
            "reference_cpu": ref["cpu"],
            "ratio": value["cpu"] / ref["cpu"],
            "ratio_wall": value["wall"] / ref["wall"],
        }
    return row | extra


def measure(repeats: int, seconds: float, quick: bool, log: Callable[[str], None]) -> list[dict]:
    rows = []
    log("SeriesPlant-v0 and CartPole-v1 single-env steps")
    r = paired_rates({"series": single_steps(SERIES_ID), "cartpole": single_steps(CARTPOLE_ID)}, repeats, seconds)
    rows.append(
        _row(
            "SeriesPlant-v0 step, gym.make (K=1)",
            "steps/s",
            r["series"],
            "CartPole-v1 step",
            r["cartpole"],
            target="ratio >= 1",
        )
    )

    log("AMB-v0 single env, K=100")
    amb = gym.make(AMB_ID)
    dt = amb.unwrapped.schema.dt
    amb.close()
    # The reference: the same env with a render mode, whose single env keeps the plant's state after
    # every decision and so calls the plant once a decision (else once a run of decisions alike).
    runs = {
        "amb": _samples(single_steps(AMB_ID, decision_interval=AMB_K), AMB_K),
        "per_decision": _samples(single_steps(AMB_ID, decision_interval=AMB_K, render_mode="rgb_array"), AMB_K),
    }
    r = paired_rates(runs, repeats, seconds)
    rows.append(
        _row(
            "AMB-v0 single env, K=100",
            "x real time",
            _scaled(r["amb"], dt),
            "the same env with a render mode (a plant call per decision)",
            _scaled(r["per_decision"], dt),
            samples_per_s=r["amb"]["wall"],
            samples_per_cpu_s=r["amb"]["cpu"],
            target=">= 30",
        )
    )

    log("IntruderWall-v0 games, gym.make")
    r = paired_rates({"intruder": games(INTRUDER_ID)}, repeats, seconds)
    rows.append(_row("IntruderWall-v0 game, gym.make (reset and its steps)", "games/s", r["intruder"]))

    copies = 32 if quick else COPIES
    log(f"AMB-v0 vector env and CartPoleVectorEnv, {copies} copies")
    r = paired_rates(
        {
            "amb": vector_steps(AMB_ID, copies, AMB_K, decision_interval=AMB_K),
            "cartpole": vector_steps(CARTPOLE_ID, copies, 1),
        },
        repeats,
        seconds,
    )
    rows.append(
        _row(
            f"AMB-v0 vector env, {copies} copies (K=100)",
            "samples/s",
            r["amb"],
            f"CartPoleVectorEnv, {copies} copies (steps/s)",
            r["cartpole"],
            copies=copies,
        )
    )

    for name, short, runners, extra in (
        ("band bank", "bank", bank_runners, {"target": ">= 30 (CPU)"}),
        ("pattern recognition", "pattern", pattern_runners, {}),
    ):
        log(f"{name} on AMB-v0: fit, play, then predict_episode and step-by-step predict")
        runs, dt = runners(quick)
        r = paired_rates(runs, repeats, seconds)
        batch, steps = _scaled(r["batch"], dt), _scaled(r["steps"], dt)
        what = f"{short} on AMB-v0, predict_episode (per core)"
        rows.append(_row(what, "x real time", batch, "step-by-step predict", steps, **extra))

    log("cusum on SeriesPlant-v0: fit, play, then predict_episode and step-by-step predict")
    r = paired_rates(cusum_runners(quick), repeats, seconds)
    rows.append(
        _row("cusum on SeriesPlant-v0, predict_episode", "samples/s", r["batch"], "step-by-step predict", r["steps"])
    )

    log("sb3-ppo training on SeriesPlant-v0, SB3 PPO on CartPole-v1 and on an env of its spaces, the same settings")
    r = ppo_rates(min(repeats, 3), quick)
    rows.append(
        _row(
            "sb3-ppo training on SeriesPlant-v0",
            "timesteps/s",
            r["series"],
            "SB3 PPO on CartPole-v1, same settings",
            r["cartpole"],
            target="ratio >= 0.8",
        )
    )
    rows.append(
        _row(
            "sb3-ppo training on SeriesPlant-v0 (beside its spaces alone)",
            "timesteps/s",
            r["series"],
            "SB3 PPO, same settings, on an env of its spaces and no plant",
            r["twin"],
        )
    )

    log("process backend, 2 workers, against the serial one: a CPU-bound sweep of AMB-v0 episodes")
    r = backend_rates(repeats, quick)
    rows.append(
        _row(
            f"process backend, 2 workers, {r['process']['tasks']} AMB-v0 episodes",
            "tasks/s",
            r["process"],
            "serial backend",
            r["serial"],
            target="ratio (wall) >= 1.8",
        )
    )
    return rows


def backend_rates(repeats: int, quick: bool, workers: int = 2) -> dict[str, dict[str, float]]:
    """Tasks per wall second and per CPU second of a CPU-bound sweep (AMB-v0 episodes of
    ``random``, no training) on the serial backend and on the process backend with ``workers``
    workers, the medians over ``repeats`` runs of each, alternating. The CPU seconds are the
    tasks' own (each process's), so the per-CPU-second figures compare the work, the wall
    ones what a user waits. The sweep lasts about half a minute serially: a pool's start (each
    worker's first imports and loads of compiled code, a few tenths of a second) weighs in it as
    in a real sweep, not as in one of a few seconds."""
    from benchmarks.backends import run_tasks
    from benchmarks.sweep import Settings, build_grid

    seeds = 2 if quick else 24
    length = 20_000 if quick else 200_000
    settings = Settings(envs=(AMB_ID,), agents=("random",), seeds=seeds, oracle=False,
                        env_params={"decision_interval": AMB_K, "episode_length": length})  # fmt: skip
    jobs, tasks = build_grid(settings)
    out: dict[str, dict[str, list[float]]] = {b: {"wall": [], "cpu": []} for b in ("serial", "process")}
    for _ in range(repeats):
        for backend in out:
            results: list[dict[str, Any]] = []
            t0 = time.perf_counter()
            run_tasks(backend, jobs, tasks, lambda task, result, into=results: into.append(result), workers=workers)
            wall = time.perf_counter() - t0
            cpu = sum(r.get("cpu_seconds", 0.0) for r in results)
            out[backend]["wall"].append(len(tasks) / max(wall, 1e-9))
            out[backend]["cpu"].append(len(tasks) / max(cpu, 1e-9))
    return {b: {k: float(np.median(v)) for k, v in rates.items()} | {"tasks": len(tasks)} for b, rates in out.items()}


class SpacesTwin(gym.Env):
    """An env with given observation and action spaces and nothing behind them: observations
    from a fixed pool of samples of the space, reward 0, episodes of ``length`` steps. SB3 on it
    costs what the learning of those spaces costs, whatever env they come from."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, length: int = 200):
        self.observation_space, self.action_space, self.length = observation_space, action_space, length
        observation_space.seed(0)
        self._pool = [observation_space.sample() for _ in range(64)]
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self._t = 0
        return copy.deepcopy(self._pool[0]), {}  # a new object each call, as any env's

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._t += 1
        return copy.deepcopy(self._pool[self._t % len(self._pool)]), 0.0, False, self._t >= self.length, {}


def ppo_rates(repeats: int, quick: bool) -> dict[str, dict[str, float]]:
    """PPO's training timesteps per wall and CPU second: the ``sb3-ppo`` diagnoser with its
    SeriesPlant-v0 suite preset (the bank's fits in its observation) against SB3's PPO with the
    same PPO settings and number of envs on ``CartPole-v1`` (``cartpole``) and on a :class:`SpacesTwin` of the
    diagnoser's own observation and action spaces (``twin``: the part of the gap that is the
    learning of wider spaces, not the env). Each is timed at two lengths and the rate taken from
    their difference, so that what does not grow with the timesteps (the residual models' fit,
    making the envs and the networks, the bank's training) falls out; the medians over the repeats, alternating."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from agents import EnvMaker, make_diagnoser
    from agents.presets import preset
    from agents.rl.sb3 import ALGO_DEFAULTS

    params = preset("sb3-ppo", "SeriesPlant")
    probe = make_diagnoser("sb3-ppo", **params)
    n_envs, net_arch, gamma = probe.params["n_envs"], probe.params["net_arch"], probe.params["gamma"]
    short = ALGO_DEFAULTS["ppo"]["n_steps"] * n_envs  # one rollout
    long = short * (2 if quick else 5)
    spaces: list[gym.Space] = []

    def ours(timesteps: int) -> int:
        fitted = make_diagnoser("sb3-ppo", **(params | {"timesteps": timesteps})).fit(EnvMaker(SERIES_ID))
        spaces[:] = [fitted.model.observation_space, fitted.model.action_space]
        return timesteps

    def sb3_ppo(make_env: Any, timesteps: int) -> int:
        import torch

        vec = make_vec_env(make_env, n_envs=n_envs, seed=0)
        kwargs = {**ALGO_DEFAULTS["ppo"], "gamma": gamma}
        threads = torch.get_num_threads()
        torch.set_num_threads(probe.params["torch_threads"])  # as the diagnoser trains
        try:
            PPO("MlpPolicy", vec, policy_kwargs={"net_arch": list(net_arch)}, seed=0, device="cpu", verbose=0,
                **kwargs).learn(timesteps)  # fmt: skip
        finally:
            torch.set_num_threads(threads)
            vec.close()
        return timesteps

    def cartpole(timesteps: int) -> int:
        return sb3_ppo(CARTPOLE_ID, timesteps)

    def twin(timesteps: int) -> int:
        return sb3_ppo(lambda: SpacesTwin(*spaces), timesteps)

    runs = {"series": ours, "cartpole": cartpole, "twin": twin}  # ours first: the twin takes its spaces
    rates: dict[str, dict[str, list[float]]] = {k: {"wall": [], "cpu": []} for k in runs}
    for run in runs.values():
        run(short)  # untimed: a first training's imports and compiled-code loads would shrink the difference
    for _ in range(repeats):
        for name, run in runs.items():
            (_, w0, c0), (_, w1, c1) = _timed(run, short), _timed(run, long)
            rates[name]["wall"].append((long - short) / max(w1 - w0, 1e-9))
            rates[name]["cpu"].append((long - short) / max(c1 - c0, 1e-9))
    return {k: {m: float(np.median(v)) for m, v in r.items()} for k, r in rates.items()}


def _samples(run: Runner, K: int) -> Runner:
    return lambda n: run(n) * K


def _scaled(rate: dict[str, float], dt: float) -> dict[str, float]:
    """Samples per second as a multiple of real time (a sample every ``dt`` s)."""
    return {k: v * dt for k, v in rate.items()}


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not every system reports one
        return []


def render(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"fdd-bench speed, {result['date']} (medians of {result['repeats']}; ratios on CPU time)")
    for col in ("what", "unit", "wall", "CPU", "reference", "ref wall", "ref CPU", "ratio", "ratio (wall)", "target"):
        table.add_column(col, justify="left" if col in ("what", "reference", "target") else "right")
    for r in result["rows"]:
        has = "reference" in r
        table.add_row(
            r["what"],
            r["unit"],
            f"{r['value']:.3g}",
            f"{r['value_cpu']:.3g}",
            r.get("reference", "-"),
            f"{r['reference_value']:.3g}" if has else "-",
            f"{r['reference_cpu']:.3g}" if has else "-",
            f"{r['ratio']:.3g}" if has else "-",
            f"{r['ratio_wall']:.3g}" if has else "-",
            r.get("target", ""),
        )
    console = Console(width=200)
    console.print(table)
    console.print(
        f"load average (1, 5, 15 min): before {_load(result['load_before'])}; after {_load(result['load_after'])}; "
        f"{result['cpus']} CPUs; {result['seconds']:.0f} s in all"
    )


def _load(values: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in values) if values else "n/a"


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "speed",
        aliases=["amb-speed"],
        help="the everyday loop's speed beside its references (single and vector env steps, the bank)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    parser.add_argument("--repeats", type=int, default=5, help="runs per figure; the median is shown (default 5)")
    parser.add_argument(
        "--seconds", type=float, default=1.0, help="wall seconds per run of a figure (default 1; --quick: 0.02)"
    )
    parser.add_argument("--quick", action="store_true", help="a small run to check the output, not to quote")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the figures as JSON")
    parser.add_argument(
        "--amb-detail", action="store_true", help="add the AMB-v0 breakdown (physics numpy/numba, 1/64/1024 copies)"
    )
    parser.add_argument(
        "--samples", type=int, default=2_000_000, help="with --amb-detail: samples per run (default 2e6)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    seconds = 0.02 if args.quick and args.seconds == 1.0 else args.seconds
    repeats = min(args.repeats, 2) if args.quick else args.repeats
    if repeats < 1 or not seconds > 0 or args.samples < 100:
        raise ValueError(
            f"--repeats must be >= 1, --seconds > 0 and --samples >= 100, got {args.repeats}, {args.seconds}, {args.samples}"
        )
    check_output(args.json, "--json")
    start, before = time.perf_counter(), load_average()
    result: dict[str, Any] = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "quick": bool(args.quick),
        "repeats": repeats,
        "seconds_per_run": seconds,
        "cpus": os.cpu_count(),
        "load_before": before,
    }
    result["rows"] = measure(repeats, seconds, args.quick, lambda s: print(f"speed: {s}", file=sys.stderr))
    detail = args.amb_detail or getattr(args, "command", None) == "amb-speed"  # the alias prints what it did
    if detail:
        from benchmarks import amb_speed

        samples = min(args.samples, 20_000) if args.quick else args.samples
        result["amb_detail"] = {
            "rows": amb_speed.measure(repeats, samples),
            "first_call_s": amb_speed.first_call_seconds(),
        }
    result["load_after"], result["seconds"] = load_average(), time.perf_counter() - start
    render(result)
    if detail:
        amb_speed.render(result["amb_detail"]["rows"], result["amb_detail"]["first_call_s"])
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m benchmarks.speed", description=__doc__)
    add_parser(parser.add_subparsers(dest="command"))
    sys.exit(run(parser.parse_args(["speed", *sys.argv[1:]])))
