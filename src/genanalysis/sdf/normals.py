"""Normals of an unoriented point cloud: PCA on k nearest points, oriented by visibility.

Each normal is the least-variance direction of its ``k`` nearest points (Hoppe
et al. 1992). Its side is chosen by casting a ray each way along it: the outside
is the direction whose ray runs farther before passing within ``rho`` of another
point of the cloud (or leaves the unit ball without doing so). ``rho`` is the
median distance to the 5th nearest point, so a disc of that radius on the
surface holds about five points and rays do not slip through the sampling gaps.
This resolves thin parts (a plate's two sides face apart), where propagating the
orientation over a neighbour graph (Hoppe's minimum spanning tree) fails because
the neighbours of a point include points of the other side. Points whose two rays
tie (both leave the ball: open sheets) and isolated wrong decisions are then
settled by a vote of same-side neighbours (nearly parallel normals, offset mostly
along the surface), in which a point's own ray decision weighs ``own_weight``.

Parts thinner than about ``1.2 rho`` cannot be resolved; single sheets (a surface
sampled from one side only) have no inside and keep whatever the vote gives.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.errors import InputError


def pca_normals(points: np.ndarray, k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals (n, 3) float64 and the kNN indices (n, k) used (self included)."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise InputError(f"need an (n >= 4, 3) array of points to estimate normals, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("points have non-finite (NaN or inf) coordinates")
    k = min(max(int(k), 3), len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nbrs = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nbrs, nbrs))
    return vecs[:, :, 0], idx


def ray_first_hit(points: np.ndarray, directions: np.ndarray, tree: cKDTree, rho: float, start: float,
                  radius: float = 1.0, chunk: int = 400_000) -> np.ndarray:
    """Distance along ``p + t d`` (t >= start, steps of ``rho``) to the first sample within ``rho`` of a point.

    Parameters
    ----------
    points, directions : (n, 3) float64
        Ray origins and unit directions.
    tree : cKDTree
        Of the point cloud.
    rho : float
        Hit radius and step length.
    start : float
        First ``t`` (beyond the origin's own neighbourhood).
    radius : float
        Rays end where they leave the ball of this radius (+ rho) around the origin of coordinates.
    chunk : int
        Ray samples per KD-tree query.

    Returns
    -------
    (n,) float64
        ``inf`` where the ray leaves the ball without a hit.
    """
    t = np.arange(start, 2.0 * radius + rho, rho)
    out = np.full(len(points), np.inf)
    per = max(1, chunk // len(t))
    for a in range(0, len(points), per):
        q = points[a:a + per, None, :] + t[None, :, None] * directions[a:a + per, None, :]
        d, _ = tree.query(q.reshape(-1, 3), k=1, distance_upper_bound=rho)
        hit = np.isfinite(d.reshape(q.shape[:2])) & (np.linalg.norm(q, axis=2) <= radius + rho)
        out[a:a + per] = np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], np.inf)
    return out


def estimate_normals(points: np.ndarray, k: int = 10, own_weight: float = 4.0, iterations: int = 10,
                     max_points: int = 20_000, rng: np.random.Generator | None = None) -> np.ndarray:
    """Outward unit normals of an unoriented point cloud in the normalised frame.

    Parameters
    ----------
    points : (n, 3) float array, n >= 4
        Inside the unit ball (normalised frame).
    k : int
        Neighbours for the PCA and for the orientation vote.
    own_weight : float
        Weight of a point's own ray decision against its neighbours' votes.
    iterations : int
        Rounds of the neighbour vote.
    max_points : int
        Larger clouds are oriented on a random subset of this size (rays cost about
        ``n ** 1.5``); every other normal takes the side of its nearest subset point's.
    rng : numpy.random.Generator, optional
        For that subset (default: seeded with 0).

    Returns
    -------
    (n, 3) float64
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) > max_points:
        normals, _ = pca_normals(points, k)
        rng = np.random.default_rng(0) if rng is None else rng
        subset = rng.choice(len(points), size=max_points, replace=False)
        oriented = estimate_normals(points[subset], k, own_weight, iterations, max_points)
        _, nearest = cKDTree(points[subset]).query(points)
        flip = np.einsum("ij,ij->i", normals, oriented[nearest]) < 0
        normals[flip] = -normals[flip]
        normals[subset] = oriented
        return normals
    normals, _ = pca_normals(points, k)
    tree = cKDTree(points)
    kr = min(6, len(points))
    rho = float(np.median(tree.query(points, k=kr)[0][:, -1]))
    if not rho > 0:
        raise InputError("points coincide: cannot estimate normals")
    radius = max(1.0, float(np.linalg.norm(points, axis=1).max()))
    ahead = ray_first_hit(points, normals, tree, rho, 1.2 * rho, radius)
    behind = ray_first_hit(points, -normals, tree, rho, 1.2 * rho, radius)
    ray = np.where(ahead > behind, 1.0, np.where(behind > ahead, -1.0, 0.0))

    kv = min(int(k), len(points) - 1)
    _, nbrs = tree.query(points, k=kv + 1)
    nbrs = nbrs[:, 1:]
    cos = np.einsum("id,ijd->ij", normals, normals[nbrs])
    offset = points[nbrs] - points[:, None, :]
    across = np.abs(np.einsum("id,ijd->ij", normals, offset)) / np.maximum(np.linalg.norm(offset, axis=2), 1e-12)
    weight = np.where((np.abs(cos) > 0.7) & (across < 0.5), cos, 0.0)
    side = ray.copy()
    for _ in range(int(iterations)):
        vote = own_weight * ray + (weight * side[nbrs]).sum(axis=1)
        side = np.where(vote != 0, np.sign(vote), side)
    return normals * np.where(side == 0, 1.0, side)[:, None]
