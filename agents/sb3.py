"""Kept for one release: moved to :mod:`agents.rl.sb3`; import it from there."""

from agents.rl.sb3 import *  # noqa: F403
