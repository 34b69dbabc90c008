"""The intruder-game agent: the diagnoser (:mod:`~agents.intruder.diagnoser`), what it sees in a
camera image (:mod:`~agents.intruder.vision`) and the dissertation's small networks
(:mod:`~agents.intruder.nets`)."""

from agents.intruder.diagnoser import IntruderDiagnoser

__all__ = ["IntruderDiagnoser"]
