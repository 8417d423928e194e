"""Algorithm 1: block affinity against its definition, choice of K (FPS, eigengap), co-segmentation of two-box shapes."""

import numpy as np
import pytest
import scipy.sparse

from genanalysis import testing
from genanalysis.analysis import affine_fit_distance
from genanalysis.aaap.neighbors import knn_graph
from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.spectral import (SoftClusters, eigengap_num_parts, kmeans_parts, merge_clusters,
                                              memberships, ward_parts,
                                              normalize_rows, typical_shape_num_parts)
from genanalysis.segmentation import (
    block_affinity,
    choose_num_parts,
    cosegment,
    farthest_point_centres,
    fps_radii,
    oversegment,
    segment_adjacency,
    soft_kmeans,
    spectral_embedding,
)


@pytest.fixture(scope="module")
def collection():
    """3 two-box shapes, Stage II distances from per-part affine fields, perfect correspondences."""
    rng = np.random.default_rng(0)
    n, l, m = 300, 5, 30
    shapes, Ds, segs = [], [], []
    for s in range(3):
        P, N, L, C = testing.two_box_shape(n, 0.6 + 0.1 * s, 1.0 + 0.3 * s, rng)
        U = testing.part_affine_fields(P, L, l, rng)
        D = affine_fit_distance(P, U, np.linspace(1, 3, l), testing.filtered_neighbours(P, N))
        shapes.append((P, L, C)); Ds.append(D); segs.append(oversegment(D, P, m))
    corr = testing.part_correspondences([L for _, L, _ in shapes], [C for _, _, C in shapes])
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


def test_ward_parts_finds_blobs_of_unequal_size():
    """A large blob and two small ones: each is one cluster, the same on every call (no seed)."""
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal([0.0, 0.0], 0.3, (200, 2)), rng.normal([3.0, 0.0], 0.1, (8, 2)),
                        rng.normal([0.0, 3.0], 0.1, (5, 2))])
    truth = np.repeat([0, 1, 2], [200, 8, 5])
    res = ward_parts(X, 3)
    assert len({(a, b) for a, b in zip(res.labels, truth)}) == 3  # a bijection with the blobs
    np.testing.assert_array_equal(ward_parts(X, 3).labels, res.labels)
    np.testing.assert_allclose(res.probabilities.sum(axis=1), 1.0)
    np.testing.assert_array_equal(res.probabilities.argmax(axis=1), res.labels)
    assert ward_parts(X, 1).probabilities.shape == (len(X), 1)
    with pytest.raises(ConfigError, match="must lie in"):
        ward_parts(X, len(X) + 1)


def test_memberships_are_the_mixture_responsibilities_by_hand():
    X = np.array([[0.0], [2.0], [10.0]])
    res = memberships(X, np.array([1, 1, 0]), 3)  # centres 1 (ids 1) and 10 (id 0), id 2 unused
    var = (1.0 + 1.0 + 0.0) / 3
    d2 = np.array([[100.0, 1.0], [64.0, 1.0], [0.0, 81.0]])  # to centres of ids 0, 1
    want = np.exp(-(d2 - d2.min(axis=1, keepdims=True)) / (2 * var))
    want /= want.sum(axis=1, keepdims=True)
    np.testing.assert_array_equal(res.labels, [1, 1, 0])
    np.testing.assert_allclose(res.probabilities[:, :2], want)
    np.testing.assert_allclose(res.probabilities[:, 2], 0.0)


def test_eigengap_picks_the_largest_jump():
    assert eigengap_num_parts([0.0, 0.01, 0.02, 0.5, 0.6], 10) == 3
    assert eigengap_num_parts([0.0, 0.4, 0.45, 0.5], 10) == 2
    assert eigengap_num_parts([0.0, 0.01, 0.02, 0.03, 0.9], 3) == 2  # K <= max_parts: the gap after 4 is not seen
    assert eigengap_num_parts([0.0, 0.3], 10) == 1


def test_min_parts_skips_the_gaps_below_it():
    lam = [0.0, 0.1, 0.5, 0.55, 0.7]  # gaps after K = 2, 3, 4: 0.4, 0.05, 0.15
    assert eigengap_num_parts(lam, 10) == 2
    assert eigengap_num_parts(lam, 10, min_parts=3) == 4
    assert eigengap_num_parts(lam, 10, min_parts=4) == 4
    assert eigengap_num_parts(lam, 3, min_parts=5) == 3  # max_parts wins
    radii = [1.0, 0.9, 0.3, 0.25]  # r_{K-1}/r_K for K = 2, 3, 4: 1.11, 3, 1.2
    assert choose_num_parts(radii) == 3
    assert choose_num_parts(radii, min_parts=4) == 4
    assert choose_num_parts(radii, min_parts=9) == 4  # clipped to the radii given


@pytest.mark.parametrize("count", [2, 3, 4, 5])
def test_eigengap_counts_weakly_linked_cliques(count):
    rng = np.random.default_rng(count)
    m = 10
    T = count * m
    W = 0.01 * rng.random((T, T))
    for c in range(count):
        W[c * m:(c + 1) * m, c * m:(c + 1) * m] = 1.0
    W = 0.5 * (W + W.T)
    np.fill_diagonal(W, 0.0)
    X, lam = spectral_embedding(W, 8, return_eigenvalues=True)
    assert lam.shape == (8,) and lam[0] == 0.0 and np.all(np.diff(lam) >= -1e-12)
    K = eigengap_num_parts(lam, 8)
    assert K == count
    labels = kmeans_parts(normalize_rows(X), K).labels
    assert len({(a, b) for a, b in zip(labels, np.repeat(np.arange(count), m))}) == count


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
    proj, lam = spectral_embedding(W, 4, groups=offsets, return_eigenvalues=True)
    assert proj.shape == (96, 3) and lam[0] == 0.0 and np.all(np.diff(lam) > 0)
    proj = proj[:, 0]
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


def test_njw_clusters_the_chosen_embedding_columns(collection):
    shapes, Ds, segs, corr = collection
    pts = [s[0] for s in shapes]
    res = cosegment(Ds, segs, pts, corr, num_parts=3, num_similar=2)
    # by definition: k-means (seed 0; or Ward) of the unit rows of all embedding columns (9), or of the first K = 3
    assert res.embedding.shape[1] == 9
    want = kmeans_parts(normalize_rows(res.embedding), 3, seed=0).labels
    np.testing.assert_array_equal(np.concatenate(res.segment_labels), want)
    ward = cosegment(Ds, segs, pts, corr, num_parts=3, num_similar=2, assignment="ward")
    np.testing.assert_array_equal(np.concatenate(ward.segment_labels),
                                  ward_parts(normalize_rows(ward.embedding), 3).labels)
    three = cosegment(Ds, segs, pts, corr, num_parts=3, num_similar=2, embedding_columns=3)
    want3 = kmeans_parts(normalize_rows(three.embedding[:, :3]), 3, seed=0).labels
    np.testing.assert_array_equal(np.concatenate(three.segment_labels), want3)
    with pytest.raises(ConfigError, match="embedding_columns"):
        cosegment(Ds, segs, pts, corr, num_parts=3, embedding_columns=0)
    with pytest.raises(ConfigError, match="assignment = 'spectral'"):
        cosegment(Ds, segs, pts, corr, num_parts=3, assignment="spectral")


def test_block_affinity_against_a_hand_computed_case():
    from genanalysis.segmentation.affinity import Correspondence

    # shape 0: samples 0,1 in segment 0 and 2,3 in segment 1; shape 1: one sample per segment
    D0 = np.array([[0, 1, 2, 4], [1, 0, 2, 2], [2, 2, 0, 1], [4, 2, 1, 0]], float)
    D1 = np.array([[0, 3], [3, 0]], float)
    seg0, seg1 = np.array([0, 0, 1, 1]), np.array([0, 1])
    chain = lambda n: scipy.sparse.csr_matrix(np.eye(n, k=1) + np.eye(n, k=-1))  # noqa: E731 - a path graph
    corr = {(0, 1): Correspondence(np.array([0, 0, 1, 0]), np.array([1.0, 0.5, 1.0, 0.0]))}
    block = block_affinity([D0, D1], [seg0, seg1], [chain(4), chain(2)], corr, num_similar=1, cross_weight=2.0)
    W = block.W.toarray()
    assert block.offsets.tolist() == [0, 2, 4]
    # within shape 0: D_O(0, 1) = mean of D over {0,1} x {2,3} = (2 + 4 + 2 + 2) / 4 = 2.5; the two
    # segments are adjacent, so sigma = 2.5 and W = exp(-1/2); shape 1: D_O = 3, sigma = 3
    assert W[0, 1] == pytest.approx(np.exp(-0.5)) and W[2, 3] == pytest.approx(np.exp(-0.5))
    # across: lambda * sum over the matched sample pairs o(s_a, s_b) of their weight (one direction
    # given, so w_j = w_i), over the larger segment size max(2, 1) = 2: samples 0, 1 land in segment 0
    # of shape 1 with weights 1 and 0.5, sample 2 in segment 1 with 1, sample 3 in segment 0 with 0
    expected = 2.0 * np.array([[1.0 + 0.5, 0.0], [0.0, 1.0]]) / 2
    np.testing.assert_allclose(W[:2, 2:], expected)
    np.testing.assert_allclose(W, W.T)
    assert np.all(np.diag(W) == 0)



@pytest.mark.parametrize("p", [1.0, 2.0])
def test_within_exponent_sharpens_the_kernel_by_hand(p):
    # one sample per segment on a path 0 - 1 - 2: the adjacent D_O are 1 and 2, so sigma = 1.5
    D = np.array([[0, 1, 3], [1, 0, 2], [3, 2, 0]], float)
    chain = scipy.sparse.csr_matrix(np.eye(3, k=1) + np.eye(3, k=-1))
    W = block_affinity([D], [np.arange(3)], [chain], {}, within_exponent=p).W.toarray()
    kernel = lambda d: np.exp(-((d / 1.5) ** (2 * p)) / 2)  # noqa: E731
    np.testing.assert_allclose(W, [[0, kernel(1), kernel(3)], [kernel(1), 0, kernel(2)],
                                   [kernel(3), kernel(2), 0]], rtol=1e-12)
    if p > 1:  # nearer than sigma: the affinity rises; farther: it falls; the contrast grows
        gauss = block_affinity([D], [np.arange(3)], [chain], {}).W.toarray()
        assert W[0, 1] > gauss[0, 1] and W[1, 2] < gauss[1, 2] and W[0, 2] < gauss[0, 2]
    with pytest.raises(ConfigError, match="within_exponent"):
        block_affinity([D], [np.arange(3)], [chain], {}, within_exponent=0.0)

def test_fps_radii_against_brute_force():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 4))
    centres, radii = fps_radii(X, 6)
    assert centres[0] == np.argmax(np.linalg.norm(X - X.mean(0), axis=1))
    for k in range(1, 6):
        # centre k is the row farthest from the first k centres, r_k that distance
        d = np.min(np.linalg.norm(X[:, None] - X[centres[:k]][None], axis=2), axis=1)
        assert centres[k] == np.argmax(d) and radii[k - 1] == pytest.approx(d.max())
    assert np.all(np.diff(radii) <= 1e-12)  # covering radii never grow


def _blocks(sizes, inside=1.0, across=0.01):
    """Dense affinity of blocks: ``inside`` within a block, ``across`` between blocks, no self-loops."""
    owner = np.repeat(np.arange(len(sizes)), sizes)
    W = np.where(owner[:, None] == owner[None], inside, across)
    np.fill_diagonal(W, 0.0)
    return W, owner


def test_merge_clusters_joins_the_pieces_of_a_cut_block():
    W, owner = _blocks([6, 3, 3])
    # a clustering that cut block 0 in two and kept blocks 1 and 2
    labels = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3])
    prob = np.eye(4)[labels] * 0.8 + 0.05
    merged = merge_clusters(W, SoftClusters(labels, prob), 3)
    np.testing.assert_array_equal(merged.labels, owner)
    np.testing.assert_allclose(merged.probabilities[:, 0], prob[:, 0] + prob[:, 1])
    np.testing.assert_allclose(merged.probabilities.sum(axis=1), 1.0)
    # by hand: association W(A, B) / sqrt(vol A vol B) of the two halves is 9 / sqrt(vol^2) with
    # vol = 3 * (2 + 3 + 6 * 0.01) for each half, against 0.09 / ... for any two blocks: they merge first
    vol_half = 3 * (2 + 3 + 6 * 0.01)
    assert 9 / vol_half > 0.09 / np.sqrt(vol_half * 3 * (2 + 9 * 0.01))
    # nothing to merge at the clustering's own count or above
    np.testing.assert_array_equal(merge_clusters(W, SoftClusters(labels, prob), 4).labels, labels)
    np.testing.assert_array_equal(merge_clusters(W, SoftClusters(labels, prob), 1).labels, np.zeros(12))


def test_over_clustering_gives_the_small_part_its_own_cluster():
    # one large block (the fuselage) of 30 rows in a chain, and a small block of 4 attached weakly
    n = 30
    W = np.zeros((n + 4, n + 4))
    for i in range(n - 1):
        W[i, i + 1] = W[i + 1, i] = 1.0
    W[n:, n:] = 1.0
    W[n - 1, n] = W[n, n - 1] = 0.05
    np.fill_diagonal(W, 0.0)
    from genanalysis.segmentation.spectral import spectral_embedding

    X = normalize_rows(spectral_embedding(W, 6))
    plain = kmeans_parts(X, 2, seed=0)
    assert len(np.unique(plain.labels[:n])) == 2  # k-means cuts the chain rather than isolating the block
    merged = merge_clusters(W, kmeans_parts(X, 4, seed=0), 2)
    assert len(np.unique(merged.labels[:n])) == 1 and len(np.unique(merged.labels[n:])) == 1
    assert merged.labels[0] != merged.labels[n]


def test_cosegment_over_clustering_is_k_means_then_merge(collection):
    shapes, Ds, segs, corr = collection
    pts = [s[0] for s in shapes]
    res = cosegment(Ds, segs, pts, corr, num_parts=2, num_similar=2, over_clustering=2.0)
    want = merge_clusters(res.affinity, kmeans_parts(normalize_rows(res.embedding), 4, seed=0), 2).labels
    np.testing.assert_array_equal(np.concatenate(res.segment_labels), want)


def test_typical_shape_rule_against_hand_counts():
    offsets = np.array([0, 4, 8, 12, 16])
    by_k = {  # labels of 4 shapes x 4 rows; distinct per shape: K=5: 4,4,3,3; K=4: 4,4,3,3; K=3: 3,3,3,2
        5: [0, 1, 2, 3, 0, 1, 2, 4, 0, 1, 2, 2, 0, 3, 4, 4],
        4: [0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 2, 0, 1, 3, 3],
        3: [0, 1, 2, 2, 0, 1, 2, 2, 0, 1, 2, 0, 0, 1, 1, 1],
        2: [0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 0, 0, 0],
    }
    asked = []

    def cluster(K):
        asked.append(K)
        return SoftClusters(np.asarray(by_k[K]), np.eye(K)[by_k[K]])

    K, result = typical_shape_num_parts(cluster, offsets, max_parts=5, min_parts=2)
    assert K == 3 and asked == [5, 4, 3]  # the median shape holds 3 clusters at K = 3, 3.5 at K = 4
    np.testing.assert_array_equal(result.labels, by_k[3])
    asked.clear()
    K, result = typical_shape_num_parts(cluster, offsets[[0, 4]], max_parts=5, min_parts=4)  # one shape of 16 rows
    assert K == 5 and asked == [5]
    asked.clear()
    K, _ = typical_shape_num_parts(cluster, np.array([0, 4, 8, 12, 16]), max_parts=2, min_parts=3)
    assert K == 2 and asked == [2]  # min_parts above max_parts: max_parts wins


def test_cosegment_typical_shape_rule_counts_the_two_boxes(collection):
    shapes, Ds, segs, corr = collection
    pts = [s[0] for s in shapes]
    res = cosegment(Ds, segs, pts, corr, num_similar=2, num_parts_rule="typical-shape")  # uncapped by the eigengap: 10 slices
    assert res.num_parts == 2
    with pytest.raises(ConfigError, match="num_parts_rule = 'gap'"):
        cosegment(Ds, segs, pts, corr, num_parts_rule="gap")
