"""Kept for one release: the IntruderWall env moved to :mod:`fdd_envs.intruder.env`; import it from there."""

from fdd_envs.intruder.env import LABEL_KEYS, MODES, IntruderWallEnv, IntruderWallVectorEnv

__all__ = ["LABEL_KEYS", "MODES", "IntruderWallEnv", "IntruderWallVectorEnv"]
