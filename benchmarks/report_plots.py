"""PNG figures of a sweep report (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from benchmarks.report import Sweep, mse_by_seed, oracle_curve, trade_off


def _snr_text(snr: float | None) -> str:
    return "default SNR" if snr is None else f"SNR {snr:g} dB"


def grouped_bars(
    ax: plt.Axes, groups: list[str], series: dict[str, tuple[list[float], list[float]]], annotate: bool = False
) -> None:
    """One bar per series in each group: ``series[label] = (values, errors)``, one entry per group."""
    width = 0.8 / max(len(series), 1)
    for k, (label, (values, errors)) in enumerate(series.items()):
        yerr = errors if np.any(np.asarray(errors) > 0) else None  # no empty caps for exact values
        bars = ax.bar(np.arange(len(groups)) + k * width, values, width, yerr=yerr, capsize=3, label=label)
        if annotate:  # the numbers, since the bars of one plot span orders of magnitude
            ax.bar_label(bars, [f"{v:.3g}" for v in values], fontsize=7, padding=2)
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, groups)


def mse_bars(sweep: Sweep, env: str, magnitude: float, path: Path) -> Path | None:
    """Figs 5.7/5.8: mean squared detection delay and diagnostic error per agent, grouped by SNR (mean ± std over seeds)."""
    groups = sorted((g for g in sweep.runs if g[0] == env), key=lambda g: (g[2] is not None, g[2] or 0, g[1]))
    snrs = list(dict.fromkeys(g[2] for g in groups))
    agents = list(dict.fromkeys(g[1] for g in groups))
    if not groups:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for which, ax in enumerate(axes):
        series = {}
        for agent in agents:
            means, stds = [], []
            for snr in snrs:
                values = (
                    mse_by_seed(sweep, (env, agent, snr), magnitude)[which]
                    if (env, agent, snr) in sweep.runs
                    else np.array([])
                )
                means.append(values.mean() if len(values) else np.nan)
                stds.append(values.std() if len(values) else 0.0)
            series[agent] = (means, stds)
        grouped_bars(ax, [_snr_text(s) for s in snrs], series)
    titles = ("mean squared detection delay (ND = duration)", "mean squared diagnostic error (100 - acc.)²")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("samples²" if ax is axes[0] else "%²")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{env}, magnitude x{magnitude:g}, mean ± std over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def trade_off_plot(sweep: Sweep, env: str, snr: float | None, magnitude: float, path: Path) -> Path | None:
    """Mean detection run length against false-alarm rate across agent variants, with the oracle bound."""
    points = trade_off(sweep, env, snr, magnitude)
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, pts in points.items():
        x, y, exact = (np.array(v) for v in zip(*pts, strict=True))
        (line,) = ax.plot(x, y, "-", alpha=0.6)
        ax.plot(x[exact], y[exact], "o", color=line.get_color(), label=agent)
        ax.plot(x[~exact], y[~exact], "<", color=line.get_color(), mfc="none")
    rates = np.logspace(-7, -0.5, 60)
    bound = oracle_curve(sweep, env, snr, magnitude, rates)
    if bound is not None:
        ax.plot(rates, bound, "k--", label="oracle bound")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("false-alarm rate (per healthy sample; open '<': none seen, at most this)")
    ax.set_ylabel("mean detection run length (samples)")
    ax.set_title(f"{env}, {_snr_text(snr)}, magnitude x{magnitude:g}", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def magnitude_plot(sweep: Sweep, env: str, snr: float | None, path: Path) -> Path | None:
    """Median detection delay and mean accuracy against fault magnitude, one column per fault mode."""
    groups = [g for g in sweep.runs if g[0] == env and g[2] == snr]
    names = list(dict.fromkeys(n for g in groups for n in sweep.runs[g] if n != "healthy"))
    if len(sweep.magnitudes) < 2 or not names:
        return None
    fig, axes = plt.subplots(2, len(names), figsize=(3.2 * len(names), 5.5), squeeze=False, sharex=True)
    for group in groups:
        for j, name in enumerate(names):
            runs = sweep.runs[group].get(name, [])
            mags = sorted({r.magnitude for r in runs})
            delay = [
                np.median([r.duration if r.delay is None else r.delay for r in runs if r.magnitude == m]) for m in mags
            ]
            acc = [np.mean([r.accuracy for r in runs if r.magnitude == m]) for m in mags]
            axes[0, j].plot(mags, delay, "o-", label=group[1])
            axes[1, j].plot(mags, acc, "o-", label=group[1])
            axes[0, j].set_title(name, fontsize=10)
            axes[1, j].set_xlabel("magnitude (x default)")
    axes[0, 0].set_ylabel("median detection delay\n(ND = duration), samples")
    axes[1, 0].set_ylabel("diagnostic accuracy %")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{env}, {_snr_text(snr)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
