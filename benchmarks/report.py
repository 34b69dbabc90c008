"""Tables and plots of a sweep folder: per-fault tables, the dissertation's MSE bars, trade-off curves,
magnitude curves, and detection delays as ratios to the oracle bound.

Delays against the oracle are compared as run lengths (samples seen up to the alarm:
``delay + 1``), at the false-alarm rate the agent variant showed at that env and SNR in its
fault-free episodes (the table's healthy row). When it showed none, the oracle is taken at an
ARL0 equal to the healthy samples watched, a lower ARL0 than the truth, so the ratio shown is
an upper bound (marked ``<=``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.metrics import ComponentScore, mean_squared_errors
from benchmarks.oracle import held_to, transient_run_length
from benchmarks.runner import EpisodeRecord
from benchmarks.store import SweepStore
from benchmarks.table import fault_row
from fdd_envs import FaultSpec, PlantSchema, schema_of

Group = tuple[str, str, float | None]  # env, agent, snr


@dataclass
class Run:
    """One finished episode task, as the report needs it."""

    magnitude: float | None
    seed_index: int
    record: EpisodeRecord  # without signals: scenario and scores only

    @property
    def duration(self) -> int:
        return max(s.duration for s in self.record.scenario)

    @property
    def delay(self) -> int | None:
        """Detection delay of the faulty components (the earliest), ``None`` if missed."""
        d = [s.detection_delay for s in self.record.scores if s.faulty and s.detection_delay is not None]
        return min(d) if d else None

    @property
    def accuracy(self) -> float:
        return float(np.mean([s.accuracy for s in self.record.scores if s.faulty]))


class Sweep:
    """A sweep folder's results, grouped for the report."""

    def __init__(self, folder: str | Path):
        with SweepStore(folder, read_only=True) as store:
            self.settings = store.manifest["settings"]
            rows = list(store.rows())
        self.folder = Path(folder)
        self.failed = [r for r in rows if r["status"] != "done"]
        self.runs: dict[Group, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
        self.oracle: dict[tuple, np.ndarray] = {}
        for r in rows:
            if r["status"] != "done":
                continue
            if r["kind"] == "oracle":
                self.oracle[(r["env"], r["snr"], r["magnitude"], r["scenario"], r["seed_index"])] = np.array(
                    r["result"]["info"]
                )
                continue
            res = r["result"]
            record = EpisodeRecord(
                seed=r["seed"],
                scenario=tuple(FaultSpec(**s) for s in res["scenario"]),
                signals=np.zeros((0, 0)),
                truth=np.zeros((0, 0), np.int64),
                labels=np.zeros((0, 0), np.int64),
                length=res["length"],
                diagnose_seconds=res["diagnose_seconds"],
                env_seconds=res["env_seconds"],
                scores=[ComponentScore(**s) for s in res["scores"]],
            )
            self.runs[(r["env"], r["agent"], r["snr"])][r["scenario"]].append(
                Run(r["magnitude"], r["seed_index"], record)
            )
        self._schemas: dict[str, PlantSchema] = {}

    def schema(self, env_id: str) -> PlantSchema:
        if env_id not in self._schemas:
            env = gym.make(env_id, disable_env_checker=True, **self.settings["env_params"])
            self._schemas[env_id] = schema_of(env)
            env.close()
        return self._schemas[env_id]

    @property
    def magnitudes(self) -> list[float]:
        return list(self.settings["magnitudes"])

    def fault_runs(self, group: Group, magnitude: float) -> dict[str, list[Run]]:
        """Faulty scenarios of a group at one magnitude, in the order of the schema's modes."""
        return {
            name: [r for r in runs if r.magnitude == magnitude]
            for name, runs in self.runs[group].items()
            if name != "healthy" and any(r.magnitude == magnitude for r in runs)
        }

    def gamma(self, group: Group) -> tuple[float, bool]:
        """ARL0 the oracle is held to for a group, and whether it is exact (a false alarm was seen)."""
        return held_to([s for r in self.runs[group].get("healthy", []) for s in r.record.scores])

    def oracle_ratio(self, group: Group, name: str, run: Run) -> float | None:
        """The run's detection run length over the oracle's (missed: the fault duration)."""
        info = self.oracle.get((group[0], group[2], run.magnitude, name, run.seed_index))
        if info is None:
            return None
        bound = transient_run_length(info, self.gamma(group)[0]) or run.duration
        delay = run.duration if run.delay is None else run.delay + 1
        return delay / bound


def fault_table(sweep: Sweep, group: Group, magnitude: float) -> list[dict[str, Any]]:
    """``fault_row`` rows (healthy first), each with the median oracle ratio."""
    schema = sweep.schema(group[0])
    rows = []
    healthy = sweep.runs[group].get("healthy", [])
    if healthy:
        rows.append(fault_row([r.record for r in healthy], schema))
    for name, runs in sweep.fault_runs(group, magnitude).items():
        row = fault_row([r.record for r in runs], schema)
        ratios = [x for r in runs if (x := sweep.oracle_ratio(group, name, r)) is not None]
        row["oracle_ratio"] = float(np.median(ratios)) if ratios else None
        rows.append(row)
    return rows


def _num(value: float | None, digits: int = 1) -> str:
    return "ND" if value is None else f"{value:.{digits}f}"


def markdown_table(rows: Sequence[dict[str, Any]], exact: bool = True) -> str:
    """The per-fault table in markdown (the shape of the dissertation's Table 5.1, with spreads)."""
    head = "| fault | detected | detection delay (median [range]) | isolation delay | diagnostic accuracy % | false positives | delay / oracle |"
    lines = [head, "|" + "---|" * 7]
    for row in rows:
        fps = ", ".join(row["false_positives"]) or "-"
        if row["mode"] == "healthy":
            arl = f"> {row['healthy_samples']}" if row["arl0"] is None else f"{row['arl0']:.0f}"
            lines.append(
                f"| healthy | - | false-alarm rate {row['false_alarm_rate']:.2e} | ARL0 {arl} | - | {fps} | - |"
            )
            continue
        spread = row["detection_delay_range"]
        delay = _num(row["detection_delay"]) + (f" [{spread[0]}-{spread[1]}]" if spread else "")
        ratio = row.get("oracle_ratio")
        ratio_text = "-" if ratio is None else ("" if exact else "<= ") + f"{ratio:.2f}"
        lines.append(
            f"| {row['scenario']} | {row['detected_runs']}/{row['runs']} | {delay} | {_num(row['isolation_delay'])} | "
            f"{row['diagnostic_accuracy']:.1f} ± {row['diagnostic_accuracy_std']:.1f} | {fps} | {ratio_text} |"
        )
    return "\n".join(lines)


def mse_by_seed(sweep: Sweep, group: Group, magnitude: float) -> tuple[np.ndarray, np.ndarray]:
    """Per seed: mean squared detection delay over the faults (ND = the fault's duration) and
    mean squared diagnostic error ``(100 - accuracy)^2`` (figs 5.7 and 5.8)."""
    per_seed: dict[int, list[tuple[int | None, float, int]]] = defaultdict(list)
    for runs in sweep.fault_runs(group, magnitude).values():
        for r in runs:
            per_seed[r.seed_index].append((r.delay, r.accuracy, r.duration))
    values = np.array([mean_squared_errors(v) for _, v in sorted(per_seed.items())]).reshape(-1, 2)
    return values[:, 0], values[:, 1]


def trade_off(
    sweep: Sweep, env: str, snr: float | None, magnitude: float
) -> dict[str, list[tuple[float, float, bool]]]:
    """Per agent (variants pooled by base name): ``(false-alarm rate, mean run length, exact)`` per variant.

    The run length is ``delay + 1`` (ND: the fault duration), averaged over faults and seeds; a
    variant with no false alarm is placed at one alarm per healthy sample watched (``exact`` False).
    """
    out: dict[str, list[tuple[float, float, bool]]] = defaultdict(list)
    for group in sweep.runs:
        if group[0] != env or group[2] != snr:
            continue
        lengths = [
            r.duration if r.delay is None else r.delay + 1
            for runs in sweep.fault_runs(group, magnitude).values()
            for r in runs
        ]
        if not lengths:
            continue
        gamma, exact = sweep.gamma(group)
        out[group[1].split("[")[0]].append((1.0 / gamma, float(np.mean(lengths)), exact))
    return {k: sorted(v) for k, v in out.items()}


def oracle_curve(sweep: Sweep, env: str, snr: float | None, magnitude: float, rates: np.ndarray) -> np.ndarray | None:
    """Mean oracle run length over faults and seeds at each false-alarm rate (missed: the duration)."""
    curves = []
    for (e, s, m, name, _), info in sweep.oracle.items():
        if e != env or s != snr or m != magnitude:
            continue
        duration = next(
            (r.duration for g, by in sweep.runs.items() if g[0] == env for r in by.get(name, [])), len(info)
        )
        curves.append([transient_run_length(info, 1.0 / q) or duration for q in rates])
    return np.mean(curves, axis=0) if curves else None


def smallest_detectable(sweep: Sweep, group: Group) -> dict[str, float | None]:
    """Per fault mode, the smallest magnitude at which every run was detected (None: at none)."""
    out: dict[str, float | None] = {}
    for name, runs in sweep.runs[group].items():
        if name == "healthy":
            continue
        ok = [
            m for m in sorted({r.magnitude for r in runs}) if all(r.delay is not None for r in runs if r.magnitude == m)
        ]
        out[name] = ok[0] if ok else None
    return out
