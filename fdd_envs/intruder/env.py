"""The intruder game of the dissertation's chapter 6: learn a wall of coloured shapes, find what changed."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fdd_envs.core.config import check_int
from fdd_envs.core.env import SchemaProperties, check_labels
from fdd_envs.core.schema import PlantSchema
from fdd_envs.core.vector_env import copy_generators, per_copy_faults
from fdd_envs.intruder.game import MODES, Game, Games, check_config, check_options, make_schema, new_game, observe

#: Keys of ``gymnasium.utils.play``: a position's digit with a label's letter.
LABEL_KEYS: dict[str, int] = {"c": 1, "p": 2, "a": 3, "r": 4, "u": 5}


def _build(config: dict[str, Any]) -> tuple[dict[str, Any], PlantSchema]:
    cfg = check_config(config)
    schema = make_schema(cfg)
    if cfg["faults"] is not None:  # checked now rather than at the first reset
        new_game(np.random.default_rng(0), cfg, schema, {})
    return cfg, schema


def _spaces(cfg: dict[str, Any], schema: PlantSchema) -> tuple[spaces.Box, spaces.MultiDiscrete]:
    if cfg["obs_mode"] == "rgb":
        obs = spaces.Box(0, 255, (*cfg["image_shape"], 3), np.uint8)
    else:
        obs = spaces.Box(-np.inf, np.inf, (1, len(schema.signals)), np.float32)
    return obs, spaces.MultiDiscrete(schema.n_labels)


class IntruderWallEnv(SchemaProperties, gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The dissertation's intruder game (chapter 6) with a simulated camera. A wall has ``positions``
    regions side by side, each empty or holding one flat object of a colour (default red,
    green) and a pattern (default square, circle), of random size, place and rotation in its
    region. The agent sees the wall (the learn view); then the wall is changed or not (an object
    added, removed, recoloured, given another pattern, or two different objects swapped); then
    the agent sees it again (the detect view) and labels every position. Light noise follows
    the dissertation (section 6.3.2): ``normal``, ``dim`` (low exposure, so sensor noise counts more),
    ``bright`` (over-exposure clips the wall and washes colours out), ``artificial`` (a yellow
    cast, flicker: the exposure changes between the views and rows band); in all, a lamp off to
    one side gives a light gradient across the wall and each object a soft drop shadow.

    One component per position, ``pos1`` .. ``posN`` (left to right), with the modes:

    | index | mode | meaning (learn wall -> detect wall) |
    |-------|------|-------------------------------------|
    | 0 | healthy | no change (an unchanged object may still look different: light, noise) |
    | 1 | colour_mismatch | the object's colour changed (its pattern may have changed too) |
    | 2 | pattern_mismatch | same colour, another pattern |
    | 3 | object_added | an object where the wall was empty |
    | 4 | object_removed | the object is gone |

    A swap of two objects that differ in colour is a colour mismatch at both positions
    (the dissertation's game 4), of two objects of one colour a pattern mismatch at both.

    ## Action Space

    ``MultiDiscrete([6] * positions)``: one label per position, the mode index above or 5
    ``unknown``.

    ## Observation Space

    ``obs_mode="rgb"`` (default): ``Box(0, 255, (H, W, 3), uint8)``, the camera image (default
    96 x 128), signals ``red, green, blue`` (DN, full scale 255); each position is the image
    columns of its region (see each component's ``doc``). ``obs_mode="symbolic"``:
    ``Box(-inf, inf, (1, 8 * positions), float32)``, a noisy blob list per position:
    ``present`` (0/1), ``red, green, blue`` (white-balanced: 1 is as bright as the wall; noise
    sigma ``2 noise / (255 gain)``), ``area`` [px^2] (5% noise), ``roundness`` (area over
    the circle through the farthest point: circle 1, square 0.64, triangle 0.41; noise
    ``0.02 + 0.3/size``), ``x, y`` [px] (0.5 px noise); zeros where empty.

    ## Rewards

    As in every fdd env (``fdd_envs.core.reward``): the episode has two samples, the learn view
    (sample 0, the warm-up, never scored) and the detect view (sample 1). The label given after
    the learn view labels sample 0 and scores 0; the label given after the detect view is the
    diagnosis: per position 1 if it equals the true mode, minus ``reward.false_alarm`` /
    ``reward.missed`` penalties (0 by default); the step reward is the mean over positions.

    ## Starting State

    ``reset`` shows the learn view. Without options a game is drawn from ``np_random``: each
    position holds a random object with probability ``p_occupied``; no change with probability
    ``p_no_change``, else one feasible kind of ``changes``, uniformly. Child streams of the seed
    draw the game, the scene (sizes, places, light) and the sensor noise, so one seed has the same
    geometry, light and noise whatever change is asked for.

    ## Episode End

    Truncation at the second step (the one that labels the detect view); a step after that
    re-shows the detect view. The game never terminates.

    ## Info

    As the core: ``t`` (the view shown, 0 or 1), ``modes`` (``(1, positions)`` truth of that
    view: all 0 at the learn view), ``scenario`` (one ``FaultSpec(position, mode, onset=1)`` per
    changed position), ``active_faults``; after a step ``labelled`` and ``reward_components``.
    Also ``light``, ``change`` (add/remove/recolour/repattern/swap/none/scripted), ``wall`` and
    ``wall_after`` (the objects, e.g. ``("red square", "empty", "green circle")``).

    ## Arguments

    ```python
    gym.make("fdd_envs/IntruderWall-v0", positions=3, colours=("red", "green"),
             patterns=("square", "circle"), light="normal", obs_mode="rgb", image_shape=(96, 128),
             size=(6.0, 12.0), camera_shift=0.0, p_occupied=0.75, p_no_change=0.25,
             changes=("add", "remove", "recolour", "repattern", "swap"), faults=None,
             reward={"false_alarm": 0.0, "missed": 0.0}, render_mode=None)
    ```
    ``camera_shift`` [px, at most 2]: the camera moves between the views, each game by an offset
    uniform in +-camera_shift in x and in y, so an unchanged object is seen a little elsewhere.
    ``colours`` from red, green, blue, yellow, magenta, cyan; ``patterns`` from square, circle,
    triangle; ``light`` normal, dim, bright, artificial or random (one per game).
    ``reset(options=...)``: ``wall`` (the learn wall: one of None, ``"red square"`` or
    ``("red", "square")`` per position), ``after`` (the detect wall; needs ``wall``),
    ``faults`` (a list of ``FaultSpec("pos2", "pattern_mismatch")`` or dicts: the change per
    position, on the given or a drawn wall made to fit; ``[]`` is no change), ``light``.
    Unknown keys and values are errors. ``render_mode="rgb_array"`` renders the current view.

    Play it yourself (``pygame`` needed): hold a position's digit and a label's letter
    (``c`` colour, ``p`` pattern, ``a`` added, ``r`` removed, ``u`` unknown) while the detect
    view is shown; no key is "no change"::

        from gymnasium.utils.play import play
        env = gym.make("fdd_envs/IntruderWall-v0", render_mode="rgb_array")
        play(env, keys_to_action=env.unwrapped.get_keys_to_action(), noop=np.zeros(3, int), fps=0.5, zoom=4)

    ## Version History

    * v0: initial version (``camera_shift`` added since; 0 by default, as before).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(self, render_mode: str | None = None, **config: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config, self.schema = _build(config)
        self.observation_space, self.action_space = _spaces(self.config, self.schema)
        self._games = Games(self.config, self.schema, 1)
        self._running = False

    @property
    def scenario(self):
        return self._games.games[0].scenario

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs = self._games.start([0], [self.np_random], [check_options(options)])
        self._running = True
        return obs[0], self._games.info(0)

    def step(self, action: Any):
        if not self._running:
            raise RuntimeError("the episode is over (or never began): call reset() first")
        labels = check_labels(action, self.schema)
        obs, reward, labelled, truncated = self._games.step([0], labels[None])
        self._running = not truncated[0]
        info = self._games.info(0)
        info["labelled"], info["reward_components"] = labelled[0], reward[0]
        return obs[0], float(reward[0].mean()), False, bool(truncated[0]), info

    def render(self) -> np.ndarray | None:
        """The current view as an RGB image (rendered from the scene in symbolic mode)."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        game = self._games.games[0]
        if game is None:
            raise RuntimeError("call reset() before render()")
        if self.config["obs_mode"] == "rgb":
            return self._games.last[0]
        view = int(self._games.t[0]) - 1
        rng = np.random.default_rng(0)  # the picture of a symbolic game: its own fixed noise
        return _picture(game, view, self.config, rng)

    def get_keys_to_action(self) -> dict[tuple[str, ...], np.ndarray]:
        """``gymnasium.utils.play`` keys: (position digit, label letter) -> that label there."""
        mapping = {}
        C = len(self.schema.components)
        for p in range(C):
            for key, label in LABEL_KEYS.items():
                action = np.zeros(C, np.int64)
                action[p] = label
                mapping[tuple(sorted((str(p + 1), key)))] = action
        return mapping


def _picture(game: Game, view: int, cfg: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
    shown = type(game)(**{**vars(game), "noise": rng})
    return observe([shown], view, {**cfg, "obs_mode": "rgb"})[0]


class IntruderWallVectorEnv(SchemaProperties, VectorEnv):
    """``num_envs`` intruder games at once, their views rendered in one numpy batch.

    Copy ``i`` reset with seed ``s`` is the single env reset with seed ``s + i``, view for view;
    autoreset is Gymnasium's ``NEXT_STEP`` (the step after a copy's game ends starts a new one,
    ignores its action and returns reward 0). ``options`` as the single env's, for every copy;
    ``faults`` may also give one scenario per copy (``[scenario, None, ...]``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **config: Any):
        self.num_envs = check_int("num_envs", num_envs, 1)
        if render_mode is not None:
            raise ValueError(f"the vector env does not render; render_mode must be None, got {render_mode!r}")
        self.render_mode = None
        self.config, self.schema = _build(config)
        self.single_observation_space, self.single_action_space = _spaces(self.config, self.schema)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._games = Games(self.config, self.schema, self.num_envs)
        self._all = list(range(self.num_envs))
        self._rngs: list[np.random.Generator] = []
        self._done = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every copy; ``options`` are for this reset only (an autoreset draws, as a reset
        without options would, like the core's vector env)."""
        self._rngs = copy_generators(seed, self.num_envs)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        obs = self._games.start(self._all, self._rngs, self._per_copy(check_options(options)))
        self._done[:] = False
        return obs, self._infos()

    def _per_copy(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """``faults`` may hold one scenario per copy (as the core's vector env): a list of
        lists or ``None`` (that copy draws its own)."""
        if "faults" not in options:
            return [options] * self.num_envs
        return [{**options, "faults": f} for f in per_copy_faults(options["faults"], self.num_envs)]

    def step(self, actions: Any):
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        labels = check_labels(actions, self.schema, self.num_envs)
        B, C = self.num_envs, len(self.schema.components)
        reward = np.zeros((B, C))
        labelled = np.zeros((B, 2), np.int64)
        truncated = np.zeros(B, bool)
        restart = [i for i in self._all if self._done[i]]
        running = [i for i in self._all if not self._done[i]]
        if restart:
            self._games.start(restart, [self._rngs[i] for i in restart], [{}] * len(restart))
        if running:
            _, reward[running], labelled[running], truncated[running] = self._games.step(running, labels[running])
        self._done = truncated.copy()
        infos = self._infos()
        infos["labelled"], infos["reward_components"] = labelled, reward
        obs = np.stack([self._games.last[i] for i in self._all])
        return obs, reward.mean(axis=1), np.zeros(B, bool), truncated, infos

    def _infos(self) -> dict[str, Any]:
        per_copy = [self._games.info(i) for i in self._all]
        infos: dict[str, Any] = {
            "t": np.array([d["t"] for d in per_copy]),
            "modes": np.stack([d["modes"] for d in per_copy]),
        }
        for key in ("scenario", "active_faults", "light", "change", "wall", "wall_after"):
            column = np.empty(self.num_envs, dtype=object)
            for i, d in enumerate(per_copy):
                column[i] = d[key]
            infos[key] = column
        return infos


__all__ = ["MODES", "IntruderWallEnv", "IntruderWallVectorEnv"]
