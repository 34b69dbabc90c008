"""Kept for one release: moved to :mod:`agents.bank.diagnoser`; import it from :mod:`agents.bank`."""

from agents.bank.diagnoser import *  # noqa: F403
