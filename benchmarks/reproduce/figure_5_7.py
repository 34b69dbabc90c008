"""Figure 5.7: mean squared detection delay over the 13 AMB faults per SNR setting, ours beside the dissertation's.

A fault not detected (ND) counts as its duration. Runs tables 5.1-5.3 (train, then every fault
at every seed) and writes the per-run numbers to ``figures-5-7-5-8.json`` beside the PNG;
``--from FILE`` draws from such a file instead (``figure-5.8`` shares it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from benchmarks.plots import save_figure
from benchmarks.reproduce import chapter5, table_5_1
from benchmarks.results import write_json

NUMBERS = "figures-5-7-5-8.json"
#: metric -> (key in a setting, axis title, unit)
METRICS = {
    "delay": ("mse_delay", "mean squared detection delay (ND = fault duration)", "samples²"),
    "error": ("mse_error", "mean squared diagnostic error (100 - accuracy)²", "%²"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--from", dest="source", type=Path, default=None, metavar="FILE",
        help=f"draw from a {NUMBERS} written before instead of running the tables",
    )  # fmt: skip
    table_5_1.sensor_origin_argument(parser)


def run_settings(seeds: list[int], params: dict[str, Any] | None = None, sensor_origin: str = "rest") -> dict[str, Any]:
    """Run the three tables; per setting its SNRs and per-run scores."""
    from rich.console import Console

    err, settings = Console(stderr=True), []
    for i, table in enumerate(chapter5.SETTINGS):
        err.print(f"table {table} ({i + 1}/{len(chapter5.SETTINGS)}), {len(seeds)} seed(s)")
        result = table_5_1.run_table(table, seeds, params, sensor_origin=sensor_origin)
        settings.append({"table": table, "snr_db": result.snr_db, "train_snr_db": result.train_snr_db,
                         "train_seconds": result.trained.train_seconds, "runs": chapter5.fault_runs(result)})  # fmt: skip
    return {"env": table_5_1.ENV, "env_kwargs": table_5_1.env_kwargs(sensor_origin), "agent": "bank",
            "params": table_5_1.AMB_PARAMS, "seeds": seeds, "settings": settings}  # fmt: skip


def load(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ValueError(f"--from {path}: no such file (write one with figure-5.7 --out DIR)")
    try:
        data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise ValueError(f"--from {path} is not valid JSON: {' '.join(str(exc).split())}") from None
    settings = data.get("settings") if isinstance(data, dict) else None
    if not isinstance(settings, list) or not all(isinstance(s, dict) and "runs" in s for s in settings):
        raise ValueError(f"{path} has no per-run scores (settings[].runs): table JSONs hold medians only")
    return data


def with_mses(data: dict[str, Any]) -> dict[str, Any]:
    """Each setting with our MSEs (recomputed from its runs) and the dissertation's."""
    settings = []
    for s in data["settings"]:
        seed_delay, seed_error = chapter5.seed_mse(s["table"])
        settings.append(
            {**s, **chapter5.summarise(s["runs"]), "seed_mse_delay": seed_delay, "seed_mse_error": seed_error}
        )
    return {**data, "settings": settings}


def plot_mse(data: dict[str, Any], metric: str, path: Path, title: str) -> Path:
    """Bars per setting: ours (mean ± std of the per-seed MSEs) and the dissertation's."""
    import numpy as np

    from benchmarks.report_plots import grouped_bars, plt

    key, axis_title, unit = METRICS[metric]
    settings = data["settings"]
    per_seed = [np.array(s[f"{key}_by_seed"]) for s in settings]
    series = {
        f"ours ({len(data['seeds'])} seed(s){', ± std over seeds' if len(data['seeds']) > 1 else ''})": (
            [s[key] for s in settings],
            [v.std() for v in per_seed],
        ),
        "seed": ([s[f"seed_{key}"] for s in settings], [0.0] * len(settings)),
    }
    groups = [
        f"{chapter5.SETTINGS[s['table']]}\nND: ours {s['nd_runs']}/{len(s['runs'])}, seed {chapter5.seed_nd(s['table'])}/13"
        for s in settings
    ]
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    grouped_bars(ax, groups, series, annotate=True)
    ax.set_ylabel(unit)
    bars = [v for values, _ in series.values() for v in values if v > 0]
    if bars and max(bars) > 100 * min(bars):  # ours and the dissertation's decades apart: both readable
        ax.set_yscale("log")
        ax.set_ylabel(f"{unit} (log scale)")
    if any(s["onset_runs"] for s in settings):  # a 0 delay is a label raised before the fault: a false alarm
        at_onset = ", ".join(f"{s['table']}: {s['onset_runs']}" for s in settings)
        fig.text(0.01, 0.01, f"runs already labelled faulty at the onset (delay 0): {at_onset}", fontsize=7)
    zero = data.get("env_kwargs", {}).get("params", {}).get("sensor_zero")  # (older files: none)
    where = f"\nthe position sensor's zero {zero * 1e6:g} um below the centre (the dissertation's d(k))" if zero else ""
    subtitle = f"{axis_title}, {data['env']}, {len(settings[0]['runs'])} runs per setting{where}"
    ax.set_title(f"{title}\n{subtitle}", fontsize=10)
    ax.legend(fontsize=8)
    ax.margins(y=0.12)  # room for the numbers on the bars
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save_figure(fig, path)


def figure(args: argparse.Namespace, metric: str, name: str, title: str) -> int:
    out = args.out or Path("results")
    origin = args.sensor_origin
    data = with_mses(load(args.source) if args.source else run_settings(list(range(args.seeds)), sensor_origin=origin))
    if args.source is None:
        print(f"wrote {write_json(out / NUMBERS, data)}")
    if args.json is not None:
        write_json(args.json, data)
    key = METRICS[metric][0]
    for s in data["settings"]:
        spread = f" (per seed {', '.join(f'{v:.4g}' for v in s[f'{key}_by_seed'])})" if len(data["seeds"]) > 1 else ""
        nd = f"ND {s['nd_runs']}/{len(s['runs'])} | {chapter5.seed_nd(s['table'])}/13"
        print(f"table {s['table']}: ours {s[key]:.4g}{spread} | seed {s[f'seed_{key}']:.4g}; {nd}")
    print(f"wrote {plot_mse(data, metric, out / name, title)}")
    return 0


def run(args: argparse.Namespace) -> int:
    return figure(args, "delay", "figure-5-7.png", "Figure 5.7: mean squared error of the detection speed")
