"""kNN graph of surface samples and the adjacency of segments on it."""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree

from genanalysis.errors import ConfigError, InputError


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


def segment_adjacency(labels: np.ndarray, graph: scipy.sparse.spmatrix, num_segments: int | None = None) -> np.ndarray:
    """Which segments touch on the sample graph.

    Parameters
    ----------
    labels : (n,) int array, segment id per sample in [0, m).
    graph : (n, n) sparse adjacency (e.g. ``knn_graph``).
    num_segments : m (default: labels.max() + 1).

    Returns
    -------
    (m, m) bool array, symmetric, False on the diagonal.
    """
    labels = np.asarray(labels)
    m = int(labels.max()) + 1 if num_segments is None else int(num_segments)
    G = graph.tocoo()
    a, b = labels[G.row], labels[G.col]
    adj = np.zeros((m, m), dtype=bool)
    adj[a, b] = True
    adj |= adj.T
    np.fill_diagonal(adj, False)
    return adj
