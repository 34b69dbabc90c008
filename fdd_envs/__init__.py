"""Gymnasium environments that simulate plants and inject faults.

Importing the package registers the envs::

    import gymnasium as gym
    import fdd_envs  # noqa: F401

    env = gym.make("fdd_envs/SeriesPlant-v0")
"""

from gymnasium.envs.registration import register, registry

from fdd_envs.core import Component, FaultMode, FaultSpec, PlantSchema, Signal

__version__ = "0.1.0"

#: Registered ids, each with a ``vector_entry_point`` (``gym.make_vec``).
ENV_IDS: tuple[str, ...] = ("fdd_envs/SeriesPlant-v0", "fdd_envs/AMB-v0", "fdd_envs/IntruderWall-v0")

_ENTRY_POINTS = {
    "fdd_envs/SeriesPlant-v0": "fdd_envs.series_plant:SeriesPlant",
    "fdd_envs/AMB-v0": "fdd_envs.amb.env:AMB",
    "fdd_envs/IntruderWall-v0": "fdd_envs.intruder.env:IntruderWall",
}

for _id, _target in _ENTRY_POINTS.items():
    if _id not in registry:
        register(id=_id, entry_point=f"{_target}Env", vector_entry_point=f"{_target}VectorEnv")


def schema_of(env) -> PlantSchema:
    """The :class:`PlantSchema` of an env (through any wrappers)."""
    unwrapped = getattr(env, "unwrapped", env)
    schema = getattr(unwrapped, "schema", None)
    if not isinstance(schema, PlantSchema):
        raise TypeError(f"{unwrapped!r} has no PlantSchema: it does not follow the fdd_envs contract")
    return schema


__all__ = ["ENV_IDS", "Component", "FaultMode", "FaultSpec", "PlantSchema", "Signal", "schema_of"]
