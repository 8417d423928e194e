"""coseg-vote / coseg-daenet: hand-made cases, a loop reference, COSEG ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from genanalysis.errors import InputError
from genanalysis.evaluation.coseg import category_mean, coseg_daenet, coseg_vote


def _reference_vote_miou(pred, gt, n_parts):
    """DAE-Net's loops, written out: vote over all shapes, then per-shape part IoU."""
    n_branch = max(int(p.max()) for p in pred) + 1
    poll = np.zeros((n_branch, n_parts), np.int64)
    for p, g in zip(pred, gt):
        for i in range(n_branch):
            for j in range(n_parts):
                poll[i, j] += np.sum((p == i) & (g == j))
    mapping = np.argmax(poll, 1)
    shape_miou = []
    for p, g in zip(pred, gt):
        lab = mapping[p]
        ious = []
        for i in range(n_parts):
            if np.sum(g == i) == 0 and np.sum(lab == i) == 0:
                ious.append(1.0)
            else:
                ious.append(np.sum((g == i) & (lab == i)) / float(np.sum((g == i) | (lab == i))))
        shape_miou.append(np.mean(ious))
    return float(np.mean(shape_miou)), mapping


def test_perfect_prediction_with_permuted_labels_scores_one():
    gt = [np.array([1, 1, 2, 3, 3]), np.array([3, 2, 2, 1])]
    perm = {1: 7, 2: 0, 3: 4}
    pred = [np.array([perm[v] for v in g]) for g in gt]
    for fn in (coseg_vote, coseg_daenet):
        res = fn(pred, gt, parts=[1, 2, 3])
        assert res.miou == 1.0
        assert res.accuracy == 1.0
        assert res.mapping == {0: 2, 4: 3, 7: 1}


def test_part_missing_from_prediction_and_gt_scores_one():
    # shape 0 has no part 3 and the prediction uses no label mapped to 3 there
    gt = [np.array([1, 1, 2, 2]), np.array([1, 2, 3, 3])]
    pred = [np.array([5, 5, 6, 6]), np.array([5, 6, 8, 8])]
    res = coseg_vote(pred, gt, parts=[1, 2, 3])
    np.testing.assert_array_equal(res.part_iou[0], [1.0, 1.0, 1.0])
    assert res.miou == 1.0


def test_part_missing_from_gt_but_predicted_scores_zero():
    # label 9 votes for part 3 (shape 1), but on shape 0 it covers a part-1 point
    gt = [np.array([1, 1, 2, 2]), np.array([3, 3, 3, 1])]
    pred = [np.array([9, 1, 2, 2]), np.array([9, 9, 9, 1])]
    res = coseg_vote(pred, gt, parts=[1, 2, 3])
    assert res.mapping == {1: 1, 2: 2, 9: 3}
    # shape 0: part1 IoU 1/2, part2 1, part3 predicted but absent: 0/1 = 0
    np.testing.assert_allclose(res.part_iou[0], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(res.part_iou[1], [1.0, 1.0, 1.0])
    assert res.miou == pytest.approx((1.5 / 3 + 1.0) / 2)
    np.testing.assert_allclose(res.shape_accuracy, [0.75, 1.0])


def test_over_segmentation_maps_several_labels_to_one_part():
    gt = [np.array([0, 0, 0, 0, 1, 1])]
    pred = [np.array([10, 11, 12, 10, 20, 20])]
    res = coseg_vote(pred, gt, parts=[0, 1])
    assert res.miou == 1.0 and res.mapping == {10: 0, 11: 0, 12: 0, 20: 1}


def test_greedy_reassignment_by_hand():
    # part A (0): 100 points, part B (1): 10 points; label 0 covers 88 A points,
    # label 1 covers the other 12 A points and all of B, so both vote for A.
    gt = [np.array([0] * 100 + [1] * 10)]
    pred = [np.array([0] * 88 + [1] * 12 + [1] * 10)]
    vote = coseg_vote(pred, gt, parts=[0, 1])
    assert vote.mapping == {0: 0, 1: 0}
    np.testing.assert_allclose(vote.part_iou[0], [100 / 110, 0.0])
    assert vote.accuracy == pytest.approx(100 / 110)
    # label 0 -> B: IoU_A = 12/110, IoU_B = 0 (rejected); label 1 -> B: 88/100, 10/22
    dae = coseg_daenet(pred, gt, parts=[0, 1])
    assert dae.mapping == {0: 0, 1: 1}
    np.testing.assert_allclose(dae.part_iou[0], [0.88, 10 / 22])
    assert dae.miou == pytest.approx((0.88 + 10 / 22) / 2)
    assert dae.accuracy == pytest.approx(98 / 110)


def test_greedy_rounding_hides_gains_below_half_a_tenth_of_a_percent():
    # the hand case above, diluted among 1999 perfectly labelled 2-point shapes: the
    # reassignment of label 1 raises the category mIoU from 99.9727 % to 99.9836 %,
    # both 100.0 at DAE-Net's rounding, so it is kept only with exact comparison
    hand_gt = np.array([0] * 100 + [1] * 10)
    hand_pred = np.array([0] * 88 + [1] * 22)
    gt = [hand_gt] + [np.array([0, 1])] * 1999
    pred = [hand_pred] + [np.array([0, 2])] * 1999
    exact = coseg_daenet(pred, gt, parts=[0, 1], decimals=None)
    rounded = coseg_daenet(pred, gt, parts=[0, 1], decimals=1)
    assert exact.mapping == {0: 0, 1: 1, 2: 1}
    assert rounded.mapping == {0: 0, 1: 0, 2: 1}
    assert exact.miou == pytest.approx((1999 + (0.88 + 10 / 22) / 2) / 2000)
    assert rounded.miou == pytest.approx((1999 + (100 / 110) / 2) / 2000)


def test_greedy_never_lowers_the_vote_score_and_matches_loop_reference():
    rng = np.random.default_rng(0)
    for trial in range(5):
        n_parts = 4
        gt = [rng.integers(0, n_parts, size=rng.integers(30, 80)) for _ in range(6)]
        pred = []
        for g in gt:  # a noisy relabelling with some over-segmentation
            p = (g * 2 + rng.integers(0, 2, size=g.size)) % 7
            flip = rng.random(g.size) < 0.3
            p[flip] = rng.integers(0, 7, size=flip.sum())
            pred.append(p)
        ref, ref_map = _reference_vote_miou(pred, gt, n_parts)
        vote = coseg_vote(pred, gt, parts=range(n_parts))
        assert vote.miou == pytest.approx(ref, abs=1e-12)
        used = np.unique(np.concatenate(pred))
        assert vote.mapping == {int(u): int(ref_map[u]) for u in used}
        dae = coseg_daenet(pred, gt, parts=range(n_parts), decimals=None)
        assert dae.miou >= vote.miou - 1e-12
        # the returned score is the score of the returned mapping
        relabelled = [np.array([dae.mapping[v] for v in p]) for p in pred]
        ident = coseg_vote(relabelled, gt, parts=range(n_parts))
        assert ident.miou == pytest.approx(dae.miou, abs=1e-12)


def test_area_weighted_accuracy():
    gt = [np.array([0, 0, 1, 1])]
    pred = [np.array([0, 1, 1, 1])]
    res = coseg_vote(pred, gt, parts=[0, 1], areas=[np.array([1.0, 3.0, 4.0, 2.0])])
    # mapping identity; the one wrong face has area 3 of 10
    assert res.mapping == {0: 0, 1: 1}
    assert res.accuracy == pytest.approx(0.7)
    assert coseg_vote(pred, gt, parts=[0, 1]).accuracy == pytest.approx(0.75)
    # IoU still counts faces: part 0: 1/2, part 1: 2/3
    assert res.miou == pytest.approx(7 / 12)


@pytest.mark.parametrize("kwargs, message", [
    (dict(pred=[np.array([0, 1])], gt=[np.array([0, 1, 1])], parts=[0, 1]), "pred has 2 labels but gt has 3"),
    (dict(pred=[np.array([0])], gt=[np.array([0]), np.array([1])], parts=[0, 1]), "pred has 1 shapes but gt has 2"),
    (dict(pred=[np.array([0, 1])], gt=[np.array([0, 5])], parts=[0, 1]), "label 5, not one of the parts"),
    (dict(pred=[], gt=[], parts=[0, 1]), "empty"),
    (dict(pred=[np.array([0.5, 1.0])], gt=[np.array([0, 1])], parts=[0, 1]), "non-integer"),
    (dict(pred=[np.array([0, 1])], gt=[np.array([0, 1])], parts=[0, 0]), "twice"),
    (dict(pred=[np.array([0, 1])], gt=[np.array([0, 1])], parts=[0, 1], areas=[np.array([1.0, -1.0])]),
     "non-negative"),
])
def test_bad_input_raises_one_line_error(kwargs, message):
    with pytest.raises(InputError, match=message) as err:
        coseg_vote(**kwargs)
    assert "\n" not in str(err.value)


def test_float_labels_of_shapenetpart_normal_layout_are_accepted():
    gt = [np.array([47.0, 48.0, 48.0])]
    res = coseg_vote([np.array([0, 1, 1])], gt, parts=[47, 48, 49])
    assert res.miou == 1.0


def test_coseg_large_chairs_ground_truth_permuted(data_root):
    gt_dir = data_root / "coseg" / "original" / "Large-Chairs" / "gt"
    gt = [np.loadtxt(gt_dir / f"{i}.seg", dtype=np.int64) for i in (0, 1, 4)]
    assert set(np.unique(gt[0])) == {2, 3}           # chair 0 has no part 1
    perm = np.array([0, 30, 10, 20])
    pred = [perm[g] for g in gt]
    res = coseg_daenet(pred, gt, parts=[1, 2, 3])
    assert res.miou == 1.0 and res.accuracy == 1.0
    assert res.part_iou[0, 0] == 1.0                  # absent from both
    # corrupt the labels of one part on one chair: that part's IoU drops exactly
    pred[1] = pred[1].copy()
    idx = np.flatnonzero(gt[1] == 1)[:100]
    pred[1][idx] = 10                                  # 100 part-1 faces called part 2
    res = coseg_vote(pred, gt, parts=[1, 2, 3])
    n1, n2 = np.sum(gt[1] == 1), np.sum(gt[1] == 2)
    np.testing.assert_allclose(res.part_iou[1], [(n1 - 100) / n1, n2 / (n2 + 100), 1.0])


def test_category_mean_leaves_out_excluded_categories():
    perfect = coseg_vote([np.array([0, 1])], [np.array([0, 1])], parts=[0, 1])
    half = coseg_vote([np.array([0, 0])], [np.array([0, 1])], parts=[0, 1])
    assert half.miou == pytest.approx(0.25)        # part 0: 1/2, part 1: 0
    results = {"Chair": perfect, "Table": half, "Car": half}
    assert category_mean(results) == pytest.approx(0.5)
    assert category_mean(results, exclude=["car"]) == pytest.approx(0.625)
    with pytest.raises(InputError, match="no category left"):
        category_mean({"Car": half}, exclude=["Car"])
