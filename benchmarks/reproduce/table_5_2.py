"""Table 5.2 (AMB, SNR 55): the distributed fault model bank per fault, beside the dissertation's."""

from __future__ import annotations

import argparse

from benchmarks.reproduce.table_5_1 import add_arguments, reproduce

__all__ = ["add_arguments", "run"]


def run(args: argparse.Namespace) -> int:
    return reproduce("5.2", args)
