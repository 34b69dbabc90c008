"""AMB-v0: a one-axis active magnetic bearing (the env in :mod:`~fdd_envs.amb.env`, its physics
in :mod:`~fdd_envs.amb.physics`)."""

from fdd_envs.amb.env import AMB, PARAM_RANGES, AMBEnv, AMBVectorEnv, render_frame, touchdown_info
from fdd_envs.amb.physics import AMBParams

__all__ = ["AMB", "PARAM_RANGES", "AMBEnv", "AMBParams", "AMBVectorEnv", "render_frame", "touchdown_info"]
