"""pck-keypointnet: geodesics on the k-NN graph, strict thresholds, skipped keypoints."""

from __future__ import annotations

import json

import numpy as np
import pytest

from genanalysis.errors import InputError
from genanalysis.evaluation.keypoints import (
    THRESHOLDS,
    geodesic_distances,
    normalize_cloud,
    pck_keypointnet,
    snap_to_points,
    transfer_keypoints_pdc,
)


def _line():
    """65 points 1/32 apart on [-1, 1]: already centred with max norm 1, exact distances."""
    x = np.arange(-32, 33) / 32.0
    return np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)


def _floyd_reference(pts, k):
    """All-pairs shortest paths by Floyd-Warshall on a naively built k-NN graph."""
    n = len(pts)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    g = np.full((n, n), np.inf)
    np.fill_diagonal(g, 0.0)
    for i in range(n):
        order = [j for j in np.argsort(d[i], kind="stable") if j != i][:k]
        for j in order:
            g[i, j] = g[j, i] = d[i, j]
    for m in range(n):
        g = np.minimum(g, g[:, m:m + 1] + g[m:m + 1, :])
    return g


def test_error_exactly_on_threshold_is_a_miss_just_beyond_is_a_hit():
    pts = _line()
    res = pck_keypointnet([pts], [np.array([32])], [np.array([40])], thresholds=[0.25, 0.25 + 1e-9])
    assert res.errors[0].tolist() == [0.25]
    np.testing.assert_array_equal(res.curve, [0.0, 1.0])


def test_default_curve_on_a_path():
    pts = _line()
    # exact hit: 0 < t fails only at t = 0; one step off: error 1/32 = 0.03125
    res = pck_keypointnet([pts, pts], [np.array([32]), np.array([10])], [np.array([32]), np.array([11])])
    np.testing.assert_allclose(res.thresholds, THRESHOLDS)
    np.testing.assert_allclose(res.shape_pck[0], [0] + [1] * 10)
    np.testing.assert_allclose(res.shape_pck[1], [0, 0, 0, 0] + [1] * 7)
    np.testing.assert_allclose(res.curve, [0, 0.5, 0.5, 0.5] + [1] * 7)
    assert res.pck_01 == 0.5 and res.pck_02 == 0.5


def test_missing_ground_truth_is_skipped_missing_prediction_is_a_miss():
    pts = _line()
    res = pck_keypointnet([pts], [np.array([32, -1, 0, 5])], [np.array([32, 7, 64, -1])])
    # evaluated keypoints 0, 2, 3: hit, miss (geodesic 2), miss (no prediction)
    assert np.isnan(res.errors[0][1])
    assert res.errors[0][2] == pytest.approx(2.0)
    assert res.errors[0][3] == np.inf
    assert res.pck_01 == pytest.approx(1 / 3)


def test_shape_without_keypoints_is_left_out_of_the_mean():
    pts = _line()
    res = pck_keypointnet([pts, pts], [np.array([-1, -1]), np.array([3, 4])], [np.array([0, 0]), np.array([3, 60])])
    assert np.all(np.isnan(res.shape_pck[0]))
    assert res.pck_01 == 0.5
    with pytest.raises(InputError, match="no target shape has a ground-truth keypoint"):
        pck_keypointnet([pts], [np.array([-1])], [np.array([0])])


def test_geodesic_follows_the_cloud_not_the_straight_line():
    # a U: two arms 0.5 apart, joined at the bottom; 20-NN edges never cross the gap
    t = np.arange(0, 100) * 0.02
    left = np.stack([np.zeros(100), t, np.zeros(100)], axis=1)
    bottom = np.stack([np.arange(1, 25) * 0.02, np.zeros(24), np.zeros(24)], axis=1)
    right = left + [0.5, 0, 0]
    pts = np.vstack([left, bottom, right])
    tip_l, tip_r = 99, len(pts) - 1
    geo = geodesic_distances(pts, np.array([tip_l]))[0, tip_r]
    assert np.linalg.norm(pts[tip_l] - pts[tip_r]) == pytest.approx(0.5)
    # down one arm, across, up the other: 4.46 along the cloud, less only by edges
    # cutting the two corners (each saves at most 0.4 - 0.2 sqrt(2) = 0.117)
    assert 4.46 - 2 * (0.4 - 0.2 * np.sqrt(2)) - 1e-9 <= geo <= 4.46 + 1e-9


def test_geodesics_match_floyd_warshall_reference():
    rng = np.random.default_rng(2)
    pts = rng.random((40, 3))
    ref = _floyd_reference(pts, k=5)
    got = geodesic_distances(pts, np.arange(40), k=5)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_disconnected_prediction_is_unreachable():
    pts = np.vstack([_line(), _line() + [0, 10, 0]])
    res = pck_keypointnet([pts], [np.array([5])], [np.array([70])])
    assert res.errors[0][0] == np.inf and res.curve[-1] == 0.0


def test_pck_is_invariant_to_translation_and_scale():
    rng = np.random.default_rng(5)
    pts = rng.random((300, 3))
    gt = np.array([0, 10, 20, 30])
    pred = np.array([1, 10, 25, 299])
    a = pck_keypointnet([pts], [gt], [pred])
    b = pck_keypointnet([pts * 7.0 + [3, -2, 1]], [gt], [pred])
    np.testing.assert_allclose(a.errors[0], b.errors[0], rtol=1e-12)
    np.testing.assert_array_equal(a.curve, b.curve)


def test_normalize_cloud():
    pts = np.array([[1.0, 1, 1], [3, 1, 1], [2, 1, 1]])
    np.testing.assert_allclose(normalize_cloud(pts), [[-1, 0, 0], [1, 0, 0], [0, 0, 0]])
    with pytest.raises(InputError, match="all equal"):
        normalize_cloud(np.ones((3, 3)))


def test_snap_and_pdc_mean_transfer():
    pts = _line()
    got = snap_to_points(pts, np.array([[0.01, 0.2, 0], [np.nan, np.nan, np.nan], [-5, 0, 0]]))
    assert got.tolist() == [32, -1, 0]
    s1 = np.array([[0.0, 0, 0], [np.nan] * 3, [np.nan] * 3])
    s2 = np.array([[0.5, 0, 0], [0.25, 0, 0], [np.nan] * 3])
    # keypoint 0: mean of 0 and 0.5 -> 0.25 (index 40); keypoint 1: only s2; keypoint 2: none
    assert transfer_keypoints_pdc([s1, s2], pts).tolist() == [40, 40, -1]


@pytest.mark.parametrize("call, message", [
    (lambda: pck_keypointnet([_line()], [np.array([1, 2])], [np.array([1])]), "has 1 keypoints but gt_index has 2"),
    (lambda: pck_keypointnet([_line()], [np.array([1])], [np.array([65])]), r"pred_index\[0\] has indices outside"),
    (lambda: pck_keypointnet([_line()], [np.array([1])], []), "has 1 shapes but pred_index has 0"),
    (lambda: pck_keypointnet([_line()[:, :2]], [np.array([1])], [np.array([1])]), r"\(n, 3\)"),
    (lambda: geodesic_distances(_line(), np.array([99])), "outside 0..64"),
    (lambda: transfer_keypoints_pdc([np.zeros((2, 3)), np.zeros((3, 3))], _line()), "different numbers"),
])
def test_bad_input_raises_one_line_error(call, message):
    with pytest.raises(InputError, match=message) as err:
        call()
    assert "\n" not in str(err.value)


def _read_pcd(path):
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("DATA ascii")) + 1
    return np.array([[float(v) for v in line.split()[:3]] for line in lines[start:] if line.strip()])


def test_keypointnet_chair_self_and_neighbour_transfer(data_root):
    kn = data_root / "keypointnet"
    mid = "88382b877be91b2a572f8e1c1caad99e"
    pts = _read_pcd(kn / "pcds" / "03001627" / f"{mid}.pcd")
    entry = next(a for a in json.loads((kn / "annotations" / "chair.json").read_text()) if a["model_id"] == mid)
    gt = np.full(21, -1)
    for kp in entry["keypoints"]:
        gt[kp["semantic_id"]] = kp["pcd_info"]["point_index"]
    assert len(pts) == 2048 and np.sum(gt >= 0) == 10
    res = pck_keypointnet([pts], [gt], [gt])
    assert res.pck_01 == 1.0 and res.pck_02 == 1.0 and res.curve[0] == 0.0
    # a keypoint moved to its nearest other point errs by exactly that (normalised) edge
    norm = normalize_cloud(pts)
    d = np.linalg.norm(norm[:, None] - norm[None, gt[gt >= 0]], axis=2)
    d[gt[gt >= 0], np.arange(10)] = np.inf
    nearest = np.argmin(d, axis=0)
    pred = gt.copy()
    pred[gt >= 0] = nearest
    res = pck_keypointnet([pts], [gt], [pred])
    np.testing.assert_allclose(res.errors[0][gt >= 0], d[nearest, np.arange(10)], rtol=1e-12)
    assert 0.0 < res.pck_02 <= 1.0
