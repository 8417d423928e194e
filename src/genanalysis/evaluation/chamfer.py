"""Chamfer distance, protocol ``chamfer-l2`` (DESIGN §9).

Variant: N = 10,000 points sampled area-weighted on each surface in the normalised
frame of §4.1 (bounding sphere radius 1/1.03), distances squared, both directions
averaged and summed: ``CD = mean_a min_b |a-b|^2 + mean_b min_a |a-b|^2``. (DeepSDF
uses 30k points; DIF-Net 10k points with shapes scaled to diameter 1, which gives
values (1.03/2)^2 ~ 0.265 times ours for the same shapes.)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.errors import InputError

NUM_POINTS = 10_000


def _points(values: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise InputError(f"{name} must be a non-empty (n, 3) array of points, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} holds NaN or infinite coordinates")
    return arr


def chamfer_l2(points_a: np.ndarray, points_b: np.ndarray) -> float:
    """Symmetric squared Chamfer distance of two point sets.

    Parameters
    ----------
    points_a : (n, 3) float array
    points_b : (m, 3) float array

    Returns
    -------
    float: ``mean_a min_b |a - b|^2 + mean_b min_a |a - b|^2`` (units of the points, squared).
    """
    a = _points(points_a, "points_a")
    b = _points(points_b, "points_b")
    d_ab, _ = cKDTree(b).query(a, k=1)
    d_ba, _ = cKDTree(a).query(b, k=1)
    return float(np.mean(d_ab ** 2) + np.mean(d_ba ** 2))


def sample_mesh_points(vertices: np.ndarray, faces: np.ndarray, count: int = NUM_POINTS,
                       seed: int = 0) -> np.ndarray:
    """``count`` points sampled uniformly by area on a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float array; faces : (F, 3) int array.
    count : number of points. seed : RNG seed.

    Returns
    -------
    (count, 3) float64 array.
    """
    import trimesh

    v = _points(vertices, "vertices")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"faces must be a non-empty (F, 3) array, got shape {f.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError("faces index vertices that do not exist")
    mesh = trimesh.Trimesh(v, f.astype(np.int64), process=False)
    if not mesh.area > 0:
        raise InputError("mesh has zero surface area")
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points, dtype=np.float64)


def subsample_points(points: np.ndarray, count: int = NUM_POINTS, seed: int = 0) -> np.ndarray:
    """At most ``count`` of ``points`` (a random subset without replacement), as float64."""
    pts = _points(points, "points")
    if len(pts) <= count:
        return pts
    idx = np.random.default_rng(seed).choice(len(pts), count, replace=False)
    return pts[idx]


#: A reconstruction whose Chamfer distance exceeds this many times the collection's median has
#: lost surface its input has (a COSEG vase whose body vanished measured 190 times the median).
FAR_FACTOR = 10.0


def far_from_input(per_shape: dict[str, float], factor: float = FAR_FACTOR, min_shapes: int = 3) -> dict[str, float]:
    """The shapes whose Chamfer distance exceeds ``factor`` times the median of the collection.

    Parameters
    ----------
    per_shape : shape id -> Chamfer distance (normalised frame);  factor : > 1;
    min_shapes : below this many shapes the median says nothing and nothing is flagged.

    Returns
    -------
    {id: distance} of the flagged shapes, farthest first.
    """
    if not factor > 1:
        raise InputError(f"factor = {factor} must be > 1")
    if len(per_shape) < max(int(min_shapes), 1):
        return {}
    limit = factor * float(np.median(list(per_shape.values())))
    far = {i: float(d) for i, d in per_shape.items() if d > limit}
    return dict(sorted(far.items(), key=lambda kv: -kv[1]))
