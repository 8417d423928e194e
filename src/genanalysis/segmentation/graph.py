"""The adjacency of segments on a sample graph (the graph itself: ``genanalysis.aaap.neighbors.knn_graph``)."""

from __future__ import annotations

import numpy as np
import scipy.sparse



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
