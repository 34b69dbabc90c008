"""A score card as people read it: markdown tables and plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suite.score import healthy_labelled_faulty

GROUP_WORDS = {
    "single": "single-fault",
    "double": "two-fault",
    "fault_free": "fault-free",
    "healthy_variation": "healthy-variation",
    "varied": "varied-plant single-fault",
}


def _pct(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{100 * value:.{digits}f}"


def _num(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _fp(entry: dict[str, Any]) -> str:
    if not entry["episodes"]:
        return "-"
    low, high = entry["ci95"]
    return f"{entry['count']}/{entry['episodes']} = {100 * entry['rate']:.1f} [{100 * low:.1f}, {100 * high:.1f}]"


def headline(cards: dict[str, Any]) -> str:
    """One line: the suite, its version, env, SNR, decision interval and size."""
    s = cards["suite"]
    sizes = ", ".join(f"{n} {GROUP_WORDS[g]}" for g, n in s["episodes"].items() if n)
    snr = "" if s["snr_db"] is None else f", SNR {s['snr_db']} dB"
    K = s.get("decision_interval")
    snr += "" if K is None else ", a decision every sample" if K == 1 else f", a decision every {K} samples"
    split = " (VALIDATION split)" if s.get("split") == "validation" else ""
    return f"suite {s['name']} v{s['version']}{split} on {s['env']}{snr}, scale {s['scale']:g}: {sizes} episodes"


def summary_rows(cards: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The first table: one row per diagnoser."""
    horizons = cards["suite"]["distribution"].get("delay_horizons", [1])
    bound = any("bound_after_ramp" in c["overall"] for c in cards["agents"].values())
    head = [
        "diagnoser", "accuracy %", "after ramp %", *(["isolation bound %"] if bound else []), "worst mode %",
        "detected %", "isolated %",
        "detected within " + "/".join(map(str, horizons)) + " %", "median delay", "delay / oracle",
        "FP fault-free % [95% CI]", "FP healthy variation % [95% CI]", "healthy samples labelled a fault %",
        "two faults: both isolated %", "varied plant: after ramp %",
    ]  # fmt: skip
    rows = []
    for agent, card in cards["agents"].items():
        o = card["overall"]
        if not o.get("episodes"):
            fps = [_fp(card["false_positives"][g]) for g in ("fault_free", "healthy_variation")]
            rows.append([agent, *["-"] * (len(head) - 6), *fps, _pct(healthy_labelled_faulty(card), 2), "-", "-"])
            continue
        worst = o.get("worst_mode")
        worst_text = "-" if worst is None else f"{worst} {card['modes'][worst]['diagnostic_accuracy']:.1f}"
        within = "/".join(_pct(o["detected_within"][str(h)], 0) for h in horizons)
        ratio = _num(o["oracle_ratio_median"], 2)
        if o["oracle_ratio_median"] is not None and not card["oracle_gamma_exact"]:
            ratio = "<= " + ratio
        rows.append([
            agent, _num(o["diagnostic_accuracy"]), _num(o["accuracy_after_ramp"]),
            *([_num(o.get("bound_after_ramp"))] if bound else []), worst_text,
            _pct(o["detection_rate"]), _pct(o["isolation_rate"]), within, _num(o["delay_km_median"], 0), ratio,
            _fp(card["false_positives"]["fault_free"]), _fp(card["false_positives"]["healthy_variation"]),
            _pct(healthy_labelled_faulty(card), 2), _pct(card["double"]["both_isolated_rate"]),
            _num(card.get("varied", {}).get("accuracy_after_ramp")),
        ])  # fmt: skip
    return head, rows


def mode_rows(card: dict[str, Any], horizons: list[int]) -> tuple[list[str], list[list[str]]]:
    """Per fault mode of one diagnoser."""
    bound = "bound_after_ramp" in card["overall"]  # the suite ran with --bound
    head = [
        "fault", "episodes", "detected %", "isolated %", "accuracy %", "after ramp %",
        *(["isolation bound %"] if bound else []),
        "within " + "/".join(map(str, horizons)) + " %", "median delay", "delay / oracle", "FP episodes %",
    ]  # fmt: skip
    rows = []
    for name, m in card["modes"].items():
        if not m["episodes"]:
            rows.append([name, "0", *["-"] * (len(head) - 2)])
            continue
        rows.append([
            name, str(m["episodes"]), _pct(m["detection_rate"]), _pct(m["isolation_rate"]), _num(m["diagnostic_accuracy"]),
            _num(m["accuracy_after_ramp"]), *([_num(m["bound_after_ramp"])] if bound else []),
            "/".join(_pct(m["detected_within"][str(h)], 0) for h in horizons),
            _num(m["delay_km_median"], 0), _num(m["oracle_ratio_median"], 2), _pct(m["false_positive_episodes"]),
        ])  # fmt: skip
    return head, rows


def _markdown_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def markdown(cards: dict[str, Any]) -> str:
    """The whole score card in markdown: the summary, then per diagnoser its modes and breakdowns."""
    horizons = cards["suite"]["distribution"].get("delay_horizons", [1])
    parts = [f"## {headline(cards)}", "", _markdown_table(*summary_rows(cards))]
    for agent, card in cards["agents"].items():
        parts += ["", f"### {agent}", ""]
        if card.get("train_error"):
            parts.append(f"training failed: {card['train_error']}")
            continue
        timing = card["diagnose_seconds_per_episode"]
        train = "-" if card["train_seconds"] is None else f"{card['train_seconds']:.1f} s"
        diag = "-" if timing is None else f"{1e3 * timing['median']:.1f} ms (slowest {1e3 * timing['max']:.1f} ms)"
        missing = f", {card['episodes_missing']} not run yet" if card.get("episodes_missing") else ""
        parts.append(
            f"training {train}; diagnosis per episode {diag}; {card['episodes_failed']} episodes failed{missing}"
        )
        if card["errors"]:
            parts.append("errors: " + "; ".join(card["errors"]))
        parts += ["", _markdown_table(*mode_rows(card, horizons))]
        for key, title in (
            ("by_size", "by size (sign, quartile of the mode's interval: 1 nearest no fault)"),
            ("by_profile", "by profile"),
            ("by_onset_phase", "by onset phase (onset mod the decision interval)"),
        ):
            rows = card[key]
            if len(rows) < 2:
                continue
            parts += ["", f"{title}:", ""]
            parts.append(
                _markdown_table(
                    ["", "episodes", "detected %", "accuracy %", "after ramp %", "median delay"],
                    [
                        [
                            str(r["key"]),
                            str(r["episodes"]),
                            _pct(r["detection_rate"]),
                            _num(r["diagnostic_accuracy"]),
                            _num(r["accuracy_after_ramp"]),
                            _num(r["delay_km_median"], 0),
                        ]
                        for r in rows
                    ],
                )
            )
    return "\n".join(parts) + "\n"


def plot(cards: dict[str, Any], path: str | Path) -> Path:
    """Four panels over every diagnoser: accuracy per mode (after the ramp, with the isolation
    bound where the suite ran with it), against size, share detected within h, accuracy against
    onset phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = [a for a, c in cards["agents"].items() if c["overall"].get("episodes")]
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax = axes[0, 0]
    modes = list(next(iter(cards["agents"].values()))["modes"]) if cards["agents"] else []
    width = 0.8 / max(len(agents), 1)
    marked = False
    for i, agent in enumerate(agents):
        card = cards["agents"][agent]["modes"]
        acc = [card[m].get("accuracy_after_ramp") or 0.0 for m in modes]
        ax.barh(np.arange(len(modes)) + i * width, acc, height=width, label=agent)
        bound = [
            (y, card[m]["bound_after_ramp"]) for y, m in enumerate(modes) if card[m].get("bound_after_ramp") is not None
        ]
        if bound:  # the suite ran with --bound: the most a diagnoser at this one's false-alarm rate could name
            y, b = np.array(bound).T
            ax.scatter(b, y + i * width, marker="|", s=120, color="k", label=None if marked else "isolation bound")
            marked = True
    ax.set(
        yticks=np.arange(len(modes)) + 0.4 - width / 2,
        xlabel="accuracy % (incipient faults after the ramp)",
        xlim=(0, 100),
        title="per fault mode",
    )
    ax.set_yticklabels(modes, fontsize=8)
    ax.invert_yaxis()
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    for agent in agents:
        rows = cards["agents"][agent]["by_size"]
        for sign, style in (("+", "-o"), ("-", "--s")):
            pts = sorted((int(r["key"][1:]), r["diagnostic_accuracy"]) for r in rows if r["key"].startswith(sign))
            if pts:
                ax.plot(*zip(*pts, strict=True), style, label=f"{agent} {sign}")
    ax.set(xlabel="size quartile of the mode's interval (1: nearest no fault)", ylabel="accuracy %", ylim=(0, 100),
           xticks=[1, 2, 3, 4], title="against fault size (+: above neutral, -: below)")  # fmt: skip
    _legend(ax)
    ax = axes[1, 0]
    for agent in agents:
        curve = cards["agents"][agent]["overall"]["detected_within_curve"]
        ax.step(curve["h"], np.array(curve["share"]) * 100, where="post", label=agent)
    ax.set(xscale="log", xlabel="samples after the onset", ylabel="faults detected %", ylim=(0, 100),
           title="detected within h (misses count)")  # fmt: skip
    _legend(ax)
    ax = axes[1, 1]
    for agent in agents:
        rows = cards["agents"][agent]["by_onset_phase"]
        if rows:
            ax.plot([r["key"] for r in rows], [r["diagnostic_accuracy"] for r in rows], "-o", label=agent)
    ax.set(xlabel="onset mod decision interval", ylabel="accuracy %", ylim=(0, 100), title="against onset phase")
    _legend(ax)
    fig.suptitle(headline(cards), fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_confusion(card: dict[str, Any], agent: str, path: str | Path) -> Path:
    """Per component: the share of each true mode's samples given each label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parts = card["confusion"]
    fig, axes = plt.subplots(1, len(parts), figsize=(3.2 * len(parts), 3.4), squeeze=False)
    for ax, (name, c) in zip(axes[0], parts.items(), strict=True):
        counts = np.asarray(c["counts"], float)
        share = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
        ax.imshow(share, vmin=0, vmax=1, cmap="Blues")
        for (i, j), v in np.ndenumerate(share):
            if counts[i].sum():
                ax.text(
                    j, i, f"{100 * v:.0f}", ha="center", va="center", fontsize=7, color="white" if v > 0.5 else "black"
                )
        ax.set_xticks(range(len(c["labels"])), c["labels"], rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(c["truth"])), c["truth"], fontsize=7)
        ax.set_title(name, fontsize=9)
    fig.suptitle(f"{agent}: % of each true mode's samples by label", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _legend(ax: Any) -> None:
    """A legend where something was drawn (an env without sizes or onsets leaves a panel empty)."""
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8)
