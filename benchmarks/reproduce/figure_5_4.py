"""Figure 5.4: the residuals of the sensor's models (healthy, malfunction, bias, gain) in a sensor fault.

The bank is trained as for ``table-5.1`` (or ``--table``); each panel is the residual between
the measured output and one model's output, in units of the healthy noise: raw, and denoised
as the bank's classifier sees it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from benchmarks.plots import save_figure
from benchmarks.reproduce import chapter5
from benchmarks.runner import EpisodeRecord

WRITES_JSON = False  # the figure (PNG) is the output: no rows to write

UNIT = "sensor"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    chapter5.table_argument(parser)
    parser.add_argument("--fault", default="bias", help="the sensor's fault mode (default bias)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")


def plot_residuals(series: dict, record: EpisodeRecord, warmup: int, path: Path, title: str) -> Path:
    """One panel per model of :data:`UNIT`, its raw and denoised residual over the episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = [k for k, name in enumerate(series["names"]) if name.startswith(f"{UNIT}.")]
    t = np.arange(record.length)
    fig, axes = plt.subplots(len(models), 1, sharex=True, figsize=(10, 1.9 * len(models) + 1), constrained_layout=True)
    for ax, k in zip(axes, models, strict=True):
        ax.axvspan(0, warmup, color="0.9", lw=0)
        for spec in record.scenario:
            ax.axvspan(spec.onset, spec.end, color="tab:red", alpha=0.08, lw=0)
        ax.plot(t, series["raw"][k, : record.length], lw=0.5, color="0.55", label="raw")
        ax.plot(t, series["denoised"][k, : record.length], lw=1.2, color="tab:blue", label="denoised")
        ax.set_yscale("log")  # a wrong model's residual is orders of magnitude above the noise
        ax.set_ylabel(series["names"][k].split(".", 1)[1])
    axes[0].legend(loc="upper left", fontsize=7, ncol=2)
    axes[-1].set_xlabel("sample (residual in units of the healthy noise; grey: warm-up, red: fault)")
    fig.suptitle(title)
    return save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    snr, train_snr = chapter5.PRESETS[args.table]
    diagnoser, record = chapter5.trained_fault_episode(UNIT, args)
    series = diagnoser.residual_series(record.signals[: record.length])
    title = (
        f"Figure 5.4: residuals for the sensor ({UNIT}.{args.fault}, SNR {snr:g}, trained at {train_snr:g}, "
        f"seed {args.seed}, sensor zero at {chapter5.ORIGIN_WORDS[args.sensor_origin]})"
    )
    path = plot_residuals(
        series, record, diagnoser.schema.warmup, (args.out or Path("results")) / "figure-5-4.png", title
    )
    print(f"wrote {path}")
    return 0
