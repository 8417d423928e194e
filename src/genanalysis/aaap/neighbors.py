"""Neighbourhoods of surface samples (DESIGN §5.1), and the kNN graph of Stages II and IV.

N_i is sample i itself (slot 0) plus its k nearest samples; neighbours whose normal
disagrees with n_i by more than ``max_angle`` degrees are masked out, so that the two
sides of a thin plate are never neighbours.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree

from genanalysis.errors import ConfigError, InputError


class Neighborhoods(NamedTuple):
    """k-nearest neighbourhoods with a validity mask."""

    index: np.ndarray
    """(n, k+1) int64 sample indices; column 0 is the sample itself."""
    mask: np.ndarray
    """(n, k+1) bool; False for dropped neighbours (column 0 is always True)."""

    @property
    def k(self) -> int:
        return self.index.shape[1] - 1


def knn_neighborhoods(points: np.ndarray, normals: np.ndarray | None = None, k: int = 10,
                      max_angle: float = 60.0) -> Neighborhoods:
    """Self + k nearest samples, normal-filtered.

    Parameters
    ----------
    points : (n, 3) float array.
    normals : (n, 3) float array (need not be unit) or None (no filter).
    k : neighbours per sample (clipped to n - 1).
    max_angle : neighbours whose normal makes a larger angle (degrees) with n_i are dropped.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {points.shape}", "points")
    if not np.isfinite(points).all():
        raise InputError("points contain NaN or inf", "points")
    n = len(points)
    k = int(min(k, n - 1))
    if k < 1:
        raise InputError(f"need at least 2 points and k >= 1, got n={n}, k={k}", "points")
    _, idx = cKDTree(points).query(points, k=k + 1)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k + 1)
    own = np.arange(n)[:, None]
    is_self = idx == own
    has_self = is_self.any(1)
    # rows containing i: stable-sort i to the front; rows without i (duplicates): prepend i.
    order = np.argsort(~is_self, axis=1, kind="stable")
    front = np.take_along_axis(idx, order, axis=1)
    prepended = np.concatenate([own, idx[:, :k]], axis=1)
    index = np.where(has_self[:, None], front, prepended)
    mask = np.ones_like(index, dtype=bool)
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != points.shape:
            raise InputError(f"normals must have shape {points.shape}, got {normals.shape}", "normals")
        unit = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
        cos = np.einsum("ic,ijc->ij", unit, unit[index])
        mask = cos >= np.cos(np.deg2rad(max_angle))
        mask[:, 0] = True
    return Neighborhoods(index, mask)


def knn_graph(points: np.ndarray, k: int = 10) -> scipy.sparse.csr_matrix:
    """Symmetric k-nearest-neighbour graph (i ~ j when either is among the other's k nearest).

    Parameters
    ----------
    points : (n, 3) float array
    k : int >= 1 (clipped to n − 1)

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of bool, no self-loops.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise InputError(f"points must have shape (n, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError("points hold non-finite values")
    if int(k) < 1:
        raise ConfigError(f"k = {k} must be >= 1")
    n = P.shape[0]
    k = min(int(k), n - 1)
    if k == 0:
        return scipy.sparse.csr_matrix((n, n), dtype=bool)
    _, idx = cKDTree(P).query(P, k + 1)
    rows = np.repeat(np.arange(n), k + 1)
    cols = idx.ravel()
    keep = rows != cols
    G = scipy.sparse.coo_matrix((np.ones(keep.sum(), dtype=bool), (rows[keep], cols[keep])), shape=(n, n)).tocsr()
    return (G + G.T).astype(bool).tocsr()


def mean_spacing(tree: cKDTree) -> float:
    """Mean distance from each of the tree's points to its nearest other point (>= 2 points)."""
    return float(np.mean(tree.query(tree.data, 2)[0][:, 1]))
