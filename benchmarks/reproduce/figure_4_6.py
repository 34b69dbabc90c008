"""Figure 4.6: collected pattern recognition, the plant's classifier output and outputs."""

from __future__ import annotations

import argparse

from benchmarks.reproduce.figure_4_5 import figure

WRITES_JSON = False  # the figure (PNG) is the output: no rows to write


def run(args: argparse.Namespace) -> int:
    print(f"wrote {figure('pattern-collected', 'Figure 4.6: collected pattern recognition', args.out)}")
    return 0
