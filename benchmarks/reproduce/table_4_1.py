"""Table 4.1: the four chapter-4 approaches on SeriesPlant: training time, detection, accuracy."""

from __future__ import annotations

import argparse

from benchmarks.reproduce import chapter4
from benchmarks.reproduce.common import agents_argument, console, progress_bar
from benchmarks.results import write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    agents_argument(parser, list(chapter4.SEED))


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    with progress_bar("episodes", len(args.agents) * 5 * args.seeds) as advance:
        approaches = chapter4.run(args.agents, args.seeds, progress=advance)
    table = Table(
        title=f"Table 4.1 on SeriesPlant (ours: SNR 60 dB, {args.seeds} seeds; seed: noise-free)", title_justify="left"
    )
    for name in ("approach", "training s (ours / seed)", "detection % (ours / seed)", "accuracy % (ours / seed)",
                 "rows with false positives", "learned numbers", "settings"):  # fmt: skip
        table.add_column(name, justify="left" if name == "approach" else "right", no_wrap=name == "approach")
    for a in approaches:
        seed = chapter4.SEED[a.agent]
        table.add_row(
            seed["approach"],
            f"{a.train_seconds:.1f} / {seed['train']}",
            f"{a.detection:.0f} / {seed['detection']}",
            f"{a.accuracy:.1f} / {seed['accuracy']}",
            f"{a.false_positive_rows} of {len(a.rows)}",
            str(a.learned_numbers),
            str(a.settings),
        )
    console().print(table)
    console().print(
        "'learned numbers' (the arrays a trained diagnoser keeps) and 'settings' (its constructor arguments) "
        "replace the seed's subjective 'simplicity' column."
    )
    if args.json is not None:
        write_json(args.json, chapter4.result_json(approaches, args.seeds))
    return 0
