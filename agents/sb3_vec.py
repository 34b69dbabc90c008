"""Kept for one release: moved to :mod:`agents.rl.vec_env`; import it from there."""

from agents.rl.vec_env import *  # noqa: F403
