"""The CUSUM diagnoser (:mod:`~agents.cusum.diagnoser`) and the CUSUM statistics it and the
benchmark's detection bound use (:mod:`~agents.cusum.stats`)."""

from agents.cusum.diagnoser import CusumDiagnoser

__all__ = ["CusumDiagnoser"]
