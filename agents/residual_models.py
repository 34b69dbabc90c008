"""Kept for one release: moved to :mod:`agents.rl.residual_models`; import it from there."""

from agents.rl.residual_models import *  # noqa: F403
