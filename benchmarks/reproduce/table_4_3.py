"""Table 4.3: the networks of the chapter-4 approaches, ours beside the dissertation's."""

from __future__ import annotations

import argparse

from benchmarks.reproduce import chapter4
from benchmarks.reproduce.common import agents_argument, console
from benchmarks.results import write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    agents_argument(parser, list(chapter4.SEED))


def describe(diagnoser) -> str:
    """Our networks, read off the trained diagnoser."""
    p = diagnoser.params
    taps = f"{p.get('in_taps')} input taps, {p.get('out_taps')} output taps from lag {p.get('horizon')}"
    units = getattr(diagnoser, "units", [])
    n_models = sum(len(u.modes) for u in units) if "classifier_hidden" not in p else len(units)
    text = f"{n_models} TDNN model(s): linear + {p.get('hidden')} tanh hidden, {taps}, {p.get('epochs')} Adam epochs"
    if "classifier_hidden" in p:
        text += f"; {len(units)} classifier(s): MLP 2x{p['classifier_hidden']} tanh, {p['classifier_epochs']} epochs"
    else:
        text += "; Mamdani fuzzy classifier (rules, not trained)"
    return text


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    approaches = chapter4.run(args.agents, args.seeds, score=False)
    table = Table(title="Table 4.3: networks", title_justify="left", show_lines=True)
    for name in ("approach", "ours", "learned numbers", "seed"):
        table.add_column(name)
    for a in approaches:
        table.add_row(
            chapter4.SEED[a.agent]["approach"],
            describe(a.diagnoser),
            str(a.learned_numbers),
            chapter4.SEED_NETWORKS[a.agent],
        )
    console().print(table)
    if args.json is not None:
        rows = [
            {
                "agent": a.agent,
                "approach": chapter4.SEED[a.agent]["approach"],
                "ours": describe(a.diagnoser),
                "learned_numbers": a.learned_numbers,
                "seed": chapter4.SEED_NETWORKS[a.agent],
            }
            for a in approaches
        ]
        write_json(args.json, {"table": "4.3", "env": chapter4.ENV, "rows": rows})
    return 0
