"""A bounded fuzz of every env: any constructor arguments, reset options and actions either work
(finite observations in the observation space) or raise one ValueError; nothing else escapes."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fdd_envs
from fdd_envs import FaultSpec

SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3000),
    st.sampled_from([-(10**30), 2**63 + 1, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.sampled_from(["rgb", "symbolic", "random", "dim", "abrupt", "incipient", "numpy"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=3), inner, max_size=2)),
    max_leaves=6,
)


def _defaults(env_id: str) -> dict[str, Any]:
    env = gym.make(env_id, disable_env_checker=True)
    config = env.unwrapped.config
    env.close()
    return config


def _near(default: Any) -> st.SearchStrategy:
    """A value near a default (its type, changed), or anything."""
    if isinstance(default, bool):
        return st.one_of(st.booleans(), VALUES)
    if isinstance(default, int):
        return st.one_of(st.integers(-2, 3 * default + 3), VALUES)
    if isinstance(default, float):
        return st.one_of(st.floats(-3 * abs(default) - 1, 3 * abs(default) + 1), st.just(default * 1e300), VALUES)
    if isinstance(default, (tuple, list)):
        return st.one_of(
            st.lists(st.one_of(*(_near(d) for d in default[:2])) if default else VALUES, max_size=4), VALUES
        )
    return VALUES


@st.composite
def kwargs(draw, defaults: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in draw(st.lists(st.sampled_from(sorted(defaults)), max_size=3, unique=True)):
        default = defaults[key]
        if isinstance(default, dict) and default and draw(st.booleans()):
            subkeys = draw(st.lists(st.sampled_from(sorted(default)), min_size=1, max_size=3, unique=True))
            out[key] = {k: draw(_near(default[k])) for k in subkeys}
        else:
            out[key] = draw(_near(default))
    if draw(st.integers(0, 9)) == 0:
        out[draw(st.text(min_size=1, max_size=4))] = draw(VALUES)
    return out


@st.composite
def faults(draw, schema) -> Any:
    def spec():
        c = draw(st.sampled_from([*schema.component_names, "nope"]))
        component = schema.component(c) if c != "nope" else schema.components[0]
        fields = {
            "component": c,
            "mode": draw(st.sampled_from([*component.modes, "nope"])),
            "onset": draw(st.one_of(st.none(), st.integers(-2, 3 * schema.episode_length), VALUES)),
            "duration": draw(st.one_of(st.none(), st.integers(-2, schema.episode_length), VALUES)),
            "magnitude": draw(st.one_of(st.none(), st.floats(-5, 5), VALUES)),
            "profile": draw(st.sampled_from(["abrupt", "incipient", "intermittent", "nope"])),
            "rise": draw(st.one_of(st.none(), st.integers(-2, 50))),
            "period": draw(st.one_of(st.none(), st.integers(-2, 50))),
            "duty": draw(st.floats(-0.5, 1.5)),
        }
        chosen = {k: v for k, v in fields.items() if k in ("component", "mode") or draw(st.booleans())}
        if draw(st.booleans()):
            try:
                return FaultSpec(**chosen)
            except (ValueError, TypeError):
                return chosen
        return chosen

    return draw(
        st.one_of(st.none(), st.just([]), st.builds(lambda n: [spec() for _ in range(n)], st.integers(1, 3)), VALUES)
    )


@st.composite
def options(draw, schema, intruder: bool) -> Any:
    out: dict[str, Any] = {}
    if draw(st.booleans()):
        out["faults"] = draw(faults(schema))
    if intruder:
        objects = st.sampled_from([None, "empty", "red square", "green circle", "blue triangle", ("red", "circle"), 5])
        for key in ("wall", "after"):
            if draw(st.booleans()):
                out[key] = draw(
                    st.one_of(
                        st.lists(objects, min_size=len(schema.components), max_size=len(schema.components)), VALUES
                    )
                )
        if draw(st.booleans()):
            out["light"] = draw(
                st.one_of(st.sampled_from(["normal", "dim", "bright", "artificial", "random", "sun"]), VALUES)
            )
    if draw(st.integers(0, 9)) == 0:
        out[draw(st.text(min_size=1, max_size=4))] = draw(VALUES)
    return draw(st.one_of(st.just(out), st.just(out), VALUES))


def actions(schema) -> st.SearchStrategy:
    C, top = len(schema.components), max(schema.n_labels)
    return st.one_of(
        st.lists(st.integers(0, top - 1), min_size=C, max_size=C).map(np.array),
        st.lists(st.integers(-2, top + 1), min_size=C, max_size=C).map(np.array),
        st.lists(st.integers(0, 2**64 - 1), min_size=C, max_size=C).map(lambda v: np.array(v, np.uint64)),
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=C, max_size=C).map(np.array),
        VALUES,
    )


def _play(env_id: str, data: st.DataObject) -> None:
    made = data.draw(kwargs(_defaults(env_id)), label="kwargs")
    try:
        env = gym.make(env_id, disable_env_checker=True, **made)
    except ValueError:
        return
    schema = env.unwrapped.schema
    opts = data.draw(options(schema, "Intruder" in env_id), label="options")
    try:
        obs, _ = env.reset(seed=data.draw(st.integers(0, 2**32), label="seed"), options=opts)
    except ValueError:
        obs, _ = env.reset(seed=0)  # a bad option leaves the env usable
    for _ in range(3):
        assert obs.shape == env.observation_space.shape and obs.dtype == env.observation_space.dtype
        assert np.isfinite(obs).all()
        try:
            obs, reward, terminated, truncated, _ = env.step(data.draw(actions(schema), label="action"))
        except ValueError:
            continue
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    env.close()


@pytest.mark.parametrize("env_id", fdd_envs.ENV_IDS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_fuzz_kwargs_options_and_actions(env_id, data):
    _play(env_id, data)
