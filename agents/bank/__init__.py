"""The fault model bank: the diagnosers (:mod:`~agents.bank.diagnoser`), the size-band decisions
(:mod:`~agents.bank.bands`), the dissertation's Mamdani decisions
(:mod:`~agents.bank.fuzzy_decisions`) and their rules engine (:mod:`~agents.bank.fuzzy`)."""

from agents.bank.diagnoser import CollectedBankDiagnoser, ModelBankDiagnoser

__all__ = ["CollectedBankDiagnoser", "ModelBankDiagnoser"]
