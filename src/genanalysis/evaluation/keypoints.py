"""Keypoint transfer accuracy, ``pck-keypointnet`` (KeypointNet ``benchmark_scripts``, DESIGN §9).

The error of a transferred keypoint is the geodesic distance, on the target's point
cloud, between the point it lands on and the ground-truth keypoint point. Geodesics
are shortest paths on the 20-nearest-neighbour distance graph of the cloud (taken as
undirected), after centring the cloud at its mean and scaling it by its largest point
norm (``utils.gen_geo_dists`` and ``dataset.normalize_pc``). PCK at threshold t is the
fraction of a shape's keypoints with error < t (strictly), averaged over shapes
(``metrics.eval_pck``); keypoints missing from a target's ground truth are skipped.

KeypointNet resolves rotational symmetries of some categories by picking, per shape,
the symmetric copy of the ground truth that the network's logits like best; that step
depends on a network and is not part of these functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from sklearn.neighbors import kneighbors_graph

from genanalysis.errors import InputError
from genanalysis.checks import as_labels, as_points, same_length

THRESHOLDS = 0.01 * np.arange(11)
"""KeypointNet's PCK thresholds 0.00, 0.01, ..., 0.10 (in units of the normalised cloud)."""


class PCKResult(NamedTuple):
    """PCK of transferred keypoints over the target shapes.

    Attributes
    ----------
    thresholds : (L,) float64
    curve : (L,) float64
        Mean over evaluated shapes of the per-shape PCK at each threshold.
    pck_01, pck_02 : float
        The curve at 0.01 and 0.02 (NaN when those thresholds are not in the list).
    shape_pck : (S, L) float64
        Per-shape PCK; NaN rows for shapes without any ground-truth keypoint.
    errors : list of (K_s,) float64
        Geodesic error of every keypoint (NaN where missing from the ground truth,
        inf where the prediction is missing or unreachable on the graph).
    """

    thresholds: np.ndarray
    curve: np.ndarray
    pck_01: float
    pck_02: float
    shape_pck: np.ndarray
    errors: list


def normalize_cloud(points: np.ndarray) -> np.ndarray:
    """Centre a point cloud at its mean and scale it by its largest point norm.

    Parameters
    ----------
    points : (n, 3) float

    Returns
    -------
    (n, 3) float64
    """
    pts = as_points(points, "points")
    centred = pts - pts.mean(axis=0)
    scale = np.linalg.norm(centred, axis=1).max()
    if not scale > 0:
        raise InputError("points are all equal: cannot normalise the cloud")
    return centred / scale


def geodesic_distances(points: np.ndarray, sources: np.ndarray, k: int = 20) -> np.ndarray:
    """Shortest-path distances from some points to all, on the k-NN distance graph.

    Parameters
    ----------
    points : (n, 3) float
        The cloud, used as given (normalise it first for the protocol's units).
    sources : (s,) int
        Indices of the points to measure from.
    k : int
        Neighbours per point (KeypointNet: 20; at most n - 1 are used). An edge joins
        i and j when either is among the other's k nearest; its length is their
        Euclidean distance.

    Returns
    -------
    (s, n) float64
        ``inf`` between points in different connected components.
    """
    pts = as_points(points, "points")
    src = as_labels(sources, "sources")
    if np.any(src < 0) or np.any(src >= len(pts)):
        raise InputError(f"sources has indices outside 0..{len(pts) - 1}")
    if len(pts) < 2:
        return np.zeros((len(src), len(pts)))
    graph = kneighbors_graph(pts, min(int(k), len(pts) - 1), mode="distance", include_self=False)
    return dijkstra(graph, directed=False, indices=src)


def snap_to_points(points: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Index of the cloud point nearest to each position; -1 for NaN positions.

    Parameters
    ----------
    points : (n, 3) float
    positions : (K, 3) float, rows of NaN where there is no position

    Returns
    -------
    (K,) int64
    """
    pts = as_points(points, "points")
    pos = as_points(positions, "positions", allow_nan=True)
    out = np.full(len(pos), -1, dtype=np.int64)
    ok = np.all(np.isfinite(pos), axis=1)
    if np.any(ok):
        out[ok] = cKDTree(pts).query(pos[ok])[1]
    return out


def transfer_keypoints_pdc(source_keypoints: Sequence[np.ndarray], target_points: np.ndarray) -> np.ndarray:
    """Transfer keypoints as PDC does: average the sources' keypoints in the common frame.

    Parameters
    ----------
    source_keypoints : list over sources of (K, 3) float
        Each source's keypoints carried into the common frame (or onto the target);
        NaN rows where a source lacks that keypoint.
    target_points : (n, 3) float
        The target's points in the same frame.

    Returns
    -------
    (K,) int64
        Index of the target point nearest to each mean keypoint; -1 where no source
        has the keypoint.
    """
    if len(source_keypoints) == 0:
        raise InputError("source_keypoints is empty")
    kps = [as_points(kp, f"source_keypoints[{s}]", allow_nan=True) for s, kp in enumerate(source_keypoints)]
    if len({len(kp) for kp in kps}) != 1:
        raise InputError(f"source_keypoints have different numbers of keypoints: {[len(kp) for kp in kps]}")
    stack = np.stack(kps)                                 # (S, K, 3)
    present = np.all(np.isfinite(stack), axis=2)          # (S, K)
    count = present.sum(axis=0)
    total = np.where(present[..., None], stack, 0.0).sum(axis=0)
    mean = np.full(total.shape, np.nan)
    np.divide(total, count[:, None], out=mean, where=count[:, None] > 0)
    return snap_to_points(target_points, mean)


def pck_keypointnet(target_points: Sequence[np.ndarray], gt_index: Sequence[np.ndarray],
                    pred_index: Sequence[np.ndarray], thresholds=THRESHOLDS, k: int = 20) -> PCKResult:
    """``pck-keypointnet``: PCK of transferred keypoints, geodesic errors on the target cloud.

    Parameters
    ----------
    target_points : list of (n_s, 3) float
        Each target's point cloud (KeypointNet: its 2048-point pcd), any frame: it is
        normalised here (centre at the mean, scale by the largest norm).
    gt_index : list of (K_s,) int
        Ground-truth point index of each keypoint (semantic id order), -1 where the
        target lacks that keypoint (skipped).
    pred_index : list of (K_s,) int
        Point index the transfer put each keypoint on (see :func:`snap_to_points`);
        -1 where it gave none, which counts as a miss.
    thresholds : (L,) float
        PCK thresholds (default 0.00 ... 0.10, step 0.01).
    k : int
        Neighbours of the geodesic graph (KeypointNet: 20).

    Returns
    -------
    PCKResult
        ``curve`` averages the shapes that have at least one ground-truth keypoint.
    """
    same_length(target_points, gt_index, "target_points", "gt_index")
    same_length(gt_index, pred_index, "gt_index", "pred_index")
    thr = np.asarray(thresholds, dtype=np.float64).ravel()
    if thr.size == 0 or not np.all(np.isfinite(thr)):
        raise InputError("thresholds must be a non-empty list of finite numbers")
    shape_pck = np.full((len(gt_index), thr.size), np.nan)
    errors = []
    for s, (pts, gt, pred) in enumerate(zip(target_points, gt_index, pred_index)):
        pts = normalize_cloud(as_points(pts, f"target_points[{s}]"))
        gt = as_labels(gt, f"gt_index[{s}]")
        pred = as_labels(pred, f"pred_index[{s}]")
        if gt.shape != pred.shape:
            raise InputError(f"shape {s}: pred_index has {pred.size} keypoints but gt_index has {gt.size}")
        for name, idx in (("gt_index", gt), ("pred_index", pred)):
            if np.any(idx < -1) or np.any(idx >= len(pts)):
                raise InputError(f"{name}[{s}] has indices outside -1..{len(pts) - 1}")
        err = np.full(gt.size, np.nan)
        valid = gt >= 0
        if np.any(valid):
            geo = geodesic_distances(pts, gt[valid], k=k)     # (V, n)
            p = pred[valid]
            e = np.full(p.size, np.inf)
            e[p >= 0] = geo[np.flatnonzero(p >= 0), p[p >= 0]]
            err[valid] = e
            shape_pck[s] = (e[:, None] < thr[None, :]).mean(axis=0)
        errors.append(err)
    evaluated = ~np.isnan(shape_pck[:, 0])
    if not np.any(evaluated):
        raise InputError("no target shape has a ground-truth keypoint")
    curve = shape_pck[evaluated].mean(axis=0)

    def at(t: float) -> float:
        hit = np.flatnonzero(np.isclose(thr, t, rtol=0, atol=1e-12))
        return float(curve[hit[0]]) if hit.size else float("nan")

    return PCKResult(thr, curve, at(0.01), at(0.02), shape_pck, errors)
