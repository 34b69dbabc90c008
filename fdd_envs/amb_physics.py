"""Kept for one release: the AMB physics moved to :mod:`fdd_envs.amb.physics`; import it from there."""

from fdd_envs.amb.physics import *  # noqa: F403
