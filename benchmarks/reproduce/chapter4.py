"""The dissertation's chapter 4 on SeriesPlant: four approaches trained, scored and set beside its tables.

The approaches are pattern recognition and the fault model bank, each distributed (one per
component) and collected (one for the plant). The dissertation's numbers are Tables 4.1 to 4.3 (Matlab,
about 2008 hardware, noise-free); ours run at the env's default SNR (60 dB), on held-out
seeds 0..N-1, with the default fault magnitudes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.presets import table_preset
from benchmarks.runner import evaluate, train
from benchmarks.table import fault_row
from fdd_envs import FaultSpec

ENV = "fdd_envs/SeriesPlant-v0"

#: Tables 4.1 and 4.2 of the dissertation: total, model and classifier training time (s), detection
#: capability and diagnostic accuracy (%).
SEED = {
    "pattern": {"approach": "pattern recognition, distributed", "train": 2932, "model": 282, "classifier": 2650, "detection": 100, "accuracy": 25},
    "pattern-collected": {"approach": "pattern recognition, collected", "train": 3877, "model": 241, "classifier": 3636, "detection": 70, "accuracy": 10},
    "bank": {"approach": "fault model bank, distributed", "train": 486, "model": 486, "classifier": 0, "detection": 100, "accuracy": 70},
    "bank-collected": {"approach": "fault model bank, collected", "train": 397, "model": 397, "classifier": 0, "detection": 100, "accuracy": 70},
}  # fmt: skip

#: Table 4.3 of the dissertation: the networks (hidden neurons, epochs, type).
SEED_NETWORKS = {
    "pattern": "models TDNN 3 and 8 hidden (100, 150 epochs); classifiers TDNN 10 hidden (500 epochs)",
    "pattern-collected": "model TDNN 15 hidden (200 epochs); classifier TDNN 20 hidden (500 epochs)",
    "bank": "all models FFNN 10 hidden (100 epochs); fuzzy classifier, not trained",
    "bank-collected": "all models FFNN 10 hidden (100 epochs); fuzzy classifier, not trained",
}


@dataclass
class Approach:
    """One approach trained and (optionally) scored."""

    agent: str
    diagnoser: Any
    train_seconds: float
    timing: dict[str, float]
    rows: list[dict[str, Any]] = field(default_factory=list)
    score_seconds: float = 0.0

    @property
    def fault_rows(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["mode"] != "healthy"]

    @property
    def detection(self) -> float:
        rows = self.fault_rows
        return 100.0 * sum(r["detected_runs"] for r in rows) / sum(r["runs"] for r in rows)

    @property
    def accuracy(self) -> float:
        return float(np.mean([r["diagnostic_accuracy"] for r in self.fault_rows]))

    @property
    def false_positive_rows(self) -> int:
        return sum(bool(r["false_positives"]) for r in self.rows)

    @property
    def learned_numbers(self) -> int:
        """Numbers the training set (the arrays a saved diagnoser keeps): its measured size."""
        return int(sum(np.asarray(v).size for v in self.diagnoser.get_state().values()))

    @property
    def settings(self) -> int:
        """Constructor settings of the diagnoser: the measured stand-in for 'simplicity'."""
        return len(getattr(self.diagnoser, "params", {}))


def run(agents: list[str], seeds: int, score: bool = True, progress=None) -> list[Approach]:
    """Train each approach on SeriesPlant and score it on a fault-free run and every fault."""
    out = []
    for agent in agents:
        trained = train(agent, ENV, {}, params=table_preset(agent, "SeriesPlant"))
        timing = dict(getattr(trained.diagnoser, "timing", {}))
        approach = Approach(agent, trained.diagnoser, trained.train_seconds, timing)
        if score:
            schema = trained.diagnoser.schema
            scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states[1:])]
            t0 = time.perf_counter()
            records = evaluate(ENV, trained.diagnoser, scenarios, range(seeds), progress=progress)
            approach.score_seconds = time.perf_counter() - t0
            approach.rows = [fault_row(r, schema) for r in records]
        out.append(approach)
    return out


def result_json(approaches: list[Approach], seeds: int) -> dict[str, Any]:
    """The ``--json`` document: per approach the rows of ``fdd-bench run`` and the summary."""
    return {
        "env": ENV,
        "seeds": list(range(seeds)),
        "approaches": [
            {
                "agent": a.agent,
                "train_seconds": a.train_seconds,
                "timing": a.timing,
                "detection": a.detection if a.rows else None,
                "diagnostic_accuracy": a.accuracy if a.rows else None,
                "learned_numbers": a.learned_numbers,
                "seed": SEED[a.agent],
                "rows": a.rows,
            }
            for a in approaches
        ],
    }
