"""The fault model bank: the diagnosers (:mod:`~agents.bank.diagnoser`), composed of their settings
(:mod:`~agents.bank.config`), their fitted models (:mod:`~agents.bank.models`) and one episode of
decisions: size bands (:mod:`~agents.bank.band_decisions` over :mod:`~agents.bank.bands`) or the
dissertation's Mamdani rules (:mod:`~agents.bank.fuzzy_decisions` over :mod:`~agents.bank.fuzzy`)."""

from agents.bank.config import BankConfig
from agents.bank.diagnoser import CollectedBankDiagnoser, ModelBankDiagnoser

__all__ = ["BankConfig", "CollectedBankDiagnoser", "ModelBankDiagnoser"]
