"""Figures: one episode's signals with the truth and the labels over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.runner import EpisodeRecord
from benchmarks.table import scenario_name
from fdd_envs import PlantSchema


def plot_episode(record: EpisodeRecord, schema: PlantSchema, path: str | Path, title: str = "") -> Path:
    """Write a PNG: a panel per signal, then per component the true mode and the label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    S, C = len(schema.signals), len(schema.components)
    t = np.arange(record.length) * schema.dt
    fig, axes = plt.subplots(S + C, 1, sharex=True, figsize=(10, 1.5 * (S + C) + 1), constrained_layout=True)
    for ax in axes:
        if schema.warmup:
            ax.axvspan(0, schema.warmup * schema.dt, color="0.9", lw=0)
        for spec in record.scenario:
            ax.axvspan(spec.onset * schema.dt, spec.end * schema.dt, color="tab:red", alpha=0.08, lw=0)
    for ax, signal, k in zip(axes[:S], schema.signals, range(S), strict=True):
        ax.plot(t, record.signals[: record.length, k], lw=0.8)
        ax.set_ylabel(f"{signal.name} [{signal.unit}]")
    for ax, component, c in zip(axes[S:], schema.components, range(C), strict=True):
        ax.step(t, record.truth[: record.length, c], where="post", color="k", lw=1.5, label="truth")
        ax.step(t, record.labels[: record.length, c], where="post", color="tab:orange", lw=1, label="label")
        ax.set_yticks(range(len(component.labels)), component.labels, fontsize=7)
        ax.set_ylabel(component.name)
    axes[S].legend(loc="upper left", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time [s]  (grey: warm-up, red: fault)")
    fig.suptitle(title or f"{schema.name}: {scenario_name(record.scenario)}, seed {record.seed}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
