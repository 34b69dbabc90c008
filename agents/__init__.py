"""Diagnosers that observe fdd_envs and label every component at every step."""

from agents.base import HELD_OUT_SEED_BASE, TRAIN_SEED_BASE, BaseDiagnoser, Budget, Diagnoser, EnvMaker
from agents.registry import ENTRY_POINT_GROUP, available, diagnoser_class, make_diagnoser

__all__ = [
    "ENTRY_POINT_GROUP",
    "HELD_OUT_SEED_BASE",
    "TRAIN_SEED_BASE",
    "BaseDiagnoser",
    "Budget",
    "Diagnoser",
    "EnvMaker",
    "available",
    "diagnoser_class",
    "make_diagnoser",
]
