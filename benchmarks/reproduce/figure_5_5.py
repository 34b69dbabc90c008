"""Figure 5.5: the most likely current condition for actuator 2 (its label over time) in an act2 fault.

The bank is trained as for ``table-5.1`` (or ``--table``); the figure shows act2's current
and the mode the bank picks beside the true one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.plots import plot_diagnosis
from benchmarks.reproduce import chapter5

WRITES_JSON = False  # the figure (PNG) is the output: no rows to write

UNIT = "act2"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    chapter5.table_argument(parser)
    parser.add_argument("--fault", default="open_circuit", help="act2's fault mode (default open_circuit)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")


def run(args: argparse.Namespace) -> int:
    snr, train_snr = chapter5.PRESETS[args.table]
    diagnoser, record = chapter5.trained_fault_episode(UNIT, args)
    (score,) = [s for s, n in zip(record.scores, diagnoser.schema.component_names, strict=True) if n == UNIT]
    delay = "ND" if score.detection_delay is None else f"{score.detection_delay}"
    title = (
        f"Figure 5.5: the most likely current condition for actuator 2 ({UNIT}.{args.fault}, SNR {snr:g}, "
        f"trained at {train_snr:g}, seed {args.seed}, sensor zero at {chapter5.ORIGIN_WORDS[args.sensor_origin]})"
        f"\ndetection delay {delay} samples, accuracy {score.accuracy:.1f}%"
    )
    path = (args.out or Path("results")) / "figure-5-5.png"
    plot_diagnosis(record, diagnoser.schema, path, title, components=[UNIT])
    print(f"wrote {path}: detection delay {delay}, accuracy {score.accuracy:.1f}%")
    return 0
