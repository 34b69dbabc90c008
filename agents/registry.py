"""Finding diagnosers: by short name, by ``module:Class``, or through an entry point.

Third-party packages make their diagnosers known under the entry-point group
``fdd_bench.diagnosers`` (``name = "package.module:Class"``); they then appear in
``fdd-bench list`` and run with ``--agent name``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

ENTRY_POINT_GROUP = "fdd_bench.diagnosers"

BUILTIN: dict[str, str] = {
    "always-healthy": "agents.baselines:AlwaysHealthy",
    "random": "agents.baselines:RandomDiagnoser",
    "cusum": "agents.cusum.diagnoser:CusumDiagnoser",
    "intruder": "agents.intruder.diagnoser:IntruderDiagnoser",
    "sb3-ppo": "agents.rl.sb3:PPODiagnoser",
    "sb3-a2c": "agents.rl.sb3:A2CDiagnoser",
    "sb3-dqn": "agents.rl.sb3:DQNDiagnoser",
    "pattern": "agents.pattern.diagnoser:PatternDiagnoser",
    "pattern-collected": "agents.pattern.diagnoser:CollectedPatternDiagnoser",
    "bank": "agents.bank.diagnoser:ModelBankDiagnoser",
    "bank-collected": "agents.bank.diagnoser:CollectedBankDiagnoser",
}


def available() -> dict[str, str]:
    """Short name -> ``module:Class`` of every known diagnoser (built-in, then entry points)."""
    found = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def diagnoser_class(name: str) -> type:
    """The class named by a short name or by ``module:Class``."""
    target = available().get(name, name)
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"unknown diagnoser {name!r}; known: {', '.join(available())}; or give module:Class")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"cannot import module {module_name!r} for diagnoser {name!r}: {exc}") from None
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise ValueError(f"module {module_name!r} has no {attr!r} (diagnoser {name!r})")
    if not isinstance(obj, type):
        raise ValueError(f"{target!r} is not a class")
    for method in ("fit", "reset", "predict"):
        if not callable(getattr(obj, method, None)):
            raise ValueError(f"{target!r} is not a diagnoser: it has no {method}() method")
    return obj


def make_diagnoser(name: str, **params: Any) -> Any:
    """An instance of the diagnoser ``name`` built with ``params``; ``sb3:PATH`` loads a trained policy."""
    if name.startswith("sb3:"):
        from agents.rl.sb3 import load_policy

        return load_policy(name[4:], **params)
    cls = diagnoser_class(name)
    try:
        return cls(**params)
    except TypeError as exc:
        raise ValueError(f"diagnoser {name!r} does not take these parameters {params}: {exc}") from None
