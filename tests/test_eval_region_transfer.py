"""region-transfer-bsrc: IoU of carried regions, both correspondence forms, BSRC chairs."""

from __future__ import annotations

import numpy as np
import pytest
from plyfile import PlyData
from scipy.spatial import cKDTree

from genanalysis.errors import InputError
from genanalysis.evaluation.region_transfer import (
    region_iou,
    region_transfer_bsrc,
    transfer_regions_by_index,
    transfer_regions_by_points,
)


def _line_regions(n=50):
    reg = np.zeros((n, 2), bool)
    reg[0:10, 0] = True
    reg[20:40, 1] = True
    return reg


def test_identity_correspondence_scores_one():
    reg = _line_regions()
    pred = transfer_regions_by_index(reg, np.arange(50))
    res = region_transfer_bsrc([pred], [reg])
    assert res.miou == 1.0
    np.testing.assert_array_equal(res.region_iou, [[1.0, 1.0]])


def test_shifted_correspondence_by_hand():
    reg = _line_regions()
    idx = np.arange(50) - 5            # target j <-> source j - 5; j < 5 has no match
    idx[idx < 0] = -1
    pred = transfer_regions_by_index(reg, idx)
    assert np.flatnonzero(pred[:, 0]).tolist() == list(range(5, 15))
    res = region_transfer_bsrc([pred], [reg])
    # region 0: 5 / 15; region 1: target 25..44 vs 20..39 -> 15 / 25
    np.testing.assert_allclose(res.region_iou[0], [1 / 3, 0.6])
    assert res.miou == pytest.approx((1 / 3 + 0.6) / 2)


def test_mean_over_regions_then_pairs_and_empty_regions():
    a = np.array([[1, 0], [1, 0], [0, 0]], bool)
    b = np.array([[1, 0], [0, 0], [0, 0]], bool)
    # region 1 is empty in both: 1; region 0: 1/2
    np.testing.assert_allclose(region_iou(b, a), [0.5, 1.0])
    res = region_transfer_bsrc([a, b], [a, a])
    np.testing.assert_allclose(res.pair_miou, [1.0, 0.75])
    assert res.miou == pytest.approx(0.875)


def test_carried_points_vote_by_hand():
    # one target point; three samples at distance 0.1 (two inside the region), one far
    reg = np.array([[True], [True], [False], [True]])
    carried = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0.1, 0], [5, 0, 0]])
    tgt = np.zeros((1, 3))
    assert transfer_regions_by_points(reg, carried, tgt, k=3).tolist() == [[True]]
    # down-weighting the two inside samples below the outside one flips it
    assert transfer_regions_by_points(reg, carried, tgt, weights=[0.2, 0.2, 1.0, 1.0], k=3).tolist() == [[False]]
    # a tie (equal weight inside and out) is outside
    assert transfer_regions_by_points(reg, carried, tgt, weights=[0.5, 0.5, 1.0, 1.0], k=3).tolist() == [[False]]


def test_carried_points_exact_placement_scores_one():
    rng = np.random.default_rng(0)
    tgt = rng.random((300, 3))
    reg = np.stack([tgt[:, 0] < 0.3, tgt[:, 1] > 0.6], axis=1)
    perm = rng.permutation(300)
    # source samples = the target points in another order, carried exactly onto them
    pred = transfer_regions_by_points(reg[perm], tgt[perm], tgt, k=1)
    assert region_transfer_bsrc([pred], [reg]).miou == 1.0
    # nearest-target-index form: carried point = target point at that index
    nearest = cKDTree(tgt).query(tgt[perm] + 1e-6)[1]
    pred = transfer_regions_by_points(reg[perm], tgt[nearest], tgt, k=1)
    assert region_transfer_bsrc([pred], [reg]).miou == 1.0


@pytest.mark.parametrize("call, message", [
    (lambda: region_iou(np.zeros((3, 2), bool), np.zeros((4, 2), bool)), "has 3 points, expected 4"),
    (lambda: region_iou(np.zeros((3, 1), bool), np.zeros((3, 2), bool)), "has 1 regions but gt has 2"),
    (lambda: region_iou(np.full((3, 1), 2), np.zeros((3, 1), bool)), "0/1"),
    (lambda: transfer_regions_by_index(np.zeros((3, 1), bool), np.array([0, 3])), r"outside -1\.\.2"),
    (lambda: transfer_regions_by_points(np.zeros((3, 1), bool), np.zeros((2, 3)), np.zeros((2, 3))),
     "has 3 points, expected 2"),
    (lambda: region_transfer_bsrc([np.zeros((2, 1), bool)], []), "need the same non-zero number"),
    (lambda: region_transfer_bsrc([np.zeros((2, 1), bool)], [np.zeros((3, 1), bool)]), "pair 0: pred has 2 points"),
])
def test_bad_input_raises_one_line_error(call, message):
    with pytest.raises(InputError, match=message) as err:
        call()
    assert "\n" not in str(err.value)


def _read_xyz(path):
    v = PlyData.read(str(path))["vertex"]
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)


def _bsrc_object(folder):
    pts = _read_xyz(folder / "obj_pcd.ply")
    files = sorted(folder.glob("cropped_*.ply"))
    tree = cKDTree(pts)
    reg = np.zeros((len(pts), len(files)), bool)
    for r, f in enumerate(files):
        d, i = tree.query(_read_xyz(f))
        reg[i[d <= 1e-3], r] = True
    return pts, reg, [f.stem for f in files]


def test_bsrc_chairs(data_root):
    chairs = data_root / "bsrc" / "dataset" / "Chair"
    p1, r1, names1 = _bsrc_object(chairs / "chair1")
    p2, r2, names2 = _bsrc_object(chairs / "chair2")
    assert names1 == names2 and r1.shape == (8192, 8) and r1.any(axis=0).all()
    # chair 1 onto a re-ordered copy of itself, through both correspondence forms
    perm = np.random.default_rng(1).permutation(len(p1))
    by_index = transfer_regions_by_index(r1, perm)
    by_points = transfer_regions_by_points(r1, p1, p1[perm], k=1)
    res = region_transfer_bsrc([by_index, by_points], [r1[perm], r1[perm]])
    assert res.miou == 1.0
    # chair 1 -> chair 2 by plain nearest neighbour in the given frames: a crude but
    # non-trivial correspondence, worse than the identity
    crude = transfer_regions_by_points(r1, p1, p2)
    res = region_transfer_bsrc([crude], [r2])
    assert 0.0 < res.miou < 1.0
