"""Mirror partners and mirror links (segmentation/symmetry.py) on point sets whose symmetry is known."""

import numpy as np
import pytest

from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.affinity import block_affinity
from genanalysis.segmentation.symmetry import mirror_block, mirror_miss, mirror_partners, symmetry_axes
from genanalysis.aaap.neighbors import knn_graph


def _half_and_mirror(seed=0, n=100):
    """2n points symmetric about x = 0 only: random points with x > 0 and their mirror images."""
    rng = np.random.default_rng(seed)
    half = rng.uniform([0.05, -0.3, -0.5], [0.5, 0.6, 0.2], size=(n, 3))
    return np.concatenate([half, half * [-1.0, 1.0, 1.0]])


def test_the_plane_of_a_mirror_symmetric_set_is_found_with_exact_partners():
    P = _half_and_mirror()
    miss = mirror_miss(P)
    assert miss[0] == 0 and miss[1] > 1.5 and miss[2] > 1.5   # x = 0 only: y and z are not symmetric here
    assert symmetry_axes([P, _half_and_mirror(seed=3)]) == [0]
    partners = mirror_partners(P, [0])
    n = len(P) // 2
    np.testing.assert_array_equal(partners[0], np.concatenate([np.arange(n, 2 * n), np.arange(n)]))


def test_a_box_grid_has_three_planes_and_an_asymmetric_set_none():
    u = np.linspace(-1.0, 1.0, 5)
    box = np.stack(np.meshgrid(u, 0.5 * u, 0.2 * u, indexing="ij"), axis=-1).reshape(-1, 3)
    assert symmetry_axes([box]) == [0, 1, 2]
    planes = mirror_partners(box, [0, 1, 2])
    for axis, index in enumerate(planes):
        mirrored = box.copy()
        mirrored[:, axis] *= -1
        np.testing.assert_allclose(box[index], mirrored)
    rng = np.random.default_rng(1)
    lopsided = rng.uniform([0.1, 0.1, 0.1], [1.0, 1.0, 1.0], size=(200, 3))
    assert symmetry_axes([lopsided]) == [] and symmetry_axes([]) == []
    # the collection decides: one asymmetric shape among symmetric ones keeps the plane
    assert symmetry_axes([_half_and_mirror(seed=s) for s in range(3)] + [lopsided]) == [0]


def test_the_mirror_block_counts_partner_pairs_by_hand():
    # segments {0, 1}, {2, 3}, {4}; partners swap the first two segments, sample 4 is its own image
    seg = np.array([0, 0, 1, 1, 2])
    partners = [np.array([2, 3, 0, 1, 4])]
    B = mirror_block(partners, seg, 3)
    expected = np.zeros((3, 3))
    expected[0, 1] = expected[1, 0] = 2 / 2            # two partner pairs, both segments of size 2
    np.testing.assert_allclose(B, expected)
    # partners 0->2, 1->4, 2->0, 3->1, 4->1: pairs (0,1) once and (1,0) twice, (0,2) and (2,0) once
    B = mirror_block([np.array([2, 4, 0, 1, 1])], seg, 3)
    assert B[0, 1] == pytest.approx(0.5 * (1 + 2) / 2) and B[0, 2] == pytest.approx(0.5 * (1 + 1) / 2)
    assert B[1, 2] == 0
    assert np.allclose(B, B.T) and np.all(np.diag(B) == 0)


def test_mirror_links_add_to_the_diagonal_block_only_with_a_weight():
    P = _half_and_mirror()
    mirrors = mirror_partners(P, symmetry_axes([P]))
    assert len(mirrors) == 1
    seg = (P[:, 0] > 0).astype(np.int64) + 2 * (P[:, 1] > 0.15)   # 4 segments: side x band
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    graph = knn_graph(P, 8)
    paper = block_affinity([D], [seg], [graph], {})
    same = block_affinity([D], [seg], [graph], {}, mirrors=[mirrors], mirror_weight=0.0)
    linked = block_affinity([D], [seg], [graph], {}, mirrors=[mirrors], mirror_weight=0.7)
    np.testing.assert_allclose(same.W.toarray(), paper.W.toarray())
    added = linked.W.toarray() - paper.W.toarray()
    np.testing.assert_allclose(added, 0.7 * mirror_block(mirrors, seg, 4))
    assert added[0, 1] > 0 and added[2, 3] > 0 and added[0, 2] == 0   # a side's image is the other side


def test_bad_inputs_are_refused():
    with pytest.raises(InputError, match="points"):
        mirror_miss(np.zeros((5, 2)))
    with pytest.raises(InputError, match="points"):
        mirror_miss(np.array([[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]]))
    with pytest.raises(ConfigError, match="tol"):
        symmetry_axes([_half_and_mirror()], tol=0.0)
    P = _half_and_mirror(n=10)
    D = np.zeros((20, 20))
    seg = np.zeros(20, np.int64)
    seg[10:] = 1
    with pytest.raises(ConfigError, match="mirror_weight"):
        block_affinity([D], [seg], [knn_graph(P, 4)], {}, mirrors=[[]], mirror_weight=-1.0)
    with pytest.raises(InputError, match="mirrors"):
        block_affinity([D], [seg], [knn_graph(P, 4)], {}, mirrors=[], mirror_weight=1.0)


def test_a_one_sided_part_gets_no_partner_and_no_link():
    P = _half_and_mirror()
    rng = np.random.default_rng(5)
    handle = rng.uniform([0.8, 0.0, 0.0], [1.0, 0.2, 0.2], size=(20, 3))   # on the +x side only
    Q = np.concatenate([P, handle])
    assert symmetry_axes([Q, P]) == [0]
    (partners,) = mirror_partners(Q, [0])
    n = len(P) // 2
    np.testing.assert_array_equal(partners[:len(P)], np.concatenate([np.arange(n, 2 * n), np.arange(n)]))
    assert np.all(partners[len(P):] == -1)
    seg = np.concatenate([(P[:, 0] > 0).astype(np.int64), np.full(20, 2)])
    B = mirror_block([partners], seg, 3)
    assert B[0, 1] == pytest.approx(1.0) and B[0, 2] == 0 and B[1, 2] == 0


def test_cosegment_adds_the_collections_mirror_links():
    from genanalysis.segmentation.cosegment import cosegment
    P = _half_and_mirror()
    seg = (P[:, 0] > 0).astype(np.int64) + 2 * (P[:, 1] > 0.15)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    ident = (np.arange(len(P)), np.ones(len(P)))
    args = ([D, D], [seg, seg], [P, P], {(0, 1): ident, (1, 0): ident})
    plain = cosegment(*args, num_parts=2, k=8)
    linked = cosegment(*args, num_parts=2, k=8, mirror_weight=0.5)
    block = 0.5 * mirror_block(mirror_partners(P, [0]), seg, 4)
    added = (linked.affinity - plain.affinity).toarray()
    np.testing.assert_allclose(added[:4, :4], block)
    np.testing.assert_allclose(added[4:, 4:], block)
    np.testing.assert_allclose(added[:4, 4:], 0)
