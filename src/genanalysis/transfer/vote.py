"""Votes that carry labels from source points onto query points (transfer and its evaluation).

``softmax_knn``: the k nearest source points of each query, weighted by a softmax of their
distances (DESIGN §9.3); ``knn_vote_labels``: the label with the largest summed weight;
``index_vote_labels``: votes through given correspondences (Stage III matches) instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.checks import as_labels, as_points, as_weights
from genanalysis.errors import InputError


def softmax_knn(query_points: np.ndarray, source_points: np.ndarray, k: int = 10, tau: float = 3.0,
                source_weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest source points of each query point and their vote weights softmax(-tau d).

    Parameters
    ----------
    query_points : (n, 3) float
    source_points : (m, 3) float
    k : int
        Neighbours (at most m are used).
    tau : float
        Softmax temperature on Euclidean distances.
    source_weights : (m,) float, optional
        Multiplies each neighbour's softmax weight (the rows then need not sum to 1).

    Returns
    -------
    index : (n, k') int64
        Neighbour indices into ``source_points``, nearest first (k' = min(k, m)).
    weight : (n, k') float64
    """
    query = as_points(query_points, "query_points")
    src = as_points(source_points, "source_points")
    if len(src) == 0:
        raise InputError("source_points is empty: nothing to vote with")
    if int(k) < 1 or not tau >= 0:
        raise InputError(f"need k >= 1 and tau >= 0, got k={k}, tau={tau}")
    w_src = None if source_weights is None else as_weights(source_weights, len(src), "source_weights")
    k = min(int(k), len(src))
    dist, idx = cKDTree(src).query(query, k=k)
    dist, idx = dist.reshape(len(query), k), idx.reshape(len(query), k).astype(np.int64)
    # softmax(-tau d) over the k neighbours, shifted by the nearest distance for stability
    w = np.exp(-tau * (dist - dist[:, :1]))
    w /= w.sum(axis=1, keepdims=True)
    if w_src is not None:
        w = w * w_src[idx]
    return idx, w


def knn_vote_labels(query_points: np.ndarray, source_points: np.ndarray, source_labels: np.ndarray,
                    k: int = 10, tau: float = 3.0, source_weights: np.ndarray | None = None) -> np.ndarray:
    """Label each query point by a softmax(-tau d) vote of its k nearest source points (PDC).

    Parameters
    ----------
    query_points : (n, 3) float
        Target points in the common frame.
    source_points : (m, 3) float
        Pooled source points in the same frame.
    source_labels : (m,) int
        Label of each source point.
    k : int
        Neighbours voting (PDC: 10); at most m are used.
    tau : float
        Softmax temperature on distances (PDC: 3, distances in the frame's units).
    source_weights : (m,) float, optional
        Extra weight of each source point's vote (e.g. Stage III match weights).

    Returns
    -------
    (n,) int64
        The label of highest summed weight; ties go to the smaller label.
    """
    labels = as_labels(source_labels, "source_labels")
    n_src = len(as_points(source_points, "source_points"))
    if labels.size != n_src:
        raise InputError(f"source_labels has {labels.size} entries but source_points has {n_src}")
    idx, w = softmax_knn(query_points, source_points, k, tau, source_weights)
    classes, codes = np.unique(labels, return_inverse=True)
    n, k = idx.shape
    scores = np.zeros((n, len(classes)))
    np.add.at(scores, (np.repeat(np.arange(n), k), codes[idx].ravel()), w.ravel())
    return classes[np.argmax(scores, axis=1)]


def index_vote_labels(source_index: Sequence[np.ndarray], source_labels: Sequence[np.ndarray],
                      weights: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Label target points by a weighted vote of their corresponding points on each source.

    Parameters
    ----------
    source_index : list over sources of (n,) int
        For each target point, the index of its corresponding point on that source,
        or -1 where it has none.
    source_labels : list over sources of (m_s,) int
    weights : list over sources of (n,) float, optional
        Weight of each vote (default 1).

    Returns
    -------
    (n,) int64
        The label of highest summed weight (ties: the smaller label); -1 where no
        source gave a vote of positive weight.
    """
    if len(source_index) != len(source_labels) or len(source_index) == 0:
        raise InputError(f"source_index has {len(source_index)} sources but source_labels "
                         f"has {len(source_labels)}; need the same non-zero number")
    if weights is not None and len(weights) != len(source_index):
        raise InputError(f"weights has {len(weights)} sources but source_index has {len(source_index)}")
    labs = [as_labels(lab, f"source_labels[{s}]") for s, lab in enumerate(source_labels)]
    classes = np.unique(np.concatenate(labs))
    if classes.size == 0:
        raise InputError("source_labels are all empty: nothing to vote with")
    n = None
    scores = None
    for s, (ind, lab) in enumerate(zip(source_index, labs)):
        ind = as_labels(ind, f"source_index[{s}]")
        if n is None:
            n = ind.size
            scores = np.zeros((n, len(classes)))
        elif ind.size != n:
            raise InputError(f"source_index[{s}] has {ind.size} entries but source_index[0] has {n}")
        if np.any(ind >= lab.size) or np.any(ind < -1):
            raise InputError(f"source_index[{s}] has indices outside -1..{lab.size - 1}")
        w = np.ones(n) if weights is None else as_weights(weights[s], n, f"weights[{s}]")
        ok = ind >= 0
        codes = np.searchsorted(classes, lab[ind[ok]])
        np.add.at(scores, (np.flatnonzero(ok), codes), w[ok])
    out = classes[np.argmax(scores, axis=1)]
    out[scores.max(axis=1) <= 0] = -1
    return out
