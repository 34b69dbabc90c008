"""The intruder game's rules: walls, changes, their truth, and a batch of games.

Shared by :class:`~fdd_envs.intruder.env.IntruderWallEnv` and its vector env. A game is a
learn wall, a change (or none) and the wall after it; the truth per position follows from
the two walls alone, so a swap, a scripted game and a random one are scored alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fdd_envs.core.config import check_choice, check_float, check_int, check_range, merge_config
from fdd_envs.core.env import check_reset_options
from fdd_envs.core.faults import FaultSpec
from fdd_envs.core.reward import label_reward
from fdd_envs.core.schema import Component, FaultMode, PlantSchema, Signal
from fdd_envs.intruder.render import (
    CONDITIONS,
    LIGHTS,
    PALETTE,
    PATTERNS,
    REACH,
    Scene,
    View,
    apparent_colour,
    area,
    render,
    shape_measure,
)

#: Per-position modes after "healthy" (no change). A recoloured object whose pattern changed
#: too is a colour mismatch (the dissertation's game 7: red square -> green circle).
MODES: tuple[str, ...] = ("colour_mismatch", "pattern_mismatch", "object_added", "object_removed")
CHANGES: tuple[str, ...] = ("add", "remove", "recolour", "repattern", "swap")
FEATURES: tuple[str, ...] = ("present", "red", "green", "blue", "area", "roundness", "x", "y")
OBS_MODES: tuple[str, ...] = ("rgb", "symbolic")
RESET_OPTIONS: tuple[str, ...] = ("faults", "wall", "after", "light")
CHUNK = 4  # games rendered per numpy batch

DEFAULT_CONFIG: dict[str, Any] = {
    "positions": 3,  # wall regions, left to right (components pos1..posN)
    "colours": ("red", "green"),  # object colours, from render.PALETTE
    "patterns": ("square", "circle"),  # object patterns, from render.PATTERNS
    "light": "normal",  # light condition of every game (render.LIGHTS) or "random"
    "obs_mode": "rgb",  # "rgb": camera image; "symbolic": noisy blob features per position
    "image_shape": (96, 128),  # camera image height, width [px]
    "size": (6.0, 12.0),  # object size range: circle radius / square half side / triangle circumradius [px]
    "camera_shift": 0.0,  # the camera moves by up to this much in x and in y between the views [px]
    "p_occupied": 0.75,  # chance that a position of a drawn wall holds an object
    "p_no_change": 0.25,  # chance that a drawn game changes nothing
    "changes": CHANGES,  # kinds of change a drawn game picks from
    "faults": None,  # fixed change of every game (list of FaultSpec or dicts); None = draw
    "reward": {"false_alarm": 0.0, "missed": 0.0},  # penalties per position, as in the core
}

Obj = tuple[int, int] | None  # (colour index, pattern index) or empty


def check_config(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``overrides`` into the defaults and check every value."""
    cfg = merge_config(DEFAULT_CONFIG, overrides, "IntruderWall")
    cfg["positions"] = check_int("positions", cfg["positions"], 1, 8)
    for key, allowed in (("colours", tuple(PALETTE)), ("patterns", PATTERNS), ("changes", CHANGES)):
        value = cfg[key]
        if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
            raise ValueError(f"{key} must be a non-empty list drawn from {', '.join(allowed)}; got {value!r}")
        value = [check_choice(key, v, allowed) for v in value]
        if len(set(value)) != len(value):
            raise ValueError(f"{key} must not repeat names, got {value!r}")
        cfg[key] = tuple(check_choice(key, v, allowed) for v in value)
    check_choice("light", cfg["light"], (*CONDITIONS, "random"))
    check_choice("obs_mode", cfg["obs_mode"], OBS_MODES)
    H, W = cfg["image_shape"] = check_range("image_shape", cfg["image_shape"], 16, 1024, integer=True)
    cfg["size"] = check_range("size", cfg["size"], 2.0)
    hi = cfg["size"][1]
    if 2 * REACH * hi + 4 > min(H, W / cfg["positions"]):
        raise ValueError(
            f"size {cfg['size']} does not fit {cfg['positions']} regions of a {H}x{W} image: "
            f"the largest object needs {2 * REACH:g}*{hi:g}+4 px <= min(height, width/positions)"
        )
    for key in ("p_occupied", "p_no_change"):
        cfg[key] = check_float(key, cfg[key], 0.0, 1.0)
    # Objects keep 2 px from their region's edges: a larger shift would move them into the next.
    cfg["camera_shift"] = check_float("camera_shift", cfg["camera_shift"], 0.0, 2.0)
    for key, value in cfg["reward"].items():
        cfg["reward"][key] = check_float(f"reward.{key}", value, 0.0)
    return cfg


def make_schema(cfg: Mapping[str, Any]) -> PlantSchema:
    """One component per position; signals: the image's colour channels, or the blob features."""
    P = cfg["positions"]
    faults = (
        FaultMode("colour_mismatch", 1.0, 0.0, 1.0, 0.0, "-", "the object at this position changed colour"),
        FaultMode("pattern_mismatch", 1.0, 0.0, 1.0, 0.0, "-", "same colour, another pattern"),
        FaultMode("object_added", 1.0, 0.0, 1.0, 0.0, "-", "an object where the wall was empty"),
        FaultMode("object_removed", 1.0, 0.0, 1.0, 0.0, "-", "the object is gone"),
    )
    if cfg["obs_mode"] == "rgb":
        signals = tuple(
            Signal(c, "DN", 255.0, "sensor", f"{name} channel of the camera")
            for c, name in (("R", "red"), ("G", "green"), ("B", "blue"))
        )
        outputs = [tuple(s.name for s in signals)] * P
    else:
        units = {"present": "-", "area": "px^2", "x": "px", "y": "px", "roundness": "-"}
        signals = tuple(
            Signal(f"pos{p + 1}_{f}", units.get(f, "-"), 1.0, "sensor", f"blob {f} at position {p + 1}")
            for p in range(P)
            for f in FEATURES
        )
        outputs = [tuple(f"pos{p + 1}_{f}" for f in FEATURES) for p in range(P)]
    W = cfg["image_shape"][1]
    components = tuple(
        Component(
            f"pos{p + 1}", faults, (), outputs[p], f"wall region {p + 1}: columns {p * W // P}..{(p + 1) * W // P - 1}"
        )
        for p in range(P)
    )
    # Sample 0 is the learn view, sample 1 the detect view; only the detect view's labels score.
    return PlantSchema("IntruderWall", components, signals, 1.0, 2, 1, 1, 1)


def parse_object(value: Any, cfg: Mapping[str, Any], where: str) -> Obj:
    """``None``/"empty", ``"red square"`` or ``("red", "square")`` as indices into the env's lists."""
    if value is None or value == "empty":
        return None
    parts = value.split() if isinstance(value, str) else value
    if not isinstance(parts, (list, tuple)) or len(parts) != 2:
        raise ValueError(f"{where} must be None, 'empty', 'colour pattern' or (colour, pattern); got {value!r}")
    colour = check_choice(f"{where} colour", parts[0], cfg["colours"])
    pattern = check_choice(f"{where} pattern", parts[1], cfg["patterns"])
    return cfg["colours"].index(colour), cfg["patterns"].index(pattern)


def parse_wall(value: Any, cfg: Mapping[str, Any], where: str) -> list[Obj]:
    P = cfg["positions"]
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or len(value) != P:
        raise ValueError(f"{where} must list {P} objects (one per position, None for empty), got {value!r}")
    return [parse_object(v, cfg, f"{where}[{p}]") for p, v in enumerate(value)]


def truth(before: Sequence[Obj], after: Sequence[Obj]) -> np.ndarray:
    """Mode index per position (0 healthy, then :data:`MODES` in order)."""
    modes = np.zeros(len(before), np.int64)
    for p, (a, b) in enumerate(zip(before, after, strict=True)):
        if a is None and b is not None:
            modes[p] = 3
        elif a is not None and b is None:
            modes[p] = 4
        elif a is not None and b is not None:
            modes[p] = 1 if a[0] != b[0] else (2 if a[1] != b[1] else 0)
    return modes


def check_fault(raw: Any, schema: PlantSchema) -> FaultSpec:
    """A change given as a FaultSpec (or dict): the position and the mode; no timing."""
    spec = FaultSpec.from_any(raw)
    schema.component(spec.component).fault(spec.mode)
    if spec.onset not in (None, 1) or spec.duration not in (None, 1) or spec.magnitude is not None:
        raise ValueError(
            f"fault {spec.component}.{spec.mode}: IntruderWall changes happen between the views; leave "
            f"onset/duration/magnitude unset (or onset=1, duration=1), got {spec}"
        )
    if spec.profile != "abrupt":
        raise ValueError(f"fault {spec.component}.{spec.mode}: only the 'abrupt' profile applies, got {spec.profile!r}")
    return spec


def _other(rng: np.random.Generator, n: int, current: int) -> int:
    return int((current + 1 + rng.integers(n - 1)) % n)


def _random_object(rng: np.random.Generator, cfg: Mapping[str, Any]) -> tuple[int, int]:
    return int(rng.integers(len(cfg["colours"]))), int(rng.integers(len(cfg["patterns"])))


def apply_faults(
    rng: np.random.Generator, cfg: Mapping[str, Any], schema: PlantSchema, faults: Sequence[Any], wall: list[Obj] | None
) -> tuple[list[Obj], list[Obj]]:
    """The learn wall and the wall after the given per-position changes."""
    specs = [check_fault(f, schema) for f in faults]
    positions = [schema.component_names.index(s.component) for s in specs]
    if len(set(positions)) != len(positions):
        raise ValueError(f"faults: at most one change per position, got {[s.component for s in specs]}")
    given = wall is not None
    before = (
        list(wall)
        if given
        else [_random_object(rng, cfg) if rng.random() < cfg["p_occupied"] else None for _ in range(cfg["positions"])]
    )
    after = list(before)
    nc, npat = len(cfg["colours"]), len(cfg["patterns"])
    for spec, p in zip(specs, positions, strict=True):
        want_empty = spec.mode == "object_added"
        if (before[p] is None) != want_empty:
            if given:
                state = "empty" if before[p] is None else "occupied"
                raise ValueError(f"fault {spec.component}.{spec.mode} does not fit the given wall: position is {state}")
            before[p] = None if want_empty else _random_object(rng, cfg)
        if spec.mode == "object_added":
            after[p] = _random_object(rng, cfg)
        elif spec.mode == "object_removed":
            after[p] = None
        elif spec.mode == "colour_mismatch":
            if nc < 2:
                raise ValueError("a colour_mismatch needs at least two colours")
            after[p] = (_other(rng, nc, before[p][0]), before[p][1])
        else:
            if npat < 2:
                raise ValueError("a pattern_mismatch needs at least two patterns")
            after[p] = (before[p][0], _other(rng, npat, before[p][1]))
    return before, after


def draw_game(
    rng: np.random.Generator, cfg: Mapping[str, Any], before: list[Obj] | None = None
) -> tuple[list[Obj], list[Obj], str]:
    """A random learn wall (unless given) and a random feasible change of one of
    ``cfg["changes"]``, or none with probability ``p_no_change``."""
    P = cfg["positions"]
    if before is None:
        before = [_random_object(rng, cfg) if rng.random() < cfg["p_occupied"] else None for _ in range(P)]
    after = list(before)
    if rng.random() < cfg["p_no_change"]:
        return before, after, "none"
    full = [p for p in range(P) if before[p] is not None]
    empty = [p for p in range(P) if before[p] is None]
    pairs = [(a, b) for a in full for b in full if a < b and before[a] != before[b]]
    feasible = {
        "add": bool(empty),
        "remove": bool(full),
        "recolour": bool(full) and len(cfg["colours"]) > 1,
        "repattern": bool(full) and len(cfg["patterns"]) > 1,
        "swap": bool(pairs),
    }
    kinds = [k for k in cfg["changes"] if feasible[k]]
    if not kinds:
        return before, after, "none"
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "swap":
        a, b = pairs[int(rng.integers(len(pairs)))]
        after[a], after[b] = before[b], before[a]
        return before, after, kind
    p = int(rng.choice(empty if kind == "add" else full))
    if kind == "add":
        after[p] = _random_object(rng, cfg)
    elif kind == "remove":
        after[p] = None
    elif kind == "recolour":
        after[p] = (_other(rng, len(cfg["colours"]), before[p][0]), before[p][1])
    else:
        after[p] = (before[p][0], _other(rng, len(cfg["patterns"]), before[p][1]))
    return before, after, kind


def describe(wall: Sequence[Obj], cfg: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple("empty" if o is None else f"{cfg['colours'][o[0]]} {cfg['patterns'][o[1]]}" for o in wall)


@dataclass
class Game:
    """One drawn or scripted game: walls, geometry, light and the sensor-noise stream."""

    before: list[Obj]
    after: list[Obj]
    kind: str
    light: str
    scenes: tuple[Scene, Scene]  # (1, P) arrays of the learn and the detect wall
    views: tuple[View, View]  # (1,) light of the learn and the detect view
    noise: np.random.Generator
    scenario: tuple[FaultSpec, ...]
    modes: np.ndarray  # (C,) truth of the detect view


def _geometry(rng: np.random.Generator, cfg: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Centre, size and angle for every position (2 sets: the learn wall, replacements)."""
    P, (H, W), (lo, hi) = cfg["positions"], cfg["image_shape"], cfg["size"]
    region = W / P
    size = rng.uniform(lo, hi, (2, P))
    margin = REACH * size + 2
    x = (np.arange(P) + 0.5) * region + rng.uniform(-1, 1, (2, P)) * np.maximum(region / 2 - margin, 0)
    y = H / 2 + rng.uniform(-1, 1, (2, P)) * np.maximum(H / 2 - margin - 0.1 * H, 0)
    return {"x": x, "y": y, "size": size, "angle": rng.uniform(0, 2 * np.pi, (2, P))}


def _scene(wall: Sequence[Obj], geometry: dict[str, np.ndarray], pick: np.ndarray) -> Scene:
    P = len(wall)
    cols = np.arange(P)
    return Scene(
        present=np.array([[o is not None for o in wall]]),
        colour=np.array([[0 if o is None else o[0] for o in wall]]),
        pattern=np.array([[0 if o is None else o[1] for o in wall]]),
        **{k: v[pick, cols][None].astype(np.float32) for k, v in geometry.items()},
    )


def _fit_regions(scene: Scene, cfg: Mapping[str, Any]) -> Scene:
    """Move objects (a swapped one keeps its size) back inside their regions."""
    P, (H, W) = cfg["positions"], cfg["image_shape"]
    region = W / P
    margin = REACH * scene.size + 2
    left = np.arange(P)[None] * region
    x = np.clip(scene.x, left + margin, left + region - margin)
    y = np.clip(scene.y, margin, H - margin)
    return Scene(**{**vars(scene), "x": x.astype(np.float32), "y": y.astype(np.float32)})


def _views(rng: np.random.Generator, light: str) -> tuple[View, View]:
    lp = LIGHTS[light]
    u = rng.uniform
    base, gradient, lamp_left = u(*lp.gain), u(*lp.gradient), bool(rng.random() < 0.5)
    shadow, offset = u(*lp.shadow), np.array([u(*lp.shadow_offset), u(0.3, 1.0) * lp.shadow_offset[1]])
    views = []
    for _ in range(2):
        gain = base * (1 + lp.flicker * u(-1, 1))
        views.append(
            View(
                gain=np.array([gain], np.float32),
                cast=np.array([lp.cast], np.float32),
                gradient=np.array([gradient], np.float32),
                lamp_left=np.array([lamp_left]),
                shadow=np.array([shadow], np.float32),
                offset=offset[None].astype(np.float32),
                banding=np.array([lp.banding * u(0.5, 1.0)], np.float32),
                phase=np.array([u(0, 2 * np.pi)], np.float32),
                noise=np.array([lp.noise], np.float32),
            )
        )
    return views[0], views[1]


def new_game(rng: np.random.Generator, cfg: Mapping[str, Any], schema: PlantSchema, options: Mapping[str, Any]) -> Game:
    """A game from an episode generator: child streams for the game, the scene and the noise,
    so the same seed gives the same geometry, light and noise whatever change is asked for."""
    seeds = rng.integers(0, 2**63, size=3)
    game_rng, scene_rng = np.random.default_rng(seeds[0]), np.random.default_rng(seeds[1])
    light = options.get("light") or cfg["light"]
    condition_draw = scene_rng.integers(len(CONDITIONS))
    light = (
        CONDITIONS[int(condition_draw)] if light == "random" else check_choice("light", light, (*CONDITIONS, "random"))
    )
    geometry = _geometry(scene_rng, cfg)
    views = _views(scene_rng, light)
    shift = scene_rng.uniform(-1.0, 1.0, 2) * cfg["camera_shift"] if cfg["camera_shift"] else None
    wall = None if options.get("wall") is None else parse_wall(options["wall"], cfg, "wall")
    faults = options.get("faults", cfg["faults"])
    if options.get("after") is not None:
        if options.get("faults") is not None or wall is None:
            raise ValueError("reset option 'after' needs 'wall' and excludes 'faults'")
        before, after, kind = wall, parse_wall(options["after"], cfg, "after"), "scripted"
    elif faults is not None:
        if isinstance(faults, (str, bytes, Mapping, FaultSpec)) or not isinstance(faults, Iterable):
            raise ValueError(f"faults must be a list of FaultSpecs or dicts, got {faults!r}")
        before, after = apply_faults(game_rng, cfg, schema, list(faults), wall)
        kind = "scripted"
    else:
        before, after, kind = draw_game(game_rng, cfg, wall)
    modes = truth(before, after)
    # A replaced or added object gets fresh geometry; a swapped one moves with its size.
    pick = np.array([int(m in (1, 2, 3)) for m in modes])
    learn = _scene(before, geometry, np.zeros_like(pick))
    detect = _scene(after, geometry, pick)
    if kind == "swap":
        moved = [p for p in range(len(before)) if before[p] != after[p]]
        size = detect.size.copy()
        size[0, moved] = learn.size[0, moved[::-1]]
        detect = Scene(**{**vars(detect), "size": size})
        detect = _fit_regions(detect, cfg)
    if shift is not None:  # the whole detect view moves with the camera
        detect = Scene(
            **{
                **vars(detect),
                "x": (detect.x + shift[0]).astype(np.float32),
                "y": (detect.y + shift[1]).astype(np.float32),
            }
        )
    scenario = tuple(
        FaultSpec(schema.components[p].name, schema.components[p].modes[m], onset=1, duration=1)
        for p, m in enumerate(modes)
        if m
    )
    return Game(before, after, kind, light, (learn, detect), views, np.random.default_rng(seeds[2]), scenario, modes)


def _stack(items: Sequence[Any]) -> Any:
    """Concatenate batched dataclasses (Scene or View) along the batch axis."""
    return type(items[0])(**{k: np.concatenate([vars(i)[k] for i in items]) for k in vars(items[0])})


def observe(games: Sequence[Game], view: int, cfg: Mapping[str, Any]) -> np.ndarray:
    """Observations of view ``view`` (0 learn, 1 detect) of several games, rendered in numpy
    batches of :data:`CHUNK` games.

    Each game draws its noise from its own stream, so a game's images do not depend on the
    batch it is rendered in. ``rgb``: ``(B, H, W, 3)`` uint8; ``symbolic``: ``(B, 1, P * 8)`` float32.
    """
    # The image arithmetic is per pixel and memory-bound: batches of 4 stay in cache, where one
    # batch of every game would not.
    return np.concatenate([_observe(games[i : i + CHUNK], view, cfg) for i in range(0, len(games), CHUNK)])


def _observe(games: Sequence[Game], view: int, cfg: Mapping[str, Any]) -> np.ndarray:
    scene = _stack([g.scenes[view] for g in games])
    light = _stack([g.views[view] for g in games])
    colours = np.array([PALETTE[c] for c in cfg["colours"]], np.float32)
    if cfg["obs_mode"] == "rgb":
        H, W = cfg["image_shape"]
        noise = np.stack([g.noise.standard_normal((H, W, 3), np.float32) for g in games])
        return render(scene, light, colours, (H, W), noise)
    return symbolic(scene, light, colours, np.stack([g.noise.standard_normal((len(g.before), 8)) for g in games]))


def symbolic(scene: Scene, view: View, colours: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """A noisy blob list ``(B, 1, P * 8)``: per position :data:`FEATURES`, zeros where empty.

    Colour is white-balanced (1 = as bright as the wall) with noise that grows as the light
    dims; roundness is area over the area of the circle through the farthest point
    (1 circle, 0.64 square, 0.41 triangle), its noise shrinking with the object's size.
    """
    B, P = scene.present.shape
    gain = view.gain[:, None, None]
    colour = apparent_colour(scene, view, colours) + noise[..., 1:4] * 2 * view.noise[:, None, None] / (255 * gain)
    size = scene.size
    features = np.stack(
        [
            scene.present.astype(np.float64),
            *np.moveaxis(colour, -1, 0),
            area(scene) * (1 + 0.05 * noise[..., 4]),
            shape_measure(scene.pattern) + (0.02 + 0.3 / size) * noise[..., 5],
            scene.x + 0.5 * noise[..., 6],
            scene.y + 0.5 * noise[..., 7],
        ],
        axis=-1,
    )
    features *= scene.present[..., None]
    return features.reshape(B, 1, P * len(FEATURES)).astype(np.float32)


class Games:
    """A batch of games: the state shared by the single env (one copy) and the vector env."""

    def __init__(self, cfg: dict[str, Any], schema: PlantSchema, batch: int):
        self.cfg, self.schema, self.batch = cfg, schema, batch
        self.games: list[Game | None] = [None] * batch
        self.t = np.zeros(batch, np.int64)  # views shown so far
        self.last: list[np.ndarray | None] = [None] * batch  # the view each copy shows now

    def start(self, idx: Sequence[int], rngs: Sequence[np.random.Generator], options: Sequence[Mapping]) -> np.ndarray:
        """New games in copies ``idx``; returns their learn views."""
        for i, rng, opts in zip(idx, rngs, options, strict=True):
            self.games[i] = new_game(rng, self.cfg, self.schema, opts)
        self.t[list(idx)] = 1
        return self._show(list(idx), 0)

    def _show(self, idx: list[int], view: int) -> np.ndarray:
        obs = observe([self.games[i] for i in idx], view, self.cfg)
        for i, o in zip(idx, obs, strict=True):
            self.last[i] = o
        return obs

    def step(self, idx: Sequence[int], labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Score ``labels`` ``(b, C)``; returns obs, reward components ``(b, C)``, labelled
        ``(b, 2)`` and truncated ``(b,)``. The step after the detect view re-shows it."""
        idx = np.asarray(idx)
        first = self.t[idx] - 1
        held = np.stack([self.modes_at(i, int(f)) for i, f in zip(idx, first, strict=True)])[:, None]
        scored = (first >= self.schema.warmup)[:, None]
        reward = label_reward(labels, held, scored, self.cfg["reward"], 1)
        truncated = self.t[idx] >= self.schema.episode_length
        self.t[idx] = np.minimum(self.t[idx] + 1, self.schema.episode_length)
        going = [int(i) for i, end in zip(idx, truncated, strict=True) if not end]
        if going:
            self._show(going, 1)
        obs = np.stack([self.last[i] for i in idx])
        return obs, reward, np.stack([first, first + 1], axis=1), truncated

    def modes_at(self, i: int, sample: int) -> np.ndarray:
        """Truth of copy ``i`` at view ``sample`` (all healthy at the learn view)."""
        game = self.games[i]
        return game.modes if sample >= 1 else np.zeros_like(game.modes)

    def info(self, i: int) -> dict[str, Any]:
        game = self.games[i]
        sample = int(self.t[i]) - 1
        return {
            "t": sample,
            "modes": self.modes_at(i, sample)[None].copy(),
            "scenario": game.scenario,
            "active_faults": game.scenario if sample >= 1 else (),
            "light": game.light,
            "change": game.kind,
            "wall": describe(game.before, self.cfg),
            "wall_after": describe(game.after, self.cfg),
        }


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    return check_reset_options(options, RESET_OPTIONS)
