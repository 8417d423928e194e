"""Algorithm 1: block affinity against its definition, choice of K (FPS, silhouette), co-segmentation of two-box shapes."""

import box_samples
import numpy as np
import pytest
import scipy.sparse
from scipy.spatial import cKDTree

from genanalysis.analysis import affine_fit_distance
from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.spectral import kmeans_parts, normalize_rows, silhouette_num_parts
from genanalysis.segmentation import (
    block_affinity,
    choose_num_parts,
    cosegment,
    farthest_point_centres,
    fps_radii,
    knn_graph,
    oversegment,
    segment_adjacency,
    soft_kmeans,
    spectral_embedding,
)


def two_box_shape(n, width, height, rng):
    """Slab + upright plate set into it: samples, normals, part label, part-local coordinates."""
    boxes = [([-width, -0.15, -0.5], [width, 0.15, 0.5]), ([-0.8 * width, 0.05, 0.1], [0.8 * width, height, 0.4])]
    pts, nor, lab, loc = [], [], [], []
    for k, (lo, hi) in enumerate(boxes):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        p, N = box_samples.box_surface(lo, hi, 2 * n, rng)
        olo, ohi = (np.asarray(b, float) for b in boxes[1 - k])
        keep = ~np.all((p > olo) & (p < ohi), axis=1)
        pts.append(p[keep]); nor.append(N[keep]); lab.append(np.full(keep.sum(), k))
        loc.append((p[keep] - lo) / (hi - lo))
    P, N, L, C = (np.concatenate(a) for a in (pts, nor, lab, loc))
    sel = rng.choice(len(P), n, replace=False)
    return P[sel], N[sel], L[sel], C[sel]


def skew(c):
    return np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])


@pytest.fixture(scope="module")
def collection():
    """3 two-box shapes, Stage II distances from per-part affine fields, perfect correspondences."""
    rng = np.random.default_rng(0)
    n, l, m = 300, 5, 30
    shapes, Ds, segs = [], [], []
    for s in range(3):
        P, N, L, C = two_box_shape(n, 0.6 + 0.1 * s, 1.0 + 0.3 * s, rng)
        U = np.zeros((l, n, 3))
        for li in range(l):
            for k in range(2):
                A = 0.3 * rng.normal() * np.eye(3) + skew(rng.normal(size=3)) + 0.1 * rng.normal(size=(3, 3))
                U[li, L == k] = P[L == k] @ A.T + rng.normal(size=3)
        nb = cKDTree(P).query(P, 11)[1][:, 1:]
        nb = np.where(np.einsum("nkc,nc->nk", N[nb], N) > 0.5, nb, -1)  # DESIGN §5.1 normal filter
        D = affine_fit_distance(P, U, np.linspace(1, 3, l), nb)
        shapes.append((P, L, C)); Ds.append(D); segs.append(oversegment(D, P, m))
    corr = {}
    for a in range(3):
        for b in range(3):
            if a != b:
                (_, La, Ca), (_, Lb, Cb) = shapes[a], shapes[b]
                idx = np.zeros(n, dtype=np.int64)
                for k in range(2):
                    tb = np.flatnonzero(Lb == k)
                    idx[La == k] = tb[cKDTree(Cb[tb]).query(Ca[La == k])[1]]
                corr[(a, b)] = (idx, np.ones(n))
    return shapes, Ds, segs, corr


@pytest.mark.parametrize("clustering", ["njw", "fps-gmm"])
def test_cosegmentation_recovers_two_consistent_parts(collection, clustering):
    shapes, Ds, segs, corr = collection
    res = cosegment(Ds, segs, [s[0] for s in shapes], corr, num_similar=2, clustering=clustering)
    assert res.num_parts == 2
    # one global mapping part -> box for every shape (consistency), accurate per sample
    part_of_box = [np.bincount(np.concatenate([sl[L == k] for sl, (_, L, _) in zip(res.sample_labels, shapes)])).argmax()
                   for k in range(2)]
    assert part_of_box[0] != part_of_box[1]
    for sl, (_, L, _) in zip(res.sample_labels, shapes):
        acc = np.mean(sl == np.asarray(part_of_box)[L])
        assert acc > 0.9, acc
    np.testing.assert_allclose(res.probabilities.sum(axis=1), 1.0)
    assert [len(x) for x in res.segment_labels] == [30, 30, 30]


def test_given_number_of_parts_and_too_many(collection):
    shapes, Ds, segs, corr = collection
    pts = [s[0] for s in shapes]
    res = cosegment(Ds, segs, pts, corr, num_parts=3, num_similar=2)
    assert res.num_parts <= 3 and res.probabilities.shape[1] == res.num_parts
    with pytest.raises(ConfigError, match="num_parts = 91 exceeds the 90 over-segments"):
        cosegment(Ds, segs, pts, corr, num_parts=91)
    with pytest.raises(ConfigError, match="num_parts"):
        cosegment(Ds, segs, pts, corr, num_parts=0)
    with pytest.raises(ConfigError, match="clustering = 'spectral'"):
        cosegment(Ds, segs, pts, corr, clustering="spectral")


def _blobs(centres, per=30, spread=0.05, seed=0):
    rng = np.random.default_rng(seed)
    C = np.asarray(centres, float)
    return np.repeat(C, per, axis=0) + spread * rng.standard_normal((len(C) * per, C.shape[1])), np.repeat(np.arange(len(C)), per)


def test_normalize_rows_gives_unit_rows_and_keeps_zero_rows():
    X = np.array([[3.0, 4.0], [0.0, 0.0], [-2.0, 0.0]])
    np.testing.assert_allclose(normalize_rows(X), [[0.6, 0.8], [0.0, 0.0], [-1.0, 0.0]])


def test_kmeans_parts_finds_separated_blobs_with_soft_memberships():
    X, truth = _blobs([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    res = kmeans_parts(X, 3)
    # a bijection between found and true clusters
    assert len({(a, b) for a, b in zip(res.labels, truth)}) == 3
    np.testing.assert_allclose(res.probabilities.sum(axis=1), 1.0)
    assert res.probabilities.max(axis=1).min() > 0.99  # well separated: memberships almost hard
    assert kmeans_parts(X, 1).probabilities.shape == (90, 1)
    with pytest.raises(ConfigError, match=r"num_parts = 91 must lie in \[1, 90\]"):
        kmeans_parts(X, 91)


@pytest.mark.parametrize("count", [2, 3, 4, 5])
def test_silhouette_chooses_the_number_of_blobs(count):
    centres = np.eye(5)[:count]
    X, _ = _blobs(centres, seed=count)
    K, scores = silhouette_num_parts(X, 8)
    assert K == count and scores.shape == (7,)
    assert silhouette_num_parts(X[:2], 8)[0] == 1  # too few rows to compare


def test_repeated_embedding_positions_limit_num_parts():
    X = np.repeat(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), 4, axis=0)  # 3 distinct rows
    centres, radii = farthest_point_centres(X, 3)
    assert len({tuple(X[c]) for c in centres}) == 3 and radii[-1] == 0
    with pytest.raises(ConfigError, match="only 3 distinct positions"):
        farthest_point_centres(X, 4)
    with pytest.raises(ConfigError, match="num_parts = 13"):
        farthest_point_centres(X, 13)


def naive_block_affinity(Ds, segs, graphs, corr, cross_weight):
    """Definitions of DESIGN §8.2 with loops (all pairs linked)."""
    sizes = [s.max() + 1 for s in segs]
    off = np.concatenate([[0], np.cumsum(sizes)])
    W = np.zeros((off[-1], off[-1]))
    for s, (D, seg) in enumerate(zip(Ds, segs)):
        m = sizes[s]
        DO = np.array([[D[np.ix_(seg == a, seg == b)].mean() for b in range(m)] for a in range(m)])
        adj = segment_adjacency(seg, graphs[s])
        sig = np.median([DO[a, b] for a in range(m) for b in range(m) if adj[a, b]])
        for a in range(m):
            for b in range(m):
                if a != b:
                    W[off[s] + a, off[s] + b] = np.exp(-DO[a, b] ** 2 / (2 * sig**2))
    for (a, b), (idx, w) in corr.items():
        back = corr.get((b, a))
        block = np.zeros((sizes[a], sizes[b]))
        for sa in range(sizes[a]):
            for sb in range(sizes[b]):
                o = [(i, idx[i]) for i in np.flatnonzero(segs[a] == sa) if segs[b][idx[i]] == sb]
                if o:
                    mean_w = np.mean([(w[i] + (back[1][j] if back else w[i])) / 2 for i, j in o])
                    block[sa, sb] = cross_weight * len(o) / max((segs[a] == sa).sum(), (segs[b] == sb).sum()) * mean_w
        W[off[a]:off[a + 1], off[b]:off[b + 1]] += block / 2
        W[off[b]:off[b + 1], off[a]:off[a + 1]] += block.T / 2
    return W


def test_block_affinity_matches_definition():
    rng = np.random.default_rng(5)
    Ds, segs, graphs = [], [], []
    for n in (20, 24):
        P = rng.random((n, 3))
        X = rng.random((n, 2))
        Ds.append(np.linalg.norm(X[:, None] - X[None], axis=-1))
        seg = np.arange(n) % 4
        segs.append(seg)
        graphs.append(knn_graph(P, 6))
    corr = {(0, 1): (rng.integers(0, 24, 20), rng.random(20)), (1, 0): (rng.integers(0, 20, 24), rng.random(24))}
    blk = block_affinity(Ds, segs, graphs, corr, num_similar=1, cross_weight=2.0)
    W = blk.W.toarray()
    np.testing.assert_allclose(W, W.T)
    np.testing.assert_allclose(W, naive_block_affinity(Ds, segs, graphs, corr, 2.0), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(blk.offsets, [0, 4, 8])
    assert blk.neighbours == [[1], [0]]


def test_block_affinity_one_direction_and_most_similar_selection():
    n = 6
    Ds = [np.ones((n, n)) - np.eye(n)] * 3
    segs = [np.array([0, 0, 0, 1, 1, 1])] * 3
    P = np.c_[np.arange(float(n)), np.zeros(n), np.zeros(n)]
    graphs = [knn_graph(P, 1)] * 3
    corr = {(0, 1): (np.arange(n), np.full(n, 0.9)), (0, 2): (np.arange(n), np.full(n, 0.2))}
    blk = block_affinity(Ds, segs, graphs, corr, num_similar=1, cross_weight=2.0)
    assert blk.neighbours == [[1], [0], [0]]
    W = blk.W.toarray()
    np.testing.assert_allclose(W[0:2, 2:4], 2.0 * 0.9 * np.eye(2))  # |o| = |s|, mean weight 0.9
    np.testing.assert_allclose(W[0:2, 4:6], 2.0 * 0.2 * np.eye(2))  # 2 picked 0 as its most similar
    assert np.all(W[2:4, 4:6] == 0)


def test_fps_radii_and_choice_of_k():
    rng = np.random.default_rng(6)
    centres = np.array([[0, 0], [10, 0], [0, 10.0]])
    X = np.vstack([c + 0.1 * rng.normal(size=(20, 2)) for c in centres])
    idx, r = fps_radii(X, 6)
    assert r.shape == (6,) and np.all(np.diff(r) <= 1e-12)
    assert len({tuple(np.round(X[i] / 10)) for i in idx[:3]}) == 3  # one centre per cluster
    assert choose_num_parts(r) == 3
    assert choose_num_parts(np.array([5.0, 1.0, 0.9])) == 2
    assert choose_num_parts(np.array([5.0, 4.0, 1.0])) == 3
    assert choose_num_parts(np.array([5.0, 1.0, 0.0])) == 3  # 3 centres cover exactly: ratio infinite
    assert choose_num_parts(np.array([1.0])) == 1


def test_soft_kmeans_and_embedding_separate_cliques():
    W = scipy.sparse.block_diag([np.ones((5, 5)) - np.eye(5), np.ones((4, 4)) - np.eye(4)]).tolil()
    W[0, 5] = W[5, 0] = 0.01
    X = spectral_embedding(W.tocsr(), num_eigenvectors=3)
    assert X.shape == (9, 2)
    cl = soft_kmeans(X, X[[0, 5]])
    assert len(set(cl.labels[:5])) == 1 and len(set(cl.labels[5:])) == 1 and cl.labels[0] != cl.labels[5]
    np.testing.assert_allclose(cl.probabilities.sum(axis=1), 1.0)


def test_bad_inputs(collection):
    shapes, Ds, segs, corr = collection
    pts = [s[0] for s in shapes]
    bad = dict(corr)
    bad[(0, 1)] = (corr[(0, 1)][0] + 1000, corr[(0, 1)][1])
    with pytest.raises(InputError, match=r"correspondence \(0, 1\): index out of range"):
        cosegment(Ds, segs, pts, bad)
    with pytest.raises(InputError, match="not a pair of distinct shapes"):
        cosegment(Ds, segs, pts, {(0, 0): corr[(0, 1)]})
    holes = [s.copy() for s in segs]
    holes[1][holes[1] == 3] = 4  # id 3 unused
    with pytest.raises(InputError, match="shape 1: segment ids"):
        cosegment(Ds, holes, pts, corr)
    with pytest.raises(InputError, match="shape 2"):
        cosegment(Ds, segs, [pts[0], pts[1], pts[2][:10]], corr)


def _two_part_chain(S=12, m=8, link=0.3, seed=0):
    """S shapes of m segments in 2 parts (strong intra-part, weak inter-part links), each linked
    part-to-part to the next shape only: a chain, whose slowest functions are per-shape constants."""
    rng = np.random.default_rng(seed)
    T = S * m
    W = np.zeros((T, T))
    part = np.tile(np.repeat([0, 1], m // 2), S)
    for s in range(S):
        o = s * m
        blk = np.where(part[o:o + m, None] == part[None, o:o + m], 1.0, 0.05) * rng.uniform(0.8, 1.2, (m, m))
        W[o:o + m, o:o + m] = 0.5 * (blk + blk.T)
        if s + 1 < S:
            chain = link * (part[o:o + m, None] == part[None, o + m:o + 2 * m])
            W[o:o + m, o + m:o + 2 * m] = chain
            W[o + m:o + 2 * m, o:o + m] = chain.T
    np.fill_diagonal(W, 0.0)
    return W, np.arange(0, T + 1, m), part


def test_embedding_orthogonal_to_shapes_separates_parts_not_shapes():
    W, offsets, part = _two_part_chain()
    plain = spectral_embedding(W, 2)[:, 0]
    proj = spectral_embedding(W, 2, groups=offsets)[:, 0]
    shape = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    # the plain u_2 varies along the chain of shapes; the projected one splits the two parts
    assert abs(np.corrcoef(plain, shape)[0, 1]) > 0.9
    assert abs(np.corrcoef(proj, part)[0, 1]) > 0.99
    # orthogonal to every per-shape constant in the D^{1/2} inner product
    d = W.sum(axis=1)
    for s in range(len(offsets) - 1):
        rows = slice(offsets[s], offsets[s + 1])
        assert abs(np.sum(np.sqrt(d[rows]) * proj[rows])) < 1e-8 * np.linalg.norm(proj)


def test_projected_embedding_lanczos_matches_dense():
    W, offsets, _ = _two_part_chain(S=30, m=8, seed=1)
    dense = spectral_embedding(W, 5, groups=offsets)
    lanczos = spectral_embedding(scipy.sparse.csr_matrix(W), 5, groups=offsets, dense_limit=10)
    assert dense.shape == lanczos.shape == (240, 4)
    # eigenvectors up to sign (distinct eigenvalues here)
    for j in range(4):
        c = abs(np.dot(dense[:, j], lanczos[:, j])) / (np.linalg.norm(dense[:, j]) * np.linalg.norm(lanczos[:, j]))
        assert c > 1 - 1e-6, (j, c)
    with pytest.raises(InputError, match="groups must be increasing offsets"):
        spectral_embedding(W, 5, groups=np.array([0, 5, 5, 240]))
