"""label-transfer-pdc: the softmax vote, the index vote, the per-target mIoU, the source cover."""

from __future__ import annotations

import numpy as np
import pytest

from genanalysis.errors import InputError
from genanalysis.evaluation.label_transfer import choose_sources, label_transfer_pdc
from genanalysis.transfer.vote import index_vote_labels, knn_vote_labels


def _brute_vote(query, src, labels, k, tau, w=None):
    out = []
    for q in query:
        d = np.linalg.norm(src - q, axis=1)
        nn = np.argsort(d, kind="stable")[:k]
        e = np.exp(-tau * d[nn])
        e = e / e.sum()
        if w is not None:
            e = e * w[nn]
        classes = np.unique(labels)
        score = [e[labels[nn] == c].sum() for c in classes]
        out.append(classes[int(np.argmax(score))])
    return np.array(out)


@pytest.mark.parametrize("d, expected", [(0.70, 2), (0.76, 1)])
def test_softmax_vote_threshold_is_ln9_over_tau(d, expected):
    # one source point of label 1 on the query, nine of label 2 at distance d:
    # label 1 wins iff 1 > 9 exp(-3 d), i.e. d > ln(9) / 3 = 0.7324
    angles = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    ring = np.stack([d * np.cos(angles), d * np.sin(angles), np.zeros(9)], axis=1)
    src = np.vstack([[0.0, 0.0, 0.0], ring])
    labels = np.array([1] + [2] * 9)
    got = knn_vote_labels(np.zeros((1, 3)), src, labels, k=10, tau=3.0)
    assert got.tolist() == [expected]


def test_vote_matches_brute_force_with_and_without_weights():
    rng = np.random.default_rng(1)
    src = rng.random((60, 3))
    labels = rng.integers(3, 7, size=60)
    query = rng.random((25, 3))
    w = rng.random(60)
    np.testing.assert_array_equal(knn_vote_labels(query, src, labels), _brute_vote(query, src, labels, 10, 3.0))
    np.testing.assert_array_equal(knn_vote_labels(query, src, labels, source_weights=w),
                                  _brute_vote(query, src, labels, 10, 3.0, w))
    # k larger than the pool uses every source point
    np.testing.assert_array_equal(knn_vote_labels(query, src[:4], labels[:4], k=10),
                                  _brute_vote(query, src[:4], labels[:4], 4, 3.0))


def test_zero_weight_sources_do_not_vote():
    src = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    labels = np.array([5, 6, 6])
    assert knn_vote_labels(np.zeros((1, 3)), src, labels, k=3).tolist() == [6]
    assert knn_vote_labels(np.zeros((1, 3)), src, labels, k=3, source_weights=[1.0, 0.0, 0.0]).tolist() == [5]


def test_index_vote_majority_weights_and_unmatched():
    labels = [np.array([0, 1, 2]), np.array([1, 1, 1]), np.array([2, 2, 2])]
    index = [np.array([0, 1, -1]), np.array([0, 2, -1]), np.array([1, 0, -1])]
    got = index_vote_labels(index, labels)
    # point 0: votes 0, 1, 2 -> tie -> smallest label 0; point 1: 1, 1, 2 -> 1; point 2: no vote
    assert got.tolist() == [0, 1, -1]
    w = [np.array([0.1, 1, 1]), np.array([0.1, 0.1, 1]), np.array([1.0, 5, 1])]
    assert index_vote_labels(index, labels, w).tolist() == [2, 2, -1]


def test_miou_over_present_parts_only():
    gt = [np.array([1, 1, 2, 2]), np.array([1, 1, 1, 3])]
    pred = [np.array([1, 1, 2, 2]), np.array([1, 1, 3, 3])]
    res = label_transfer_pdc(gt, pred)
    # shape 0: parts 1, 2 perfect; part 3 is not evaluated there
    assert res.shape_miou[0] == pytest.approx(1.0)
    # shape 1: part 1: 2/3, part 3: 1/2
    assert res.shape_miou[1] == pytest.approx((2 / 3 + 1 / 2) / 2)
    assert res.miou == pytest.approx((1 + (2 / 3 + 1 / 2) / 2) / 2)
    np.testing.assert_array_equal(res.parts, [1, 2, 3])
    assert np.isnan(res.part_iou[0, 2]) and np.isnan(res.part_iou[1, 1])


def test_fixed_parts_score_absent_parts_zero_like_pdc_tables():
    gt = [np.array([47, 47, 48])]
    pred = [np.array([47, 47, 48])]
    assert label_transfer_pdc(gt, pred).miou == pytest.approx(1.0)
    assert label_transfer_pdc(gt, pred, parts=[47, 48, 49]).miou == pytest.approx(2 / 3)


def test_unmatched_points_count_as_wrong():
    res = label_transfer_pdc([np.array([0, 0, 1, 1])], [np.array([0, -1, 1, 1])])
    assert res.miou == pytest.approx((1 / 2 + 1) / 2)


def test_end_to_end_transfer_from_a_translated_copy():
    rng = np.random.default_rng(4)
    tgt = rng.random((200, 3))
    gt = (tgt[:, 0] > 0.5).astype(int) + 2 * (tgt[:, 2] > 0.7)
    # two sources: the same shape jittered in the common frame; with k = 2 each target
    # point is voted by its own two copies only, so the transfer is exact
    srcs = [tgt + rng.normal(0, 1e-5, tgt.shape) for _ in range(2)]
    pooled = np.vstack(srcs)
    pred = knn_vote_labels(tgt, pooled, np.concatenate([gt, gt]), k=2)
    assert label_transfer_pdc([gt], [pred]).miou == pytest.approx(1.0)
    # PDC's k = 10 at tau = 3 smooths over unit-scale neighbourhoods: some points change
    pred10 = knn_vote_labels(tgt, pooled, np.concatenate([gt, gt]), k=10)
    assert label_transfer_pdc([gt], [pred10]).miou < 1.0


def test_choose_sources_covers_every_part_deterministically():
    labels = {
        "e": np.array([1, 2]),
        "a": np.array([1]),
        "d": np.array([3, 4]),
        "b": np.array([1, 2, 3]),
        "c": np.array([4]),
        "f": np.array([1, 2, 3, 4]),
    }
    # f adds 4 parts at once: chosen first, then the earliest ids fill the slots
    assert choose_sources(labels, n=3) == ["f", "a", "b"]
    del labels["f"]
    # b (3 new parts), then c and d add part 4 -> the earlier id c
    assert choose_sources(labels, n=5) == ["b", "c", "a", "d", "e"]
    assert choose_sources(labels, n=2, parts=[1, 2]) == ["b", "a"]
    assert choose_sources({"x": np.array([1])}, n=5) == ["x"]


def test_choose_sources_errors():
    with pytest.raises(InputError, match="no candidate shape has part"):
        choose_sources({"a": np.array([1])}, parts=[1, 2])
    with pytest.raises(InputError, match="more than n=1"):
        choose_sources({"a": np.array([1]), "b": np.array([2])}, n=1)
    with pytest.raises(InputError, match="empty"):
        choose_sources({})


@pytest.mark.parametrize("call, message", [
    (lambda: knn_vote_labels(np.zeros((2, 3)), np.zeros((3, 3)), np.array([0, 1])), "source_labels has 2"),
    (lambda: knn_vote_labels(np.zeros((2, 2)), np.zeros((3, 3)), np.array([0, 1, 1])), r"\(n, 3\)"),
    (lambda: knn_vote_labels(np.zeros((2, 3)), np.full((1, 3), np.nan), np.array([0])), "non-finite"),
    (lambda: knn_vote_labels(np.zeros((1, 3)), np.zeros((1, 3)), [0], source_weights=[1.0, 2.0]), r"shape \(1,\)"),
    (lambda: label_transfer_pdc([np.array([0, 1])], [np.array([0])]), "has 1 labels but gt_labels has 2"),
    (lambda: label_transfer_pdc([np.array([0])], []), "pred_labels has 0 shapes but gt_labels has 1"),
    (lambda: index_vote_labels([np.array([0, 3])], [np.array([0, 1])]), "outside -1..1"),
    (lambda: index_vote_labels([np.array([0]), np.array([0, 0])], [np.array([0]), np.array([1])]),
     "has 2 entries"),
    (lambda: index_vote_labels([np.array([-1])], [np.array([], dtype=int)]), "all empty"),
])
def test_bad_input_raises_one_line_error(call, message):
    with pytest.raises(InputError, match=message) as err:
        call()
    assert "\n" not in str(err.value)


def test_shapenetpart_airplane_transferred_onto_itself(data_root):
    root = data_root / "shapenetpart" / "shapenetcore_partanno_segmentation_benchmark_v0" / "02691156"
    sid = "1021a0914a7207aff927ed529ad90a11"
    pts = np.loadtxt(root / "points" / f"{sid}.pts")
    seg = np.loadtxt(root / "points_label" / f"{sid}.seg", dtype=np.int64)
    assert label_transfer_pdc([seg], [knn_vote_labels(pts, pts, seg, k=1)]).miou == pytest.approx(1.0)
    # PDC's 10-neighbour vote on the shape itself only blurs part boundaries a little
    res = label_transfer_pdc([seg], [knn_vote_labels(pts, pts, seg)])
    assert 0.9 < res.miou < 1.0
    np.testing.assert_array_equal(res.parts, [1, 2, 3, 4])
