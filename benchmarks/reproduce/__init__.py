"""Reproductions of the dissertation's tables and figures, one module per table.

``fdd-bench reproduce table-4.1`` runs ``benchmarks.reproduce.table_4_1``; a module there has a
docstring (its help line), ``add_arguments(parser)`` (optional) and ``run(args) -> int``, and
prints ours beside the dissertation's numbers. ``--json FILE`` writes rows in the format of
``fdd-bench run``.
"""

from __future__ import annotations

import pkgutil


def available() -> dict[str, str]:
    """``table-4.1`` -> module name, for every module in this package."""
    found = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith(("table_", "figure_")):
            kind, _, number = info.name.partition("_")
            found[f"{kind}-{number.replace('_', '.')}"] = f"{__name__}.{info.name}"
    return dict(sorted(found.items()))
