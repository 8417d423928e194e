"""Normalized-cut over-segmentation: counts, connectivity, purity, errors."""

from genanalysis import testing
import numpy as np
import pytest
import scipy.sparse.csgraph
from scipy.spatial import cKDTree

from genanalysis.analysis import affine_fit_distance
from genanalysis.errors import ConfigError, InputError
from genanalysis.aaap.neighbors import knn_graph
from genanalysis.segmentation import oversegment, segment_adjacency


def two_box_shape(n, rng):
    P, L = testing.slab_and_plate(n, rng)
    nb = cKDTree(P).query(P, 11)[1][:, 1:]
    U = np.zeros((4, n, 3))
    for li in range(4):
        for k in range(2):
            A = rng.normal(size=(3, 3))
            U[li, L == k] = P[L == k] @ A.T + rng.normal(size=3)
    D = affine_fit_distance(P, U, np.linspace(1, 2, 4), nb)
    mixed = np.array([len(set(L[r])) > 1 for r in nb])
    return P, L, D, mixed


def components_per_segment(labels, graph):
    out = []
    for s in range(labels.max() + 1):
        idx = np.flatnonzero(labels == s)
        out.append(scipy.sparse.csgraph.connected_components(graph[idx][:, idx], directed=False)[0])
    return np.array(out)


def test_segments_are_non_empty_connected_and_respect_parts():
    rng = np.random.default_rng(0)
    P, L, D, mixed = two_box_shape(400, rng)
    seg = oversegment(D, P, 10)
    assert seg.dtype == np.int64 and seg.shape == (400,)
    assert set(np.unique(seg)) == set(range(10))
    assert np.all(components_per_segment(seg, knn_graph(P, 10)) == 1)
    # away from the junction (neighbourhoods on one part) a segment is one part
    clean = ~mixed
    purity = sum(np.bincount(L[clean & (seg == s)], minlength=2).max() for s in range(10)) / clean.sum()
    assert purity > 0.97, purity


def test_disconnected_clusters_and_forced_counts():
    rng = np.random.default_rng(1)
    P = np.vstack([rng.normal(size=(30, 3)) * 0.1, rng.normal(size=(30, 3)) * 0.1 + 5.0])
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    seg = oversegment(D, P, 2, k=5)
    assert len(set(seg[:30])) == 1 and len(set(seg[30:])) == 1 and seg[0] != seg[30]
    # more segments than the spectral step finds: still exactly m, all used
    for m in (1, 7, 60):
        seg = oversegment(D, P, m, k=5)
        assert set(np.unique(seg)) == set(range(m))


def test_constant_distance_still_gives_m_segments():
    rng = np.random.default_rng(2)
    P = rng.random((50, 3))
    seg = oversegment(np.zeros((50, 50)), P, 5, k=6)
    assert set(np.unique(seg)) == set(range(5))


def test_segment_adjacency():
    P = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)]
    adj = segment_adjacency(np.array([0, 0, 1, 1, 2, 2]), knn_graph(P, 1))
    np.testing.assert_array_equal(adj, [[0, 1, 0], [1, 0, 1], [0, 1, 0]])


def test_bad_inputs():
    P = np.random.default_rng(3).random((10, 3))
    D = np.zeros((10, 10))
    with pytest.raises(ConfigError, match="num_segments = 11"):
        oversegment(D, P, 11)
    with pytest.raises(ConfigError, match="num_segments"):
        oversegment(D, P, 0)
    with pytest.raises(InputError, match="D must have shape"):
        oversegment(np.zeros((9, 9)), P, 3)
    with pytest.raises(InputError, match="finite"):
        oversegment(np.full((10, 10), np.nan), P, 3)
    with pytest.raises(ConfigError, match="sigma"):
        oversegment(D, P, 3, sigma="edges")


def test_sigma_choices_agree_on_a_clear_case():
    rng = np.random.default_rng(4)
    P = np.vstack([rng.random((40, 3)), rng.random((40, 3)) + [1.05, 0, 0]])  # two touching blocks
    X = np.r_[np.zeros(40), np.ones(40)]
    D = np.abs(X[:, None] - X[None, :]) + 0.01 * np.linalg.norm(P[:, None] - P[None], axis=-1)
    for sigma in (None, "all", np.float32(0.3)):
        seg = oversegment(D, P, 2, k=8, sigma=sigma)
        assert len(set(seg[:40])) == 1 and len(set(seg[40:])) == 1 and seg[0] != seg[40]
