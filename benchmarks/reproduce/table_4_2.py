"""Table 4.2: training time of the chapter-4 approaches, split into models and classifier."""

from __future__ import annotations

import argparse

from benchmarks.reproduce import chapter4
from benchmarks.reproduce.common import agents_argument, console
from benchmarks.results import write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    agents_argument(parser, list(chapter4.SEED))


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    approaches = chapter4.run(args.agents, args.seeds, score=False)
    table = Table(title="Table 4.2 on SeriesPlant: training time (s), ours / seed", title_justify="left")
    for name in ("approach", "total", "making data", "models", "classifier"):
        table.add_column(name, justify="left" if name == "approach" else "right")
    for a in approaches:
        seed = chapter4.SEED[a.agent]
        t = a.timing
        data = f"{t['data_seconds']:.1f}" if "data_seconds" in t else "-"
        model = f"{t['model_seconds']:.1f}" if "model_seconds" in t else f"{a.train_seconds:.1f}"
        clf = f"{t['classifier_seconds']:.1f}" if "classifier_seconds" in t else "0 (fuzzy, not trained)"
        table.add_row(seed["approach"], f"{a.train_seconds:.1f} / {seed['train']}", data,
                      f"{model} / {seed['model']}", f"{clf} / {seed['classifier']}")  # fmt: skip
    console().print(table)
    console().print(
        "The seed counted making the classifier's training data in its classifier time; ours shows it apart."
    )
    if args.json is not None:
        write_json(args.json, chapter4.result_json(approaches, args.seeds))
    return 0
