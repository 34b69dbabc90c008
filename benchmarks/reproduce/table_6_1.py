"""Table 6.1: the intruder game (IntruderWall-v0, agent intruder), ours beside the dissertation's.

First the dissertation's 12 games (its walls and changes, the other positions filled at random),
each played at ``--seeds`` seeds in normal light; then ``--games`` random games per light
condition: intruders found (a changed position labelled as changed) and diagnosed (labelled
with its true mode), false positives per game (unchanged positions labelled changed),
accuracy per kind of change, and the wall time of a game (learn view, change, detect view,
labels) in the env and the agent.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import Budget, EnvMaker, make_diagnoser
from benchmarks.cli.common import key_values
from benchmarks.plots import save_figure
from benchmarks.results import write_json

ENV = "fdd_envs/IntruderWall-v0"
LIGHTS = ("normal", "dim", "bright", "artificial")

#: The dissertation's Table 6.1: (position, before, after) per change, its classifier output and the
#: positions it marked falsely.
SEED_GAMES: tuple[tuple[tuple[tuple[int, str | None, str | None], ...], str, tuple[int, ...]], ...] = (
    (((1, "green square", None),), "Col. don't match", ()),
    (((1, None, "green square"),), "Col. don't match", (3,)),
    (((2, "red circle", "red square"),), "Pat. don't match", ()),
    (((1, "green square", "red square"), (2, "red square", "green square")), "Col. don't match (x2)", ()),
    (((3, "green square", None),), "Col. don't match", ()),
    (((3, None, "red circle"),), "Col. don't match", ()),
    (((1, "red square", "green circle"),), "Col. don't match", ()),
    (((3, "red circle", "red square"),), "Pat. don't match", (1,)),
    (((2, "green square", "green circle"),), "Pat. don't match", (1,)),
    ((), "No intruder found", ()),
    ((), "Pat. don't match", (3,)),
    ((), "No intruder found", ()),
)
SEED_FALSE_POSITIVES = 4  # in the 12 games
SEED_INTRUDERS = 10  # changed positions in the 12 games, all found


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--games", type=int, default=1000, metavar="N", help="random games per light (default 1000)")
    parser.add_argument("--light", nargs="+", default=list(LIGHTS), choices=LIGHTS, help="light conditions")
    parser.add_argument("--obs-mode", default="rgb", choices=("rgb", "symbolic"), help="observation mode")
    parser.add_argument("--train-games", type=int, default=200, metavar="N", help="walls the classifiers learn on")
    parser.add_argument(
        "--env-param", action="append", default=[], metavar="KEY=VALUE", help="env config override (repeatable)"
    )
    parser.add_argument(
        "--agent-param", action="append", default=[], metavar="KEY=VALUE", help="agent argument (repeatable)"
    )
    parser.add_argument(
        "--no-fixed",
        action="store_true",
        help="skip the comparison with fixed thresholds (the dissertation's segmentation)",
    )


def seed_walls(game: int, rng: np.random.Generator) -> tuple[list, list]:
    """Learn and detect walls of the dissertation's game ``game`` (0-based); positions it does not
    name hold random objects that do not change."""
    objects = [f"{c} {p}" for c in ("red", "green") for p in ("square", "circle")]
    before = [objects[int(i)] for i in rng.integers(len(objects), size=3)]
    after = list(before)
    for position, was, now in SEED_GAMES[game][0]:
        before[position - 1], after[position - 1] = was, now
    return before, after


def play(
    env: gym.Env, agent: Any, seed: int, options: dict | None = None
) -> tuple[np.ndarray, np.ndarray, dict, tuple[float, float]]:
    """One game: the labels, the truth, the last info and the (wall, CPU) time [s]."""
    t0, c0 = time.perf_counter(), time.process_time()
    obs, info = env.reset(seed=seed, options=options)
    agent.reset()
    labels = agent.predict(obs)
    while True:
        obs, _, terminated, truncated, info = env.step(labels)
        if terminated or truncated:
            break
        labels = agent.predict(obs)
    return labels, info["modes"][-1], info, (time.perf_counter() - t0, time.process_time() - c0)


def tally(results: list[tuple[np.ndarray, np.ndarray, str]]) -> dict[str, Any]:
    """Found/diagnosed/false-positive counts and per-change accuracy of played games."""
    changed = found = diagnosed = false_pos = 0
    kinds: dict[str, list[bool]] = {}
    for labels, modes, kind in results:
        change = modes > 0
        changed += int(change.sum())
        found += int((change & (labels > 0)).sum())
        diagnosed += int((change & (labels == modes)).sum())
        false_pos += int((~change & (labels > 0)).sum())
        kinds.setdefault(kind, []).append(bool(np.all(labels == modes)))
    n = len(results)
    return {
        "games": n,
        "intruders": changed,
        "found": found,
        "diagnosed": diagnosed,
        "found_pct": 100.0 * found / changed if changed else None,
        "diagnosed_pct": 100.0 * diagnosed / changed if changed else None,
        "false_positives": false_pos,
        "false_positives_per_100_games": 100.0 * false_pos / n if n else None,
        "accuracy_by_change_pct": {k: 100.0 * float(np.mean(v)) for k, v in sorted(kinds.items())},
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if args.games < 0 or args.train_games < 1:
        raise ValueError(f"--games must be >= 0 and --train-games >= 1, got {args.games}, {args.train_games}")
    err, out = Console(stderr=True), Console()
    kwargs = {**key_values(args.env_param, "--env-param"), "obs_mode": args.obs_mode}
    params = key_values(args.agent_param, "--agent-param")
    agent, fixed = train_agents(args, kwargs, params, err)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err, transient=True) as bar:
        seed_rows = play_seed_games(agent, args.seeds, kwargs, bar)
        random_rows, fixed_rows, times = play_random_games(agent, fixed, args, kwargs, bar)
    print_seed_games(out, seed_rows, args.seeds)
    if args.games and random_rows:
        print_random_games(out, random_rows, fixed_rows, args)
    if times:
        wall, cpu = (1e3 * np.array(t) for t in zip(*times, strict=True))
        out.print(
            f"a game (env + agent, learn view to labels), {len(wall)} games: CPU time median {np.median(cpu):.1f} ms "
            f"(90th percentile {np.percentile(cpu, 90):.1f}); wall time median {np.median(wall):.1f} ms"
        )
    if args.out is not None:
        err.print(f"wrote {plot_views(args.out / 'intruder-views.png', agent)}")
    if args.json is not None:
        write_json(
            args.json,
            {
                "env": ENV,
                "agent": "intruder",
                "obs_mode": args.obs_mode,
                "env_kwargs": kwargs,
                "agent_params": params,
                "seeds": args.seeds,
                "seed_games": seed_rows,
                "random_games": random_rows,
                "random_games_fixed_thresholds": fixed_rows,
                "game_cpu_ms_median": 1e3 * float(np.median([c for _, c in times])) if times else None,
                "game_wall_ms_median": 1e3 * float(np.median([w for w, _ in times])) if times else None,
                "seed": {"intruders": SEED_INTRUDERS, "found": SEED_INTRUDERS, "false_positives": SEED_FALSE_POSITIVES},
            },
        )
    return 0


def train_agents(args: argparse.Namespace, kwargs: dict[str, Any], params: dict[str, Any], err: Any) -> tuple:
    """The agent, and the one with the dissertation's fixed thresholds (``None`` if not compared)."""
    agent = make_diagnoser("intruder", **params)
    t0 = time.perf_counter()
    skip_fixed = args.no_fixed or args.obs_mode == "symbolic"
    fixed = None if skip_fixed else make_diagnoser("intruder", **{**params, "segmentation": "fixed"})
    with err.status("training the intruder agent's classifiers"):
        agent.fit(EnvMaker(ENV, **kwargs), Budget(episodes=args.train_games))
        if fixed is not None:
            fixed.fit(EnvMaker(ENV, **kwargs), Budget(episodes=args.train_games))
    err.print(f"trained in {time.perf_counter() - t0:.1f} s on {args.train_games} rendered walls")
    return agent, fixed


def play_seed_games(agent: Any, seeds: int, kwargs: dict[str, Any], bar: Any) -> list[dict[str, Any]]:
    """The dissertation's 12 games at ``seeds`` seeds each, in normal light: a row per game."""
    names = agent.schema.components[0].modes
    rows = []
    env = gym.make(ENV, disable_env_checker=True, **{**kwargs, "light": "normal"})
    task = bar.add_task("the dissertation's 12 games", total=12 * seeds)
    for game in range(12):
        played = []
        for seed in range(seeds):
            before, after = seed_walls(game, np.random.default_rng([game, seed]))
            labels, modes, info, _ = play(env, agent, seed, {"wall": before, "after": after})
            played.append((labels, modes, info))
            bar.advance(task)
        labels, modes, info = played[0]
        fp = [sum(int((m == 0) & (lab > 0)) for lab, m in zip(p[0], p[1], strict=True)) for p in played]
        rows.append(
            {
                "game": game + 1,
                "wall": list(info["wall"]),
                "wall_after": list(info["wall_after"]),
                "ours": [names[i] for i in labels],
                "truth": [names[i] for i in modes],
                "all_correct_runs": sum(bool(np.all(p[0] == p[1])) for p in played),
                "false_positives": sum(fp),
                "runs": seeds,
                "seed_output": SEED_GAMES[game][1],
                "seed_false_positive_positions": list(SEED_GAMES[game][2]),
            }
        )
    env.close()
    return rows


def play_random_games(agent: Any, fixed: Any, args: argparse.Namespace, kwargs: dict[str, Any], bar: Any) -> tuple:
    """``--games`` random games per light: the agent's tally, the fixed thresholds' (on the same
    games) and the (wall, CPU) time of every game."""
    random_rows: dict[str, dict[str, Any]] = {}
    fixed_rows: dict[str, dict[str, Any]] = {}
    times = []
    for light in args.light:
        env = gym.make(ENV, disable_env_checker=True, **{**kwargs, "light": light})
        task = bar.add_task(f"random games, {light} light", total=args.games)
        results, baseline = [], []
        for g in range(args.games):
            labels, modes, info, seconds = play(env, agent, g)
            results.append((labels, modes, info["change"]))
            times.append(seconds)
            if fixed is not None:  # the same game seen with the dissertation's fixed thresholds
                baseline.append((play(env, fixed, g)[0], modes, info["change"]))
            bar.advance(task)
        env.close()
        random_rows[light] = tally(results)
        if fixed is not None:
            fixed_rows[light] = tally(baseline)
    return random_rows, fixed_rows, times


def print_seed_games(out: Any, seed_rows: list[dict[str, Any]], seeds: int) -> None:
    """Ours beside the dissertation's output, game by game, and the totals."""
    from rich.table import Table

    table = Table(
        title=f"Table 6.1: the dissertation's 12 games ({seeds} seeds each, normal light)", title_justify="left"
    )
    for name in ("game", "change (position: before -> after)", "ours (first seed)", "all right", "our FPs",
                 "seed's output", "seed's FPs"):  # fmt: skip
        table.add_column(name)
    for row, (changes, _, seed_fp) in zip(seed_rows, SEED_GAMES, strict=True):
        text = ", ".join(f"{p}: {b or 'empty'} -> {a or 'empty'}" for p, b, a in changes) or "none"
        ours = ", ".join(f"{i + 1}: {lab}" for i, lab in enumerate(row["ours"]) if lab != "healthy") or "no intruder"
        table.add_row(
            str(row["game"]),
            text,
            ours,
            f"{row['all_correct_runs']}/{row['runs']}",
            str(row["false_positives"]),
            row["seed_output"],
            ", ".join(map(str, seed_fp)) or "-",
        )
    out.print(table)
    total_fp = sum(r["false_positives"] for r in seed_rows)
    intruders = sum(len(g[0]) for g in SEED_GAMES) * seeds
    found = sum(r["all_correct_runs"] for r in seed_rows if SEED_GAMES[r["game"] - 1][0])
    out.print(
        f"ours: {found}/{9 * seeds} changed games fully diagnosed, {total_fp} false positives in "
        f"{12 * seeds} games ({intruders} intruders); seed: all {SEED_INTRUDERS} intruders found, "
        f"{SEED_FALSE_POSITIVES} false positives in 12 games"
    )


def print_random_games(
    out: Any, random_rows: dict[str, Any], fixed_rows: dict[str, Any], args: argparse.Namespace
) -> None:
    """Per light the tally of the random games, and the ambient thresholds beside the fixed ones."""
    from rich.table import Table

    summary = Table(title=f"{args.games} random games per light ({args.obs_mode})", title_justify="left")
    kinds = ("add", "remove", "recolour", "repattern", "swap", "none")
    for name in ("light", "intruders", "found %", "diagnosed %", "FP/100 games", *kinds):
        summary.add_column(name)
    for light, r in random_rows.items():
        acc = [_pct(r["accuracy_by_change_pct"].get(k)) for k in kinds]
        fp = r["false_positives_per_100_games"]
        summary.add_row(light, str(r["intruders"]), _pct(r["found_pct"]), _pct(r["diagnosed_pct"]), _pct(fp), *acc)
    out.print(summary)
    out.print("(by change: % of games with every position right)")
    if not fixed_rows:
        return
    versus = Table(title="thresholds from the ambient light (ours) vs fixed (the dissertation's)", title_justify="left")
    for name in ("light", "found % ambient", "found % fixed", "FP/100 ambient", "FP/100 fixed"):
        versus.add_column(name)
    for light, r in random_rows.items():
        f = fixed_rows[light]
        versus.add_row(
            light,
            _pct(r["found_pct"]),
            _pct(f["found_pct"]),
            _pct(r["false_positives_per_100_games"]),
            _pct(f["false_positives_per_100_games"]),
        )
    out.print(versus)


def plot_views(path: Path, agent: Any) -> Path:
    """The dissertation's game 4 (a swap) in every light: learn and detect views, with our labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before, after = seed_walls(3, np.random.default_rng([3, 0]))
    fig, axes = plt.subplots(len(LIGHTS), 2, figsize=(6.4, 2.4 * len(LIGHTS)), squeeze=False)
    for row, light in zip(axes, LIGHTS, strict=True):
        env = gym.make(ENV, disable_env_checker=True, light=light)
        learn, _ = env.reset(seed=0, options={"wall": before, "after": after})
        agent.reset()
        labels = agent.predict(learn)
        detect, *_ = env.step(labels)
        labels = agent.predict(detect)
        env.close()
        names = agent.schema.components[0].modes
        row[0].imshow(learn)
        row[0].set_title(f"{light}: learn view", fontsize=9)
        row[1].imshow(detect)
        row[1].set_title(
            "detect view, ours: " + ", ".join(names[i].replace("_mismatch", "") for i in labels), fontsize=8
        )
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    return save_figure(fig, path)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"
