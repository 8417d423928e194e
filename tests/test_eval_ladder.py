"""The co-segmentation ladder: each rung on tiny cases whose answer is known by hand."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse

from genanalysis.errors import InputError
from genanalysis.evaluation.coseg import coseg_vote
from genanalysis.evaluation.ladder import (
    RUNGS,
    affinity_contrast,
    edge_contrast,
    frame_nn_correspondence,
    ideal_within,
    kmeans_baseline,
    ladder,
    ladder_cues,
    normalized_cut,
    oracle_correspondence,
    sample_truth,
    segment_majority,
    segment_parts,
)


def test_sample_truth_takes_the_face_under_the_sample_and_never_an_unlabelled_one():
    # three unit squares side by side along x, two triangles each: labels 0 | -1 | 1
    V = np.array([[x, y, 0.0] for x in range(4) for y in (0, 1)])
    F = np.array([f for i in range(3) for f in ([2 * i, 2 * i + 2, 2 * i + 1], [2 * i + 1, 2 * i + 2, 2 * i + 3])])
    labels = np.repeat([0, -1, 1], 2)
    samples = np.array([[0.5, 0.5, 0.1], [2.9, 0.2, -0.1], [1.2, 0.5, 0.0], [1.8, 0.5, 0.0]])
    got = sample_truth(samples, V[F].mean(axis=1), labels, V, F)
    # on the unlabelled middle square the nearest labelled face decides: 0 at x = 1.2, 1 at x = 1.8
    np.testing.assert_array_equal(got, [0, 1, 0, 1])
    np.testing.assert_array_equal(sample_truth(samples, V[F].mean(axis=1), labels), got)  # point-cloud path
    with pytest.raises(InputError, match="no labelled element"):
        sample_truth(samples, V, -np.ones(len(V), int))


def test_over_segment_rung_perfect_permuted_and_one_wrong_segment():
    gt = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    perfect = segment_majority(np.array([0, 0, 1, 1, 2, 2, 3, 3]), gt)
    np.testing.assert_array_equal(perfect, gt)
    assert coseg_vote([perfect], [gt], [0, 1]).miou == 1.0
    assert coseg_vote([1 - gt], [gt], [0, 1]).miou == 1.0  # a permuted labelling scores the same
    # one segment straddles the boundary, 3 samples of part 0 and 1 of part 1: that sample goes wrong
    wrong = segment_majority(np.array([0, 0, 1, 1, 1, 1, 2, 2]), np.array([0, 0, 0, 0, 1, 1, 1, 1]))
    np.testing.assert_array_equal(wrong, [0, 0, 0, 0, 0, 0, 1, 1])  # tie 2:2 -> the smaller label
    np.testing.assert_array_equal(segment_parts(np.array([0, 0, 1, 1, 1, 1, 2, 2]), gt), [0, 0, 1])  # per segment
    # by hand: IoU(part 0) = 4/6, IoU(part 1) = 2/4
    assert coseg_vote([wrong], [gt], [0, 1]).miou == pytest.approx((4 / 6 + 2 / 4) / 2)
    with pytest.raises(InputError):
        segment_majority(np.zeros(3, int), np.zeros(4, int))


def test_oracle_matches_stay_in_the_part_and_frame_nn_does_not():
    a = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    la = np.array([0, 1, 2])
    b = np.array([[0.1, 0, 0], [0.9, 0, 0], [5.0, 0, 0]])
    lb = np.array([1, 0, 0])
    oracle = oracle_correspondence(a, la, b, lb)
    np.testing.assert_array_equal(oracle.index, [1, 0, 1])  # part 0 -> b's nearest part-0 sample, 1 -> b0
    np.testing.assert_array_equal(oracle.weight, [1, 1, 0])  # b has no part 2
    nn = frame_nn_correspondence(a, b)
    np.testing.assert_array_equal(nn.index, [0, 1, 1])
    np.testing.assert_array_equal(nn.weight, [1, 1, 1])


def test_kmeans_baseline_splits_two_far_blobs_consistently_across_shapes():
    rng = np.random.default_rng(0)
    shapes = [np.concatenate([rng.normal(0, 0.1, (20, 3)), rng.normal(5, 0.1, (30, 3))]) for _ in range(3)]
    labels = kmeans_baseline(shapes, 2)
    gt = [np.repeat([0, 1], [20, 30])] * 3
    assert [len(x) for x in labels] == [50, 50, 50]
    assert coseg_vote(labels, gt, [0, 1]).miou == 1.0
    with pytest.raises(InputError, match="cannot make"):
        kmeans_baseline([np.zeros((2, 3))], 3)


def test_ladder_on_a_finished_tiny_workspace(tmp_path):
    from genanalysis.analysis.stage import analyze_stage
    from genanalysis.config import preset
    from genanalysis.evaluation.coseg_stage import coseg_vote_protocol
    from genanalysis.matching.stage import match_stage
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.reconstruct import reconstruct_stage
    from genanalysis.model.train import train_stage
    from genanalysis.sdf.prepare import prepare_stage
    from genanalysis.segmentation.stage import segment_stage
    from genanalysis.workspace import Workspace

    cfg = preset("tiny")
    cfg.train.steps = 30
    cfg.train.checkpoint_every = 30
    root = tmp_path / "ws"
    for stage in (train_stage, fit_stage, reconstruct_stage, analyze_stage, match_stage, segment_stage):
        if stage is train_stage:
            prepare_stage("builtin:chair:3", root, cfg)
        stage(root, cfg)
    rows = {r["rung"]: r for r in ladder(root, cfg, seed=0)}
    assert list(rows) == list(RUNGS)
    true_k = rows["samples"]["K"]
    assert true_k >= 3 and all(rows[r]["K"] == true_k for r in ("ideal affinity", "oracle", "frame-nn", "ours",
                                                                "trivial k-means"))
    # the product rung is the coseg-vote protocol's figure, reached by another code path
    assert rows["product"]["mean"] == pytest.approx(coseg_vote_protocol(Workspace(root), cfg)["mean"])
    assert rows["product"]["chair"] == rows["product"]["mean"]
    # a sample's own true part mapped back can only lose what the mapping loses: it beats k-means here
    assert rows["samples"]["mean"] > rows["trivial k-means"]["mean"]
    # the No-TanAnal ablation's over-segments are made from its own cue, not read from the workspace
    from genanalysis.evaluation.ladder import _Collection
    from genanalysis.config import apply_overrides
    from genanalysis.segmentation.overseg import oversegment
    from genanalysis.segmentation.stage import shape_distance

    ablated = apply_overrides(cfg, ["segment.tangent_cue=false"])
    col = _Collection(Workspace(root), ablated)
    for a, seg in zip(col.analyses, col.segments):
        m = min(cfg.segment.num_oversegments, len(a["points"]))
        expected = oversegment(shape_distance(a, False), a["points"], m, k=cfg.analysis.k)
        np.testing.assert_array_equal(seg, expected)
    # the affinity table: one row per rung's matches, each cut within [0, K]
    from genanalysis.evaluation.ladder import ladder_affinity

    table = ladder_affinity(root, cfg)
    assert [r["matches"] for r in table] == ["oracle", "frame-nn", "ours"]
    assert all(0.0 <= r[key] <= true_k for r in table for key in ("ncut_truth", "ncut_found"))
    assert all(0.0 <= r["ncut_truth_cross"] <= r["ncut_truth"] + 1e-12 for r in table)
    # the cue line: the median over shapes of each shape's edge contrast
    graphs, _, _ = col.affinity_inputs()
    cues = ladder_cues(root, cfg)
    expected = np.nanmedian([edge_contrast(shape_distance(a, True), g, t)
                             for a, g, t in zip(col.analyses, graphs, col.truth)])
    assert cues["D"] == pytest.approx(expected) and cues["angle"] > 0


def test_ideal_within_by_hand():
    import scipy.sparse

    from genanalysis.segmentation.affinity import BlockAffinity

    # two shapes of 3 and 2 segments; within-shape entries 0.5, one cross-shape link 0.7 (0 <-> 3)
    W = np.full((5, 5), 0.0)
    W[:3, :3] = 0.5
    W[3:, 3:] = 0.5
    np.fill_diagonal(W, 0.0)
    W[0, 3] = W[3, 0] = 0.7
    block = BlockAffinity(scipy.sparse.csr_matrix(W), np.array([0, 3, 5]), [[1], [0]])
    parts = np.array([0, 0, 1, 1, 1])
    out = ideal_within(block, parts, other=0.2).W.toarray()
    want = np.array([[0.0, 1.0, 0.2, 0.7, 0.0],
                     [1.0, 0.0, 0.2, 0.0, 0.0],
                     [0.2, 0.2, 0.0, 0.0, 0.0],
                     [0.7, 0.0, 0.0, 0.0, 1.0],
                     [0.0, 0.0, 0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(out, want)
    assert ideal_within(block, parts).W[0, 2] == 0.0  # other = 0: no link between parts
    with pytest.raises(InputError, match="4 segment parts"):
        ideal_within(block, parts[:4])


def test_edge_contrast_by_hand():
    # a chain of four samples 0-1-2-3, parts [0, 0, 1, 1]: edges (0, 1) and (2, 3) inside, (1, 2) across
    graph = scipy.sparse.coo_matrix((np.ones(6), ([0, 1, 1, 2, 2, 3], [1, 0, 2, 1, 3, 2])), shape=(4, 4))
    D = np.zeros((4, 4))
    for i, j, d in [(0, 1, 1.0), (1, 2, 4.0), (2, 3, 3.0), (0, 3, 100.0)]:  # (0, 3) is not an edge
        D[i, j] = D[j, i] = d
    assert edge_contrast(D, graph, np.array([0, 0, 1, 1])) == pytest.approx(4.0 / 2.0)
    assert np.isnan(edge_contrast(D, graph, np.zeros(4, int)))        # no boundary: undefined
    assert np.isnan(edge_contrast(D, graph, np.arange(4)))            # no edge inside a part
    assert np.isnan(edge_contrast(np.zeros((4, 4)), graph, np.array([0, 0, 1, 1])))
    with pytest.raises(InputError):
        edge_contrast(D, graph, np.zeros(3, int))


def test_affinity_contrast_by_hand():
    # two shapes of three segments in a chain 0-1-2; parts [0, 0, 1] and [0, 1, 1]
    W = np.zeros((6, 6))
    for i, j, w in [(0, 1, 0.6), (1, 2, 0.2), (0, 2, 0.05),  # shape 0: (0, 2) do not touch
                    (3, 4, 0.3), (4, 5, 0.8),                  # shape 1
                    (0, 3, 0.4), (2, 4, 0.4), (1, 5, 0.2)]:    # cross-shape: the last joins parts 0 and 1
        W[i, j] = W[j, i] = w
    chain = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)
    got = affinity_contrast(W, np.array([0, 3, 6]), np.array([0, 0, 1, 0, 1, 1]), [chain, chain])
    assert got["within_same"] == pytest.approx((0.6 + 0.8) / 2)
    assert got["within_other"] == pytest.approx((0.2 + 0.3) / 2)
    assert got["contrast"] == pytest.approx(0.7 / 0.25)
    assert got["cross_same"] == pytest.approx(0.8 / 1.0)
    W[:3, 3:] = W[3:, :3] = 0.0  # no cross-shape links: undefined, not 0
    assert np.isnan(affinity_contrast(W, np.array([0, 3, 6]), np.zeros(6, int), [chain, chain])["cross_same"])
    with pytest.raises(InputError):
        affinity_contrast(W, np.array([0, 3, 6]), np.zeros(5, int), [chain, chain])


def test_normalized_cut_by_hand_and_its_minimum_by_brute_force():
    # two triangles of weight-1 edges joined by one edge of weight 0.5 between rows 2 and 3
    W = np.zeros((6, 6))
    for i, j, w in [(0, 1, 1), (1, 2, 1), (0, 2, 1), (3, 4, 1), (4, 5, 1), (3, 5, 1), (2, 3, 0.5)]:
        W[i, j] = W[j, i] = w
    halves = np.array([0, 0, 0, 1, 1, 1])
    assert normalized_cut(W, halves) == pytest.approx(2 * 0.5 / 6.5)
    assert normalized_cut(W, 7 + 2 * halves) == pytest.approx(2 * 0.5 / 6.5)  # any label values
    assert normalized_cut(W, np.zeros(6, int)) == 0.0
    # definition, term by term, for one other labelling
    lab = np.array([0, 1, 1, 2, 2, 0])
    want = sum(W[lab == k][:, lab != k].sum() / W[lab == k].sum() for k in range(3))
    assert normalized_cut(scipy.sparse.csr_matrix(W), lab) == pytest.approx(want)
    # the two triangles are the best of every two-way split
    best = min(itertools.product((0, 1), repeat=6), key=lambda l: normalized_cut(W, np.array(l))
               if 0 < sum(l) < 6 else np.inf)
    assert normalized_cut(W, np.array(best)) == pytest.approx(normalized_cut(W, halves))
    assert len(set(np.array(best)[:3])) == 1 and len(set(np.array(best)[3:])) == 1
    # the cut counted on a part of W, volumes from all of it: the bridge alone carries all of it
    bridge = np.zeros((6, 6))
    bridge[2, 3] = bridge[3, 2] = 0.5
    assert normalized_cut(W, halves, counted=bridge) == pytest.approx(normalized_cut(W, halves))
    assert normalized_cut(W, halves, counted=W - bridge) == 0.0
    assert normalized_cut(W, lab, counted=bridge) == pytest.approx(0.5 / W[lab == 1].sum() + 0.5 / W[lab == 2].sum())
    with pytest.raises(InputError, match="5 labels"):
        normalized_cut(W, halves[:5])
    with pytest.raises(InputError, match="counted"):
        normalized_cut(W, halves, counted=bridge[:5, :5])
