"""Per-fault result rows (the dissertation's Table 5.1 shape, with spreads over seeds) and their output.

A row is a plain dict, the same in the printed table, ``--json`` and (later) sweep stores:
``component``, ``mode``, ``runs``, ``detected_runs``, ``detection_delay`` (median over
detected runs, samples; ``None`` if none), ``detection_delay_range`` ([min, max]),
``isolation_delay`` (median over runs that isolated), ``isolated_runs``,
``diagnostic_accuracy`` (mean %), ``diagnostic_accuracy_std``, ``false_positives``
(component names seen in any run), ``false_alarm_rate`` (per healthy sample). The healthy row
has ``mode == "healthy"``, ``component == None``, ``arl0`` (mean samples to a false alarm;
``None`` if none was seen in ``healthy_samples`` watched samples).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.metrics import arl0, false_alarm_rate
from benchmarks.runner import EpisodeRecord
from fdd_envs import PlantSchema


def scenario_name(scenario: Sequence[Any]) -> str:
    """``healthy`` or ``component.mode[+component.mode...]``."""
    return "+".join(f"{s.component}.{s.mode}" for s in scenario) or "healthy"


def _median(values: list[int]) -> float | None:
    return float(np.median(values)) if values else None


def fault_row(records: Sequence[EpisodeRecord], schema: PlantSchema) -> dict[str, Any]:
    """Aggregate the runs of one single-fault scenario (or a healthy one)."""
    names = schema.component_names
    scenario = records[0].scenario
    fps = sorted({names[c] for r in records for c, s in enumerate(r.scores) if s.false_positive}, key=names.index)
    row: dict[str, Any] = {"scenario": scenario_name(scenario), "runs": len(records)}
    if not scenario:
        return _healthy_row(row, records, fps, schema)
    return _faulty_row(row, records, fps, names)


def _healthy_row(
    row: dict[str, Any], records: Sequence[EpisodeRecord], fps: list[str], schema: PlantSchema
) -> dict[str, Any]:
    """False alarms of fault-free runs: which components, how often, the mean run length to one."""
    scores = [s for r in records for s in r.scores]
    row.update(component=None, mode="healthy")
    row["false_positives"] = fps
    row["false_alarm_rate"] = false_alarm_rate(scores)
    a = arl0([r.scores for r in records], schema.warmup)
    row["arl0"] = None if a == float("inf") else a  # None: no false alarm at all
    row["healthy_samples"] = sum(s.healthy_samples for s in scores)
    return row


def _faulty_row(
    row: dict[str, Any], records: Sequence[EpisodeRecord], fps: list[str], names: Sequence[str]
) -> dict[str, Any]:
    """Detection, isolation and accuracy on the faulty components (a run's first of them to be seen)."""
    scenario = records[0].scenario
    faulty = [names.index(s.component) for s in scenario]
    targets = [[r.scores[c] for c in faulty] for r in records]
    detected = _first_delays(targets, "detection_delay")
    isolated = _first_delays(targets, "isolation_delay")
    accuracy = [float(np.mean([s.accuracy for s in t])) for t in targets]
    row.update(
        component="+".join(s.component for s in scenario),
        mode="+".join(s.mode for s in scenario),
        detected_runs=len(detected),
        detection_delay=_median(detected),
        detection_delay_range=[min(detected), max(detected)] if detected else None,
        isolated_runs=len(isolated),
        isolation_delay=_median(isolated),
        diagnostic_accuracy=float(np.mean(accuracy)),
        diagnostic_accuracy_std=float(np.std(accuracy)),
        false_positives=fps,
        false_alarm_rate=false_alarm_rate([s for r in records for s in r.scores]),
    )
    return row


def _first_delays(targets: list[list[Any]], delay: str) -> list[int]:
    """Per run that has one, the earliest ``delay`` among the faulty components' scores."""
    return [min(d) for t in targets if (d := [getattr(s, delay) for s in t if getattr(s, delay) is not None])]


def _fmt(value: Any, digits: int = 0) -> str:
    if value is None:
        return "ND"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def render_rows(rows: Sequence[dict[str, Any]], title: str) -> Any:
    """A rich Table of the rows."""
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for name in ("fault", "detected", "detection delay", "isolation delay", "diagnostic accuracy %", "false positives"):
        table.add_column(name, justify="left" if name in ("fault", "false positives") else "right")
    for row in rows:
        fps = ", ".join(row["false_positives"]) or "-"
        if row["mode"] == "healthy":
            rate, a = row["false_alarm_rate"], row["arl0"]
            arl = f"> {row['healthy_samples']}" if a is None else f"{a:.0f}"
            table.add_row("healthy", "-", f"FA rate {rate:.2e}", f"ARL0 {arl}", "-", fps)
            continue
        spread = row["detection_delay_range"]
        delay = _fmt(row["detection_delay"], 1) + (f" [{spread[0]}-{spread[1]}]" if spread else "")
        accuracy = f"{row['diagnostic_accuracy']:.1f} ± {row['diagnostic_accuracy_std']:.1f}"
        table.add_row(
            row["scenario"],
            f"{row['detected_runs']}/{row['runs']}",
            delay,
            _fmt(row["isolation_delay"], 1),
            accuracy,
            fps,
        )
    return table
