"""Figure 5.8: mean squared diagnostic error (100 - accuracy) over the 13 AMB faults per SNR setting, ours beside the dissertation's.

As ``figure-5.7`` (same runs and ``--from FILE``), the other metric.
"""

from __future__ import annotations

import argparse

from benchmarks.reproduce.figure_5_7 import add_arguments, figure

__all__ = ["add_arguments", "run"]


def run(args: argparse.Namespace) -> int:
    return figure(args, "error", "figure-5-8.png", "Figure 5.8: mean squared error of the diagnostic accuracy")
