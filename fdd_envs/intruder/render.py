"""The simulated camera of IntruderWall: walls of flat coloured shapes under light noise.

Pure functions over frozen parameter dataclasses, batched over games (``B``) and wall
positions (``P``), shared by the single and the vector env. Pixel values are in digital
numbers (DN, 0..255); reflectances and gains are fractions.

Image model, per pixel and colour channel::

    DN = clip(255 * gain * cast_c * light(x, y) * shade(x, y) * reflectance_c(x, y) + noise, 0, 255)

``light`` is a broad gradient across the wall (a lamp off to one side) times the flicker's
row banding, ``shade`` the soft drop shadow each object casts away from the lamp, and
``reflectance`` the wall's with the objects painted on (anti-aliased over one pixel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Reflectance (0..1) per colour channel of the object colours an env may use.
PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.12, 0.13),
    "green": (0.13, 0.60, 0.20),
    "blue": (0.12, 0.22, 0.75),
    "yellow": (0.85, 0.78, 0.12),
    "magenta": (0.75, 0.15, 0.65),
    "cyan": (0.12, 0.65, 0.70),
}
WALL = (0.80, 0.78, 0.74)  # off-white wall reflectance per channel
PATTERNS: tuple[str, ...] = ("square", "circle", "triangle")


@dataclass(frozen=True)
class LightParams:
    """One light condition; a game draws its values from these ranges."""

    gain: tuple[float, float]  # exposure: DN per unit reflectance / 255 [-]
    cast: tuple[float, float, float]  # colour of the light per channel (1, 1, 1 is white) [-]
    gradient: tuple[float, float]  # light fall-off across the wall, far side [fraction]
    shadow: tuple[float, float]  # darkening inside an object's drop shadow [fraction]
    shadow_offset: tuple[float, float]  # drop-shadow offset away from the lamp [px]
    noise: float  # sensor noise sigma [DN]
    flicker: float  # view-to-view gain change of a flickering lamp, +- [fraction]
    banding: float  # row banding amplitude of the flicker (rolling shutter) [fraction]


LIGHTS: dict[str, LightParams] = {
    "normal": LightParams((0.90, 1.10), (1.0, 1.0, 1.0), (0.0, 0.15), (0.15, 0.30), (1.0, 3.0), 3.0, 0.0, 0.0),
    "dim": LightParams((0.28, 0.40), (1.0, 1.0, 1.0), (0.1, 0.3), (0.25, 0.45), (2.0, 4.0), 4.0, 0.0, 0.0),
    "bright": LightParams((1.45, 1.85), (1.0, 1.0, 1.0), (0.0, 0.25), (0.15, 0.30), (1.0, 3.0), 3.0, 0.0, 0.0),
    "artificial": LightParams((0.75, 1.00), (1.10, 0.98, 0.60), (0.0, 0.25), (0.2, 0.4), (1.0, 3.0), 4.0, 0.25, 0.08),
}
CONDITIONS: tuple[str, ...] = tuple(LIGHTS)


@dataclass(frozen=True)
class Scene:
    """Batched wall contents, ``(B, P)`` arrays; a position with ``present`` False is empty."""

    present: np.ndarray  # bool
    colour: np.ndarray  # index into the env's colours
    pattern: np.ndarray  # index into PATTERNS
    x: np.ndarray  # centre, column [px]
    y: np.ndarray  # centre, row [px]
    size: np.ndarray  # circle radius / square half side / triangle circumradius [px]
    angle: np.ndarray  # rotation [rad]


@dataclass(frozen=True)
class View:
    """Batched light of one view, ``(B,)`` arrays unless noted."""

    gain: np.ndarray  # exposure, flicker included [-]
    cast: np.ndarray  # (B, 3) light colour [-]
    gradient: np.ndarray  # fall-off at the far side of the wall [fraction]
    lamp_left: np.ndarray  # bool: the lamp is left of the wall (shadows fall right)
    shadow: np.ndarray  # darkening in a drop shadow [fraction]
    offset: np.ndarray  # (B, 2) drop-shadow offset (dx, dy) [px]
    banding: np.ndarray  # row banding amplitude [fraction]
    phase: np.ndarray  # row banding phase [rad]
    noise: np.ndarray  # sensor noise sigma [DN]


REACH = 1.5  # farthest point of any shape from its centre, in sizes (square corner: sqrt 2)


def crops(
    scene: Scene,
    shape: tuple[int, int],
    dx: float | np.ndarray = 0.0,
    dy: float | np.ndarray = 0.0,
    soft: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each object's coverage of the pixels of a square crop around it.

    Returns ``alpha`` ``(B, P, S, S)`` in [0, 1] and the crops' top-left rows and columns
    ``(B, P)``. Each shape is a signed distance (positive inside, px) blurred linearly over
    ``soft`` px; ``dx, dy`` shift the shapes (scalars or ``(B, 1)``), for drop shadows. Only
    the crop is computed, not the whole image.
    """
    H, W = shape
    S = min(H, W, int(np.ceil(2 * (REACH * float(scene.size.max(initial=1.0)) + soft))) + 2)
    cx, cy = scene.x + dx, scene.y + dy
    x0 = np.clip(np.floor(cx - S / 2).astype(np.int64), 0, W - S)
    y0 = np.clip(np.floor(cy - S / 2).astype(np.int64), 0, H - S)
    local = np.arange(S, dtype=np.float32) + 0.5
    u = (x0[..., None] + local)[..., None, :] - cx[..., None, None]
    v = (y0[..., None] + local)[..., :, None] - cy[..., None, None]
    c, s = np.cos(scene.angle)[..., None, None], np.sin(scene.angle)[..., None, None]
    ru, rv = c * u + s * v, -s * u + c * v
    size = scene.size[..., None, None]
    square = size - np.maximum(np.abs(ru), np.abs(rv))
    circle = size - np.sqrt(ru * ru + rv * rv)
    # Equilateral triangle: inside the three edges, each at the apothem (half the size).
    edges = [np.cos(a) * ru + np.sin(a) * rv for a in (np.pi / 2, np.pi / 2 + 2 * np.pi / 3, np.pi / 2 + 4 * np.pi / 3)]
    triangle = size / 2 - np.maximum(np.maximum(edges[0], edges[1]), edges[2])
    pattern = scene.pattern[..., None, None]
    distance = np.where(pattern == 0, square, np.where(pattern == 1, circle, triangle))
    alpha = np.clip(distance / soft + 0.5, 0.0, 1.0) * scene.present[..., None, None]
    return alpha, y0, x0


def _index(y0: np.ndarray, x0: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fancy indices ``(B, S, S)`` of position ``p``'s crops, for ``y0, x0`` of shape ``(B,)``."""
    r = np.arange(S)
    b = np.arange(len(y0))[:, None, None]
    return b, (y0[:, None] + r)[:, :, None], (x0[:, None] + r)[:, None, :]


def coverage(scene: Scene, shape: tuple[int, int], soft: float = 1.0) -> np.ndarray:
    """Each object's coverage of every pixel, ``(B, P, H, W)`` (for analysis and tests)."""
    alpha, y0, x0 = crops(scene, shape, soft=soft)
    B, P, S, _ = alpha.shape
    full = np.zeros((B, P, *shape), np.float32)
    for p in range(P):
        b, yi, xi = _index(y0[:, p], x0[:, p], S)
        full[b, p, yi, xi] = alpha[:, p]
    return full


def _union(alpha: np.ndarray, y0: np.ndarray, x0: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The largest coverage of any object per pixel, ``(B, H, W)``."""
    B, P, S, _ = alpha.shape
    union = np.zeros((B, *shape), np.float32)
    for p in range(P):
        b, yi, xi = _index(y0[:, p], x0[:, p], S)
        union[b, yi, xi] = np.maximum(union[b, yi, xi], alpha[:, p])
    return union


def reflectance(scene: Scene, colours: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The wall's reflectance with the objects painted on ``(B, H, W, 3)`` and their union cover ``(B, H, W)``."""
    alpha, y0, x0 = crops(scene, shape)
    B, P, S, _ = alpha.shape
    refl = np.broadcast_to(np.asarray(WALL, np.float32), (B, *shape, 3)).copy()
    for p in range(P):  # objects never overlap (one per region); a crop may reach a neighbour's
        b, yi, xi = _index(y0[:, p], x0[:, p], S)
        a = alpha[:, p, :, :, None]
        refl[b, yi, xi] = refl[b, yi, xi] * (1 - a) + colours[scene.colour[:, p]][:, None, None, :] * a
    return refl, _union(alpha, y0, x0, shape)


def illumination(view: View, scene: Scene, cover: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Light reaching each pixel per channel, ``(B, H, W, 3)``, before the exposure gain."""
    H, W = shape
    ramp = (np.arange(W, dtype=np.float32) + 0.5) / W
    ramp = np.where(view.lamp_left[:, None], ramp[None, :], 1 - ramp[None, :])  # 0 near the lamp
    light = 1 - view.gradient[:, None] * ramp  # (B, W)
    rows = 1 + view.banding[:, None] * np.sin(2 * np.pi * np.arange(H)[None, :] / 12.0 + view.phase[:, None])
    dx = np.where(view.lamp_left, view.offset[:, 0], -view.offset[:, 0])[:, None]
    dy = view.offset[:, 1][:, None]
    cast_shadow = _union(*crops(scene, shape, dx, dy, soft=3.0), shape)  # (B, H, W)
    shade = 1 - view.shadow[:, None, None] * cast_shadow * (1 - cover)
    total = rows[:, :, None] * light[:, None, :] * shade
    return total[..., None] * view.cast[:, None, None, :]


def render(scene: Scene, view: View, colours: np.ndarray, shape: tuple[int, int], noise: np.ndarray) -> np.ndarray:
    """Camera images ``(B, H, W, 3)`` uint8; ``noise`` is standard normal ``(B, H, W, 3)``."""
    refl, cover = reflectance(scene, colours, shape)
    light = illumination(view, scene, cover, shape)
    dn = 255.0 * view.gain[:, None, None, None] * light * refl + view.noise[:, None, None, None] * noise
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def apparent_colour(scene: Scene, view: View, colours: np.ndarray) -> np.ndarray:
    """Each object's colour as a white-balanced camera sees it, ``(B, P, 3)``: its clipped
    response over the clipped response of the wall (so bright light washes colours out)."""
    response = view.gain[:, None, None] * view.cast[:, None, :]
    obj = np.clip(response * colours[scene.colour], 0, 1)
    wall = np.clip(response * np.asarray(WALL, np.float32), 0, 1)
    return obj / wall


def shape_measure(pattern: np.ndarray) -> np.ndarray:
    """Ideal area over the area of the circle through the farthest point (1, 2/pi, 0.41)."""
    table = np.array([2 / np.pi, 1.0, 3 * np.sqrt(3) / (4 * np.pi)])
    return table[pattern]


def area(scene: Scene) -> np.ndarray:
    """Ideal object areas ``(B, P)`` [px^2]."""
    s = scene.size
    table = np.stack([4 * s * s, np.pi * s * s, 3 * np.sqrt(3) / 4 * s * s])
    return np.take_along_axis(table, scene.pattern[None], 0)[0] * scene.present
