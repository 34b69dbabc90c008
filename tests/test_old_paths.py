"""The module paths of the layout before the packages, kept for one release: they give the same objects."""

import importlib

import pytest

MOVED = [
    ("fdd_envs.amb_physics", "AMBParams", "fdd_envs.amb.physics"),
    ("fdd_envs.amb_physics", "plant_sample", "fdd_envs.amb.physics"),
    ("fdd_envs.amb", "AMBEnv", "fdd_envs.amb.env"),
    ("fdd_envs.amb", "AMBParams", "fdd_envs.amb.physics"),
    ("fdd_envs.intruder_wall", "IntruderWallEnv", "fdd_envs.intruder.env"),
    ("fdd_envs.intruder_wall", "IntruderWallVectorEnv", "fdd_envs.intruder.env"),
    ("agents.sb3", "PPODiagnoser", "agents.rl.sb3"),
    ("agents.sb3", "load_policy", "agents.rl.sb3"),
    ("agents.sb3", "VALIDATION_SEED_BASE", "agents.rl.sb3"),
    ("agents.sb3_vec", "FaultVecEnvAdapter", "agents.rl.vec_env"),
    ("agents.residual_models", "ResidualModel", "agents.rl.residual_models"),
    ("agents.residual_models", "ArxResiduals", "agents.rl.residual_models"),
    ("agents.intruder", "IntruderDiagnoser", "agents.intruder.diagnoser"),
    ("agents.cusum", "CusumDiagnoser", "agents.cusum.diagnoser"),
    ("agents.pattern", "PatternDiagnoser", "agents.pattern.diagnoser"),
    ("agents.pattern", "CollectedPatternDiagnoser", "agents.pattern.diagnoser"),
    ("agents.model_bank", "ModelBankDiagnoser", "agents.bank.diagnoser"),
    ("agents.model_bank", "CollectedBankDiagnoser", "agents.bank.diagnoser"),
]


@pytest.mark.parametrize(("old", "name", "new"), MOVED)
def test_old_module_paths_give_the_new_objects(old, name, new):
    assert getattr(importlib.import_module(old), name) is getattr(importlib.import_module(new), name)
