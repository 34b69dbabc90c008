"""Reinforcement-learning diagnosers: stable-baselines3 policies (:mod:`~agents.rl.sb3`), the SB3
vec env over the batched fault envs (:mod:`~agents.rl.vec_env`) and the residuals a policy may
observe (:mod:`~agents.rl.residual_models`)."""

from agents.rl.residual_models import ArxResiduals, ResidualModel
from agents.rl.sb3 import A2CDiagnoser, DQNDiagnoser, PPODiagnoser, Sb3Diagnoser, load_policy

__all__ = [
    "A2CDiagnoser",
    "ArxResiduals",
    "DQNDiagnoser",
    "PPODiagnoser",
    "ResidualModel",
    "Sb3Diagnoser",
    "load_policy",
]
