"""Normalized-cut over-segmentation of one shape's samples (DESIGN §8.1).

Affinities exp(−D²/2σ²) on the kNN graph of the samples, σ = median of D (over the
graph's edges by default); Shi–Malik k-way normalized cut by spectral embedding and the Yu–Shi
discretisation (scikit-learn).  Segments are then made spatially connected on the
kNN graph (disconnected pieces become segments of their own, the smallest segments
merge into the neighbour they are most similar to, and when too few remain the
largest is bisected along its Fiedler vector) so exactly m non-empty segments come
out.
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
from sklearn.cluster import spectral_clustering

from genanalysis.errors import ConfigError, InputError
from genanalysis.aaap.neighbors import knn_graph


def _compact(labels: np.ndarray) -> np.ndarray:
    return np.unique(labels, return_inverse=True)[1].astype(np.int64)


def _split_disconnected(labels: np.ndarray, graph: scipy.sparse.coo_matrix) -> np.ndarray:
    same = labels[graph.row] == labels[graph.col]
    n = labels.shape[0]
    inner = scipy.sparse.coo_matrix((np.ones(same.sum()), (graph.row[same], graph.col[same])), shape=(n, n))
    _, comp = scipy.sparse.csgraph.connected_components(inner, directed=False)
    return _compact(comp)


def _merge_smallest(labels: np.ndarray, affinity: scipy.sparse.coo_matrix, D: np.ndarray) -> np.ndarray:
    sizes = np.bincount(labels)
    small = int(np.argmin(sizes))
    members = labels == small
    border = members[affinity.row] & ~members[affinity.col]
    if border.any():
        target_lab = labels[affinity.col[border]]
        score = np.bincount(target_lab, weights=affinity.data[border], minlength=sizes.size)
        score[small] = -np.inf
        target = int(np.argmax(score))
    else:  # an isolated graph component: merge by the mean distance instead
        mean_d = np.array([D[np.ix_(members, labels == s)].mean() if s != small else np.inf for s in range(sizes.size)])
        target = int(np.argmin(mean_d))
    labels = labels.copy()
    labels[members] = target
    return _compact(labels)


def _bisect_largest(labels: np.ndarray, affinity: scipy.sparse.csr_matrix, points: np.ndarray) -> np.ndarray:
    big = int(np.argmax(np.bincount(labels)))
    idx = np.flatnonzero(labels == big)
    sub = affinity[idx][:, idx].toarray()
    if sub.sum() > 0 and idx.size > 2:
        lap = scipy.sparse.csgraph.laplacian(sub + 1e-12, normed=True)
        _, vec = scipy.linalg.eigh(lap, subset_by_index=(1, 1))
        key = vec[:, 0]
    else:  # no affinity to follow: split along the longest spatial axis
        X = points[idx] - points[idx].mean(axis=0)
        key = X @ np.linalg.svd(X, full_matrices=False)[2][0]
    order = np.argsort(key, kind="stable")
    labels = labels.copy()
    labels[idx[order[: idx.size // 2]]] = labels.max() + 1
    return _compact(labels)


def oversegment(
    D: np.ndarray,
    points: np.ndarray,
    num_segments: int,
    k: int = 10,
    sigma: float | str | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Split the samples of one shape into m spatially connected segments.

    Parameters
    ----------
    D : (n, n) float array
        Symmetric distance between samples (``affine_fit_distance`` or the
        No-TanAnal ``normal_angle_distance``).
    points : (n, 3) float array
        The samples, for the kNN graph.
    num_segments : int
        m, 1 <= m <= n.
    k : int
        Neighbours of the kNN graph on which affinities live.
    sigma : float, None or "all"
        Affinity bandwidth.  None (default): the median of D over the kNN-graph
        edges, the pairs the affinity is evaluated on; "all": the median over all
        pairs i != j (DESIGN §8.1 read literally; much weaker contrast across parts
        when parts are large).
    seed : int
        Seed of the discretisation's random rotation.

    Returns
    -------
    (n,) int64 segment id per sample in [0, m); every id is used; segments are
    connected on the kNN graph whenever the graph's components allow it.
    """
    D = np.asarray(D)
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise InputError(f"points must have shape (n, 3), got {P.shape}")
    n = P.shape[0]
    if D.shape != (n, n):
        raise InputError(f"D must have shape ({n}, {n}) for {n} samples, got {D.shape}")
    if not np.all(np.isfinite(D)) or np.any(D < 0):
        raise InputError("D must be finite and non-negative")
    m = int(num_segments)
    if m < 1 or m > n:
        raise ConfigError(f"num_segments = {num_segments} must lie in [1, n = {n} samples]")
    if m == 1:
        return np.zeros(n, dtype=np.int64)
    if m == n:
        return np.arange(n, dtype=np.int64)
    graph = knn_graph(P, k).tocoo()
    d = D[graph.row, graph.col].astype(np.float64)
    if sigma == "all":
        sigma = float(np.median(D[~np.eye(n, dtype=bool)]))
    elif sigma is None:
        sigma = float(np.median(d)) if d.size else 1.0
    elif isinstance(sigma, bool) or not isinstance(sigma, numbers.Real):
        raise ConfigError(f"sigma must be a number, None or 'all', got {sigma!r}")
    sigma = float(sigma)
    if not sigma > 0:
        sigma = float(d.max()) if d.size and d.max() > 0 else 1.0  # (nearly) all zero: contrast the rest
    aff = np.exp(-(d**2) / (2.0 * sigma**2)) + 1e-12
    affinity = scipy.sparse.coo_matrix((aff, (graph.row, graph.col)), shape=(n, n)).tocsr()
    with warnings.catch_warnings():
        # several graph components are fine: their indicators enter the embedding
        warnings.filterwarnings("ignore", message="Graph is not fully connected")
        labels = spectral_clustering(
            affinity, n_clusters=m, n_components=min(m, n - 1), assign_labels="discretize", random_state=seed
        )
    labels = _compact(np.asarray(labels))
    aff_coo = affinity.tocoo()
    for _ in range(10 * m + 10):
        labels = _split_disconnected(labels, graph)
        count = int(labels.max()) + 1
        if count > m:
            labels = _merge_smallest(labels, aff_coo, D)
        elif count < m:
            labels = _bisect_largest(labels, affinity, P)
        else:
            return labels
    while int(labels.max()) + 1 > m:  # could not keep every segment connected
        labels = _merge_smallest(labels, aff_coo, D)
    while int(labels.max()) + 1 < m:
        labels = _bisect_largest(labels, affinity, P)
    return labels
