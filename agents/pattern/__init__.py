"""Pattern recognition: the diagnosers (:mod:`~agents.pattern.diagnoser`), their residual window
features (:mod:`~agents.pattern.features`) and training scenarios (:mod:`~agents.pattern.scenarios`)."""

from agents.pattern.diagnoser import CollectedPatternDiagnoser, PatternDiagnoser

__all__ = ["CollectedPatternDiagnoser", "PatternDiagnoser"]
