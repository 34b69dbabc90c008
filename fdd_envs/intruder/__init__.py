"""IntruderWall-v0: the intruder game (the env in :mod:`~fdd_envs.intruder.env`, its rules in
:mod:`~fdd_envs.intruder.game`, its camera in :mod:`~fdd_envs.intruder.render`)."""

from fdd_envs.intruder.env import LABEL_KEYS, MODES, IntruderWallEnv, IntruderWallVectorEnv

__all__ = ["LABEL_KEYS", "MODES", "IntruderWallEnv", "IntruderWallVectorEnv"]
