"""Seeing the intruder wall: ambient-light segmentation, blobs, colour and shape features.

The dissertation's robot segmented fixed colour ranges and found that low, bright and artificial light
broke them; it proposed setting the ranges from the ambient light (section 6.3.2). Here the
wall, which fills most of the image, *is* the ambient-light probe:

1. the per-channel median of the image is the wall as lit now: dividing by it removes the
   exposure and the light's colour cast (von Kries white balance);
2. chromaticity (each channel over the sum) removes what is left of intensity: the light
   gradient, shadows, flicker banding;
3. a pixel is part of an object when its distance from the wall's chromaticity exceeds a
   threshold set from the wall's own chromatic spread (its noise, which grows as the light
   dims), never below ``floor``;
4. blobs are the 8-connected components (``scipy.ndimage.label``); per wall region the largest
   of at least ``min_area`` px is the region's object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi

BLOB_FEATURES = ("chroma_x", "chroma_y", "roundness", "spread")
_EIGHT = np.ones((3, 3), bool)


@dataclass(frozen=True)
class Blobs:
    """What one view shows per region: ``(P,)`` and ``(P, 4)`` arrays."""

    present: np.ndarray  # bool
    area: np.ndarray  # px (0 where empty)
    features: np.ndarray  # BLOB_FEATURES (0 where empty)
    threshold: float  # the segmentation threshold used (chromaticity units)


def chroma_xy(rgb: np.ndarray) -> np.ndarray:
    """White-balanced colour ``(..., 3)`` as 2-D chromaticity: the wall is (0, 0)."""
    total = np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)
    c = rgb / total - 1 / 3
    return np.stack([c[..., 0] - c[..., 1], (c[..., 0] + c[..., 1] - 2 * c[..., 2]) / np.sqrt(3)], axis=-1)


def shape_features(mask: np.ndarray) -> tuple[float, float]:
    """Rotation-invariant shape measures of a blob mask.

    ``roundness``: area over the area of the circle through the farthest pixel edge (circle 1,
    square 2/pi, triangle 0.41); ``spread``: area^2 over 2 pi times the polar moment (circle 1,
    square 0.95, triangle 0.83).
    """
    ys, xs = np.nonzero(mask)
    area = len(xs)
    dy, dx = ys - ys.mean(), xs - xs.mean()
    r2 = dx * dx + dy * dy
    r_max = np.sqrt(r2.max()) + 0.5  # to the pixel's outer edge
    moment = r2.sum() + area / 6.0  # each pixel's own moment about its centre
    return area / (np.pi * r_max**2), area * area / (2 * np.pi * moment)


def see(
    image: np.ndarray,
    positions: int,
    floor: float = 0.06,
    k: float = 8.0,
    min_area: int = 20,
    fixed_wall: np.ndarray | None = None,
) -> Blobs:
    """Find the object of each of ``positions`` equal-width regions of an RGB image.

    ``fixed_wall`` (DN per channel) replaces the ambient estimate with a fixed reference and
    the threshold with ``floor``: the dissertation's fixed colour ranges, for comparison.
    """
    img = image.astype(np.float32)
    wall = np.maximum(np.median(img.reshape(-1, 3), axis=0), 1.0) if fixed_wall is None else fixed_wall
    smooth = ndi.uniform_filter(img / wall, size=(3, 3, 1), mode="nearest")
    xy = chroma_xy(smooth)
    distance = np.sqrt((xy * xy).sum(axis=-1))
    if fixed_wall is None:
        spread = 1.4826 * np.median(np.abs(distance - np.median(distance)))
        threshold = max(floor, float(np.median(distance) + k * spread))
    else:
        threshold = floor
    labels, n = ndi.label(distance > threshold, structure=_EIGHT)
    present = np.zeros(positions, bool)
    area = np.zeros(positions)
    features = np.zeros((positions, len(BLOB_FEATURES)))
    if n:
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        width = image.shape[1] / positions
        for i, where in enumerate(ndi.find_objects(labels), start=1):
            if where is None or sizes[i] < min_area:
                continue
            mask = labels[where] == i
            cx = (np.nonzero(mask)[1].mean() + where[1].start + 0.5) / width
            p = min(int(cx), positions - 1)
            if sizes[i] <= area[p]:
                continue
            # Colour from the blob's interior (the edge mixes in the wall).
            core = ndi.binary_erosion(mask) if mask.sum() > 4 * min_area else mask
            colour = smooth[where][core].mean(axis=0)
            present[p], area[p] = True, sizes[i]
            features[p] = (*chroma_xy(colour), *shape_features(mask))
    return Blobs(present, area, features, threshold)


def read_symbolic(obs: np.ndarray, positions: int) -> Blobs:
    """The same per-region view from a symbolic observation (``FEATURES`` per position)."""
    f = np.asarray(obs, np.float64).reshape(positions, -1)
    present = f[:, 0] > 0.5
    features = np.zeros((positions, len(BLOB_FEATURES)))
    features[:, :2] = chroma_xy(np.maximum(f[:, 1:4], 0.0))
    features[:, 2] = f[:, 5]
    features[:, 3] = f[:, 5]  # no second shape measure in the blob list: roundness again
    features[~present] = 0.0
    return Blobs(present, np.where(present, f[:, 4], 0.0), features, 0.0)
