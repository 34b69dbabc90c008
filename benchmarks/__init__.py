"""The benchmark harness and the ``fdd-bench`` CLI: scoring, sweeps, the held-out suite, the
dissertation's tables."""
