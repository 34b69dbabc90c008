"""``fdd-bench train``: train a reinforcement-learning diagnoser (stable-baselines3).

A rich progress bar on stderr follows the timesteps; every ``--eval-every`` timesteps the
policy is scored on held-out validation seeds (never the training seeds, never the evaluation
seeds 0..N-1 of ``fdd-bench run``) on a fault-free run and one run per fault mode; the best
validation policy (fewest scenarios with false positives, then highest mean diagnostic
accuracy; of policies that tie, the later: a few validation runs tie often, and the later policy
has learnt from more) is kept. ``--out DIR`` saves it for ``fdd-bench run --agent sb3:DIR`` and writes
``train.json`` (the validation history, wall time, machine load).

It trains with the suite's settings: the agent's preset for the plant (:mod:`agents.presets`),
under the flags given and then ``--agent-param`` (``--no-preset``: the diagnoser's own defaults).
The suite scores the policy of the last step; this keeps the best validated one.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import fdd_envs
from agents import EnvMaker, make_diagnoser
from agents.presets import preset
from benchmarks.cli.common import UsageError, key_values
from benchmarks.results import check_output, write_json
from benchmarks.runner import evaluate
from benchmarks.table import fault_row, render_rows
from fdd_envs import FaultSpec, schema_of

AGENTS = ("sb3-ppo", "sb3-a2c", "sb3-dqn")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("train", help="train an SB3 diagnoser (PPO, A2C, DQN) with periodic validation")
    p.set_defaults(func=cmd_train)
    p.add_argument("--env", default="fdd_envs/SeriesPlant-v0", help="env id (see `fdd-bench list`)")
    p.add_argument("--agent", default="sb3-ppo", choices=AGENTS, help="algorithm (default sb3-ppo)")
    p.add_argument("--timesteps", type=int, default=None, metavar="N", help="training decisions, all copies (preset's)")
    p.add_argument(
        "--no-preset", dest="preset", action="store_false", help="the diagnoser's defaults, not the suite's preset"
    )
    p.add_argument("--obs", default=None, choices=("raw", "residuals"), help="observation (preset's, or raw)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="save the policy and train.json here")
    p.add_argument(
        "--decision-interval", type=int, default=None, metavar="K", help="samples per decision (preset's, or 10)"
    )
    p.add_argument("--window", type=int, default=None, metavar="W", help="samples the policy sees (preset's, or 40)")
    p.add_argument(
        "--evidence-window", type=int, default=None, metavar="N", help="with --obs residuals: fault fits over N samples"
    )
    p.add_argument(
        "--n-envs", type=int, default=None, metavar="N", help="env copies in the SB3 vec env (preset's, or 8)"
    )
    p.add_argument("--false-alarm", type=float, default=None, metavar="X", help="reward penalty, false alarm")
    p.add_argument("--missed", type=float, default=None, metavar="X", help="reward penalty, missed fault")
    p.add_argument("--seed", type=int, default=None, help="policy seed and training-seed offset (preset's, or 0)")
    p.add_argument("--eval-every", type=int, default=None, metavar="N", help="timesteps between validations")
    p.add_argument("--eval-seeds", type=int, default=3, metavar="N", help="validation seeds per scenario (3)")
    p.add_argument("--snr", type=float, default=None, metavar="DB", help="SNR in dB (env default if left out)")
    p.add_argument("--env-param", action="append", default=[], metavar="KEY=VALUE", help="env config override")
    p.add_argument("--agent-param", action="append", default=[], metavar="KEY=VALUE", help="diagnoser argument")


def cmd_train(args: argparse.Namespace) -> int:
    from rich.console import Console

    from agents.rl.sb3 import VALIDATION_SEED_BASE

    if args.env not in gym.registry:
        raise UsageError(f"unknown env {args.env!r}; known: {', '.join(fdd_envs.ENV_IDS)}")
    for flag in ("timesteps", "n_envs", "eval_seeds", "eval_every"):
        if getattr(args, flag) is not None and getattr(args, flag) < 1:
            raise UsageError(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")
    if check_output(args.out, "--out", folder=True) is not None:
        for name in ("config.json", "state.npz", "policy.zip", "train.json"):
            check_output(args.out / name, "--out")
    env_kwargs = key_values(args.env_param, "--env-param")
    if args.snr is not None:
        env_kwargs["snr_db"] = args.snr
    probe = gym.make(args.env, disable_env_checker=True, **env_kwargs)
    schema = schema_of(probe)
    env_reward = dict(probe.unwrapped.config["reward"])
    probe.close()
    params = preset(args.agent, schema.name) if args.preset else {}
    flags = {
        "observation": args.obs,
        "decision_interval": args.decision_interval,
        "window": args.window,
        "evidence_window": args.evidence_window,
        "timesteps": args.timesteps,
        "n_envs": args.n_envs,
        "seed": args.seed,
    }
    params |= {key: value for key, value in flags.items() if value is not None}
    penalties = {"false_alarm": args.false_alarm, "missed": args.missed}
    params["reward"] = env_reward | params.get("reward", {}) | {k: v for k, v in penalties.items() if v is not None}
    params |= key_values(args.agent_param, "--agent-param")
    diagnoser = make_diagnoser(args.agent, **params)
    scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states[1:])]
    seeds = list(range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + args.eval_seeds))
    # Validation at the policy's own K (10x fewer forward passes than at the env's K = 1).
    fast_kwargs = {**env_kwargs, **{k: v for k, v in diagnoser.training_overrides().items() if k != "reward"}}

    def validate(kwargs: dict[str, Any]) -> list[dict[str, Any]]:
        probe = gym.make(args.env, disable_env_checker=True, **kwargs)
        diagnoser.attach(schema_of(probe))
        probe.close()
        try:
            return [fault_row(r, schema) for r in evaluate(args.env, diagnoser, scenarios, seeds, kwargs)]
        finally:
            diagnoser.attach(schema)

    err = Console(stderr=True)
    load = [os.getloadavg()[0]]
    t0, cpu0 = time.perf_counter(), time.process_time()
    monitor = _monitor(validate, fast_kwargs, args.eval_every or max(1, diagnoser.params["timesteps"] // 10), err)
    diagnoser.fit(EnvMaker(args.env, **env_kwargs), callback=monitor)
    train_seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - cpu0
    load.append(os.getloadavg()[0])
    with err.status("validating the kept policy at the env's own decision interval"):
        rows = validate(env_kwargs)
    title = f"{args.agent} ({diagnoser.params['observation']}) on {args.env}: validation seeds"
    Console().print(render_rows(rows, title))
    summary = _summary(rows)
    err.print(
        f"{diagnoser.model.num_timesteps} timesteps in {train_seconds:.0f} s, {cpu_seconds:.0f} s CPU (load average {load[0]:.1f} -> "
        f"{load[1]:.1f} on {os.cpu_count()} cores); kept the policy of step {monitor.best_step}: "
        f"accuracy {summary['accuracy']:.1f}%, {summary['fp_rows']} scenarios with false positives"
    )
    if args.out is not None:
        diagnoser.save(args.out)
        write_json(
            args.out / "train.json",
            {
                "env": args.env,
                "agent": args.agent,
                "params": diagnoser.params,
                "env_kwargs": env_kwargs,
                "timesteps": int(diagnoser.model.num_timesteps),
                "train_seconds": train_seconds,
                "cpu_seconds": cpu_seconds,
                "load_average": load,
                "cpu_count": os.cpu_count(),
                "validation_seeds": seeds,
                "history": monitor.history,
                "best_step": monitor.best_step,
                "rows": rows,
            },
        )
        err.print(f"saved to {args.out} (fdd-bench run --agent sb3:{args.out})")
    return 0


def _summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    faults = [r for r in rows if r["mode"] != "healthy"]
    return {
        "accuracy": float(np.mean([r["diagnostic_accuracy"] for r in faults])),
        "fp_rows": sum(bool(r["false_positives"]) for r in rows),
    }


def _monitor(validate: Any, kwargs: dict[str, Any], every: int, console: Any) -> Any:
    """An SB3 callback: rich progress bar, validation every ``every`` timesteps, best policy kept."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from stable_baselines3.common.callbacks import BaseCallback

    class Monitor(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.history: list[dict[str, Any]] = []
            self.best: tuple | None = None
            self.best_step = 0
            self._best_params: Any = None
            self._next = every

        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
            self.bar = Progress(*columns, console=console, transient=False)
            self.bar.start()
            self.total = self.locals["total_timesteps"]
            self.task = self.bar.add_task("training", total=self.total)

        def _on_step(self) -> bool:
            self.bar.update(self.task, completed=self.num_timesteps, total=max(self.num_timesteps, self.total))
            if self.num_timesteps >= self._next:
                self._next += every
                self._validate()
            return True

        def _validate(self) -> None:
            summary = _summary(validate(kwargs))
            entry = {"timesteps": int(self.num_timesteps), "seconds": time.perf_counter() - self.t0, **summary}
            self.history.append(entry)
            key = (-summary["fp_rows"], summary["accuracy"])
            if self.best is None or key >= self.best:
                self.best, self.best_step = key, int(self.num_timesteps)
                self._best_params = copy.deepcopy(self.model.policy.state_dict())
            text = f"accuracy {summary['accuracy']:.1f}%, FP scenarios {summary['fp_rows']}"
            self.bar.update(self.task, description=f"training ({text})")
            self.bar.console.print(f"validation at step {self.num_timesteps} ({entry['seconds']:.0f} s): {text}")

        def _on_training_end(self) -> None:
            if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
                self._validate()
            self.bar.stop()
            self.model.policy.load_state_dict(self._best_params)

    return Monitor()
