"""Mirror symmetry of one shape's samples, for Stage IV's within-shape links.

Man-made shapes are mostly symmetric about a plane (a chair's left and right legs, an
airplane's two wings). The Stage II distance D does not know it: a field that widens the
shape moves the two sides apart, so the two legs of a chair are far in D and the normalised
cut may part them before it isolates a small part. Linking each sample to its mirror image
tells Stage IV that both sides are one part. The planes are those of the collection (its
shapes are taken to be consistently oriented, as the common frame is): a shape whose
reconstruction is a little asymmetric is still linked across the collection's plane.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.aaap.neighbors import mean_spacing
from genanalysis.errors import ConfigError, InputError

_FLIP = np.array([[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0]])


def _mirror_queries(points: np.ndarray, axes: Sequence[int]) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    """The mean sample spacing (distance to the nearest other sample) and, per axis, the distance
    and index of the sample nearest each sample's mirror image across that axis's plane."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.all(np.isfinite(P)):
        raise InputError(f"points must be a finite (n, 3) array with n >= 2, got shape {P.shape}")
    tree = cKDTree(P)
    spacing = max(mean_spacing(tree), 1e-300)
    return spacing, [tree.query(P * _FLIP[axis]) for axis in axes]


def mirror_miss(points: np.ndarray) -> np.ndarray:
    """How far the samples are from mirror-symmetric about x = 0, y = 0 and z = 0.

    Parameters
    ----------
    points : (n, 3) float array, n >= 2, normalised frame (its origin is the bounding-box
        centre, which a mirror-symmetric shape's plane passes through).

    Returns
    -------
    (3,) float64: per plane, the mean distance from a mirrored sample to its nearest sample over
    the mean sample spacing (distance from a sample to its nearest other sample). Random samples
    of a symmetric surface give about 1 (the mirror image of a sample is another random point of
    the surface); the planes of no symmetry give 2 and more on the shapes measured.
    """
    spacing, mirrored = _mirror_queries(points, range(3))
    return np.array([np.mean(dist) / spacing for dist, _ in mirrored])


def symmetry_axes(shapes: Sequence[np.ndarray], tol: float = 1.5) -> list[int]:
    """The mirror planes of a consistently oriented collection: the axes (0, 1, 2 for x, y, z)
    whose ``mirror_miss``, the median over the shapes, is at most ``tol``."""
    if not tol > 0:
        raise ConfigError(f"tol = {tol} must be > 0")
    if not len(shapes):
        return []
    miss = np.median(np.stack([mirror_miss(p) for p in shapes]), axis=0)
    return [axis for axis in range(3) if miss[axis] <= tol]


def mirror_partners(points: np.ndarray, axes: Sequence[int], reach: float = 2.0) -> list[np.ndarray]:
    """Per axis of ``axes``, the (n,) int64 index of the sample nearest each sample's mirror image,
    or -1 where that image lies farther than ``reach`` times the mean sample spacing from every
    sample (the shape is not symmetric there: a vase's single handle, a chair's one arm)."""
    spacing, mirrored = _mirror_queries(points, axes)
    return [np.where(dist <= reach * spacing, index, -1).astype(np.int64) for dist, index in mirrored]


def mirror_block(partners: list[np.ndarray], segments: np.ndarray, num_segments: int) -> np.ndarray:
    """Links between the segments of one shape through mirror partners.

    B(s, s') = Σ_planes |{i ∈ s : partner(i) ∈ s'}| / max(|s|, |s'|), symmetrised, zero diagonal:
    the form of Stage IV's cross-shape blocks, with the mirror image as the other shape (samples
    without a partner, -1, add nothing).

    Parameters
    ----------
    partners : ``mirror_partners`` of the shape's samples; segments : (n,) int in [0, m);
    num_segments : m.

    Returns
    -------
    (m, m) float64.
    """
    seg = np.asarray(segments, np.int64)
    m = int(num_segments)
    count = np.zeros((m, m))
    for index in partners:
        index = np.asarray(index, np.int64)
        has = index >= 0
        np.add.at(count, (seg[has], seg[index[has]]), 1.0)
    count = 0.5 * (count + count.T)
    size = np.bincount(seg, minlength=m).astype(np.float64)
    block = count / np.maximum(np.maximum.outer(size, size), 1.0)
    np.fill_diagonal(block, 0.0)
    return block
