"""``fdd-bench reproduce NAME``: one of the dissertation's tables, ours beside the dissertation's."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from benchmarks import reproduce
from benchmarks.results import check_output


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "reproduce", help="reproduce a table of the dissertation, ours beside the dissertation's numbers"
    )
    parser.set_defaults(func=_run)
    names = parser.add_subparsers(dest="table", required=True, parser_class=type(parser), metavar="TABLE")
    for name, module_name in reproduce.available().items():
        module = importlib.import_module(module_name)
        table = names.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        table.add_argument("--seeds", type=int, default=5, metavar="N", help="seeds per row (default 5)")
        if getattr(module, "WRITES_JSON", True):  # a figure of one episode has its PNG only
            table.add_argument(
                "--json", type=Path, default=None, metavar="FILE", help="rows as JSON, the format of fdd-bench run"
            )
        table.add_argument("--out", type=Path, default=None, metavar="DIR", help="folder for figures (PNG)")
        if hasattr(module, "add_arguments"):
            module.add_arguments(table)
        table.set_defaults(module=module)


def _run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    check_output(getattr(args, "json", None), "--json")
    check_output(args.out, "--out", folder=True)
    return args.module.run(args)
