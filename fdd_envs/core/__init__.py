"""Shared pieces of every env: schema, faults, noise, the episode engine, the env bases."""

from fdd_envs.core.env import FaultEnv
from fdd_envs.core.faults import PROFILES, FaultSpec, parse_fault_list
from fdd_envs.core.noise import snr_to_sigma
from fdd_envs.core.plant import BASE_CONFIG, Plant
from fdd_envs.core.schema import HEALTHY, UNKNOWN, Component, FaultMode, PlantSchema, Signal
from fdd_envs.core.vector_env import FaultVectorEnv

__all__ = [
    "BASE_CONFIG",
    "HEALTHY",
    "PROFILES",
    "UNKNOWN",
    "Component",
    "FaultEnv",
    "FaultMode",
    "FaultSpec",
    "FaultVectorEnv",
    "Plant",
    "PlantSchema",
    "Signal",
    "parse_fault_list",
    "snr_to_sigma",
]
