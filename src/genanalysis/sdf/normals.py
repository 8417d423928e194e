"""Normals of an unoriented point cloud: PCA on k nearest points, oriented by propagation.

Hoppe et al. 1992: each normal is the least-variance direction of its ``k``
nearest points; orientation is propagated over the minimum spanning tree of the
kNN graph weighted by ``1 - |n_i . n_j|`` and, per connected component, made
outward with the divergence theorem (``sum_i n_i . (p_i - c) > 0`` for a closed,
evenly sampled surface). Thin parts whose two sides are closer than the sampling
spacing can come out inconsistently oriented; there is no check for that.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from genanalysis.errors import InputError


def pca_normals(points: np.ndarray, k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals (n, 3) float64 and the kNN indices (n, k) used."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise InputError(f"need an (n >= 4, 3) array of points to estimate normals, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("points have non-finite (NaN or inf) coordinates")
    k = min(max(int(k), 3), len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nbrs = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbrs, nbrs)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0], idx


def estimate_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """Consistently oriented outward unit normals of a point cloud.

    Parameters
    ----------
    points : (n, 3) float array, n >= 4
    k : int
        Neighbours for the PCA and the propagation graph.

    Returns
    -------
    (n, 3) float64
    """
    normals, idx = pca_normals(points, k)
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    rows = np.repeat(np.arange(n), idx.shape[1])
    cols = idx.reshape(-1)
    off = rows != cols
    rows, cols = rows[off], cols[off]
    weight = 1.0 - np.abs(np.einsum("ij,ij->i", normals[rows], normals[cols])) + 1e-6
    graph = coo_matrix((weight, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph)
    tree = tree + tree.T
    n_comp, comp = connected_components(tree, directed=False)
    for c in range(n_comp):
        members = np.flatnonzero(comp == c)
        order, parent = breadth_first_order(tree, members[0], directed=False)
        for node in order[1:]:
            if normals[node] @ normals[parent[node]] < 0:
                normals[node] = -normals[node]
        flux = np.einsum("ij,ij->", normals[members], points[members] - points[members].mean(axis=0))
        if flux < 0:
            normals[members] = -normals[members]
    return normals
