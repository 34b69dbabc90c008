"""``fdd-bench``: list envs and diagnosers, run, sweep, score on the suite, report, train, reproduce.

Each subcommand module has ``add_parser(subparsers)``, which adds its parser and sets ``func``;
:func:`main` runs the one asked for and turns errors into one line and an exit status.
"""

from __future__ import annotations

import argparse
import sys

from benchmarks import amb_signatures, speed
from benchmarks.cli import report, reproduce, run, suite, sweep, train
from benchmarks.cli.common import Parser, UsageError
from benchmarks.runner import DiagnoserError

#: The subcommand modules, in the order of ``fdd-bench --help``.
COMMANDS = (run, reproduce, sweep, suite, report, train, speed, amb_signatures)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="fdd-bench", description="Fault detection and diagnosis benchmark.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except (UsageError, ValueError) as exc:
        print(f"fdd-bench: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except DiagnoserError as exc:
        print(f"fdd-bench: diagnoser failed: {_one_line(exc)}", file=sys.stderr)
        return 1
    except MemoryError as exc:
        print(f"fdd-bench: error: out of memory ({_one_line(exc)})", file=sys.stderr)
        return 1
    except OSError as exc:  # a write that failed after the checks (a full disk)
        print(f"fdd-bench: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("fdd-bench: interrupted", file=sys.stderr)
        return 130
