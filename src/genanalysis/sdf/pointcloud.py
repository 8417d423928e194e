"""Signed distance to an oriented point cloud and its SDF samples (DESIGN §4.1).

Magnitude: distance to the nearest point. Sign: the vote of the ``k`` nearest
points, ``mean_j sign(n_j . (x - p_j))`` (ties go to the nearest point's side).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.config import DataConfig
from genanalysis.errors import InputError
from genanalysis.sdf.sampling import SdfSamples, near_surface_count, query_points


def check_oriented_points(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate an oriented point cloud; return float64 points and unit normals.

    Raises :class:`InputError` for mismatched shapes, non-finite values or zero normals.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise InputError(f"points must be a non-empty (n, 3) array, got shape {points.shape}")
    if normals.shape != points.shape:
        raise InputError(f"normals must have the shape of points {points.shape}, got {normals.shape}")
    if not (np.isfinite(points).all() and np.isfinite(normals).all()):
        raise InputError("points or normals have non-finite (NaN or inf) values")
    length = np.linalg.norm(normals, axis=1)
    if (length < 1e-8).any():
        raise InputError(f"{int((length < 1e-8).sum())} normals have zero length")
    return points, normals / length[:, None]


def pointcloud_signed_distance(query: np.ndarray, points: np.ndarray, normals: np.ndarray,
                               k: int = 8, tree: cKDTree | None = None) -> np.ndarray:
    """Signed distance to an oriented point cloud, negative inside.

    Parameters
    ----------
    query : (q, 3) float array
    points : (n, 3) float64
    normals : (n, 3) float64
        Unit outward normals.
    k : int
        Points that vote for the sign (``min(k, n)`` are used).
    tree : cKDTree, optional
        Of ``points``, when already built.

    Returns
    -------
    (q,) float64
    """
    if k < 1:
        raise InputError(f"k must be at least 1, got {k}")
    query = np.asarray(query, dtype=np.float64)
    tree = cKDTree(points) if tree is None else tree
    k = min(int(k), len(points))
    dist, idx = tree.query(query, k=k)
    dist, idx = dist.reshape(len(query), k), idx.reshape(len(query), k)
    side = np.sign(np.einsum("qkd,qkd->qk", normals[idx], query[:, None, :] - points[idx]))
    vote = side.mean(axis=1)
    sign = np.where(vote != 0, np.sign(vote), side[:, 0])
    sign = np.where(sign == 0, 1.0, sign)
    return sign * dist[:, 0]


def sample_sdf_pointcloud(points: np.ndarray, normals: np.ndarray, cfg: DataConfig,
                          rng: np.random.Generator) -> SdfSamples:
    """SDF samples of an oriented point cloud in the normalised frame (DESIGN §4.1).

    Parameters
    ----------
    points : (n, 3) float array
        Already normalised.
    normals : (n, 3) float array
        Outward normals (any positive length).
    cfg : DataConfig
        ``num_samples``, ``near_fraction``, ``noise_variances``, ``num_surface``,
        ``pointcloud_k``.
    rng : numpy.random.Generator

    Returns
    -------
    SdfSamples
        float32; the surface points are ``min(n, num_surface)`` of the input points
        (drawn without replacement) with their unit normals; near-surface samples are
        input points (drawn with replacement) plus Gaussian offsets.
    """
    points, normals = check_oriented_points(points, normals)
    if cfg.num_surface <= 0:
        raise InputError(f"num_surface must be positive, got {cfg.num_surface}")
    keep = rng.choice(len(points), size=min(len(points), cfg.num_surface), replace=False)
    anchors = points[rng.integers(0, len(points), near_surface_count(cfg.num_samples, cfg.near_fraction))]
    query = query_points(anchors, cfg.num_samples, cfg.near_fraction, cfg.noise_variances, rng)
    sdf = pointcloud_signed_distance(query, points, normals, cfg.pointcloud_k)
    return SdfSamples(query.astype(np.float32), sdf.astype(np.float32),
                      points[keep].astype(np.float32), normals[keep].astype(np.float32))
