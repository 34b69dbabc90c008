"""Figures: one episode's signals with the truth and the labels over time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner import EpisodeRecord
from benchmarks.table import scenario_name
from fdd_envs import PlantSchema


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` (its folder made), close it, return the path."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    return save_figure(fig, path)


def error_segments(truth: np.ndarray, labels: np.ndarray, warmup: int, settle: int) -> list[tuple[int, int, str]]:
    """Runs of wrong labels of one component, classed as the dissertation's figures mark them.

    ``m`` (modelling error): labelled faulty while healthy, not just after a fault;
    ``s`` (settling): wrong within ``settle`` samples after the true mode changed;
    ``e``: any other wrong label. Returns ``(start, stop, kind)``.
    """
    wrong = (labels != truth) & (np.arange(len(truth)) >= warmup)
    changes = np.flatnonzero(np.diff(truth) != 0) + 1
    since = np.full(len(truth), 10**9)
    for c in changes:
        since[c:] = np.minimum(since[c:], np.arange(len(truth) - c))
    kind = np.where(since < settle, "s", np.where(truth == 0, "m", "e"))
    out, t = [], 0
    while t < len(truth):
        if wrong[t]:
            start = t
            while t < len(truth) and wrong[t] and kind[t] == kind[start]:
                t += 1
            out.append((start, t, str(kind[start])))
        else:
            t += 1
    return out


def plot_diagnosis(
    record: EpisodeRecord,
    schema: PlantSchema,
    path: str | Path,
    title: str,
    settle: int = 50,
    components: Sequence[str] | None = None,
) -> Path:
    """The dissertation's chapter-4 figures (and fig 5.5): per component (all, or those named) its output
    and the labels over time, with faults (f) shaded and wrong labels marked m (modelling
    error), s (settling), e (other)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = schema.component_names
    shown = [names.index(n) for n in components] if components is not None else list(range(len(names)))
    C = len(shown)
    t = np.arange(record.length)
    fig, axes = plt.subplots(2 * C, 1, sharex=True, figsize=(10, 2.2 * C + 1.5), constrained_layout=True)
    colours = {"m": "tab:red", "s": "tab:olive", "e": "tab:purple"}
    for k, c in enumerate(shown):
        component = schema.components[c]
        out_ax, lab_ax = axes[2 * k], axes[2 * k + 1]
        for k in schema.signal_index(component.outputs):
            out_ax.plot(t, record.signals[: record.length, k], lw=0.8, label=schema.signals[k].name)
        out_ax.set_ylabel(f"{component.name} output")
        out_ax.legend(loc="upper left", fontsize=7)
        truth, labels = record.truth[: record.length, c], record.labels[: record.length, c]
        lab_ax.step(t, truth, where="post", color="k", lw=1.5, label="truth")
        lab_ax.step(t, labels, where="post", color="tab:orange", lw=1, label="label")
        lab_ax.set_yticks(range(len(component.labels)), component.labels, fontsize=7)
        for ax in (out_ax, lab_ax):
            for spec in record.scenario:
                if spec.component == component.name:
                    ax.axvspan(spec.onset, spec.end, color="tab:red", alpha=0.08, lw=0)
            if schema.warmup:
                ax.axvspan(0, schema.warmup, color="0.9", lw=0)
        for spec in record.scenario:
            if spec.component == component.name:
                lab_ax.text(spec.onset, len(component.labels) - 1.3, "f", color="tab:red", fontsize=9)
        for start, stop, kind in error_segments(truth, labels, schema.warmup, settle):
            lab_ax.axvspan(start, stop, color=colours[kind], alpha=0.3, lw=0)
            lab_ax.text(start, len(component.labels) - 1.6, kind, color=colours[kind], fontsize=8)
        lab_ax.legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("sample (f: fault, m: modelling error, s: settling, e: other error; grey: warm-up)")
    fig.suptitle(title)
    return save_figure(fig, path)
