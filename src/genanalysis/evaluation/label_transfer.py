"""Few-shot part-label transfer, ``label-transfer-pdc`` (DIF-Net / PDC protocol, DESIGN §9).

A few labelled source shapes per category (5 in the protocol, chosen so that together
they hold every part) give their labels to each target shape through a
correspondence; the score is, per target, the mIoU over the parts present in its
ground truth, averaged over targets.

PDC (``mlvlab/PDC: evaluate/utils_eval.py``) votes in a common frame: the points of
all source shapes are pooled, and each target point takes the 10 nearest of them with
weights softmax(-3 d) (d the Euclidean distance) and the label of highest summed
weight (:func:`knn_vote_labels`). With our Stage III correspondences the frame is the
target's own: the pooled source points are the sources' samples carried onto the
target, and their match weights may weight the votes. A correspondence given as an
index per target point is voted by :func:`index_vote_labels`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.errors import InputError
from genanalysis.evaluation._checks import as_labels, as_points, as_weights, part_list, same_length


class LabelTransferResult(NamedTuple):
    """Scores of transferred labels on the target shapes of one category.

    Attributes
    ----------
    miou : float
        Mean over targets of the per-target mIoU, in [0, 1].
    shape_miou : (T,) float64
    part_iou : (T, K) float64
        IoU of each part of ``parts`` on each target; NaN where the part was not
        evaluated on that target (absent from its ground truth).
    parts : (K,) int64
        Every part evaluated on some target, sorted.
    """

    miou: float
    shape_miou: np.ndarray
    part_iou: np.ndarray
    parts: np.ndarray


def softmax_knn(query_points: np.ndarray, source_points: np.ndarray, k: int = 10, tau: float = 3.0,
                source_weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest source points of each query point and their vote weights softmax(-tau d).

    Parameters
    ----------
    query_points : (n, 3) float
    source_points : (m, 3) float
    k : int
        Neighbours (at most m are used).
    tau : float
        Softmax temperature on Euclidean distances.
    source_weights : (m,) float, optional
        Multiplies each neighbour's softmax weight (the rows then need not sum to 1).

    Returns
    -------
    index : (n, k') int64
        Neighbour indices into ``source_points``, nearest first (k' = min(k, m)).
    weight : (n, k') float64
    """
    query = as_points(query_points, "query_points")
    src = as_points(source_points, "source_points")
    if len(src) == 0:
        raise InputError("source_points is empty: nothing to vote with")
    if int(k) < 1 or not tau >= 0:
        raise InputError(f"need k >= 1 and tau >= 0, got k={k}, tau={tau}")
    w_src = None if source_weights is None else as_weights(source_weights, len(src), "source_weights")
    k = min(int(k), len(src))
    dist, idx = cKDTree(src).query(query, k=k)
    dist, idx = dist.reshape(len(query), k), idx.reshape(len(query), k).astype(np.int64)
    # softmax(-tau d) over the k neighbours, shifted by the nearest distance for stability
    w = np.exp(-tau * (dist - dist[:, :1]))
    w /= w.sum(axis=1, keepdims=True)
    if w_src is not None:
        w = w * w_src[idx]
    return idx, w


def knn_vote_labels(query_points: np.ndarray, source_points: np.ndarray, source_labels: np.ndarray,
                    k: int = 10, tau: float = 3.0, source_weights: np.ndarray | None = None) -> np.ndarray:
    """Label each query point by a softmax(-tau d) vote of its k nearest source points (PDC).

    Parameters
    ----------
    query_points : (n, 3) float
        Target points in the common frame.
    source_points : (m, 3) float
        Pooled source points in the same frame.
    source_labels : (m,) int
        Label of each source point.
    k : int
        Neighbours voting (PDC: 10); at most m are used.
    tau : float
        Softmax temperature on distances (PDC: 3, distances in the frame's units).
    source_weights : (m,) float, optional
        Extra weight of each source point's vote (e.g. Stage III match weights).

    Returns
    -------
    (n,) int64
        The label of highest summed weight; ties go to the smaller label.
    """
    labels = as_labels(source_labels, "source_labels")
    n_src = len(as_points(source_points, "source_points"))
    if labels.size != n_src:
        raise InputError(f"source_labels has {labels.size} entries but source_points has {n_src}")
    idx, w = softmax_knn(query_points, source_points, k, tau, source_weights)
    classes, codes = np.unique(labels, return_inverse=True)
    n, k = idx.shape
    scores = np.zeros((n, len(classes)))
    np.add.at(scores, (np.repeat(np.arange(n), k), codes[idx].ravel()), w.ravel())
    return classes[np.argmax(scores, axis=1)]


def index_vote_labels(source_index: Sequence[np.ndarray], source_labels: Sequence[np.ndarray],
                      weights: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Label target points by a weighted vote of their corresponding points on each source.

    Parameters
    ----------
    source_index : list over sources of (n,) int
        For each target point, the index of its corresponding point on that source,
        or -1 where it has none.
    source_labels : list over sources of (m_s,) int
    weights : list over sources of (n,) float, optional
        Weight of each vote (default 1).

    Returns
    -------
    (n,) int64
        The label of highest summed weight (ties: the smaller label); -1 where no
        source gave a vote of positive weight.
    """
    if len(source_index) != len(source_labels) or len(source_index) == 0:
        raise InputError(f"source_index has {len(source_index)} sources but source_labels "
                         f"has {len(source_labels)}; need the same non-zero number")
    if weights is not None and len(weights) != len(source_index):
        raise InputError(f"weights has {len(weights)} sources but source_index has {len(source_index)}")
    labs = [as_labels(lab, f"source_labels[{s}]") for s, lab in enumerate(source_labels)]
    classes = np.unique(np.concatenate(labs))
    if classes.size == 0:
        raise InputError("source_labels are all empty: nothing to vote with")
    n = None
    scores = None
    for s, (ind, lab) in enumerate(zip(source_index, labs)):
        ind = as_labels(ind, f"source_index[{s}]")
        if n is None:
            n = ind.size
            scores = np.zeros((n, len(classes)))
        elif ind.size != n:
            raise InputError(f"source_index[{s}] has {ind.size} entries but source_index[0] has {n}")
        if np.any(ind >= lab.size) or np.any(ind < -1):
            raise InputError(f"source_index[{s}] has indices outside -1..{lab.size - 1}")
        w = np.ones(n) if weights is None else as_weights(weights[s], n, f"weights[{s}]")
        ok = ind >= 0
        codes = np.searchsorted(classes, lab[ind[ok]])
        np.add.at(scores, (np.flatnonzero(ok), codes), w[ok])
    out = classes[np.argmax(scores, axis=1)]
    out[scores.max(axis=1) <= 0] = -1
    return out


def label_transfer_pdc(gt_labels: Sequence[np.ndarray], pred_labels: Sequence[np.ndarray],
                       parts=None) -> LabelTransferResult:
    """``label-transfer-pdc``: per-target mIoU over its ground-truth parts, mean over targets.

    Parameters
    ----------
    gt_labels : list of (n_t,) int
        Ground-truth part of every point of each target shape.
    pred_labels : list of (n_t,) int
        Transferred labels (any value not a part, e.g. -1, is simply wrong).
    parts : (K,) int array_like, optional
        Evaluate these parts on every target instead of those present in its ground
        truth (PDC does so for tables, with parts 47 and 48); a listed part absent from
        both scores 0, as in PDC (IoU = I / (U + 1e-10)).

    Returns
    -------
    LabelTransferResult
    """
    same_length(gt_labels, pred_labels, "gt_labels", "pred_labels")
    fixed = None if parts is None else part_list(parts)
    gts, preds, per_shape_parts = [], [], []
    for t, (g, p) in enumerate(zip(gt_labels, pred_labels)):
        g = as_labels(g, f"gt_labels[{t}]")
        p = as_labels(p, f"pred_labels[{t}]")
        if g.shape != p.shape:
            raise InputError(f"target {t}: pred_labels has {p.size} labels but gt_labels has {g.size}")
        if g.size == 0:
            raise InputError(f"target {t}: no labelled points")
        gts.append(g)
        preds.append(p)
        per_shape_parts.append(np.unique(g) if fixed is None else fixed)
    all_parts = np.unique(np.concatenate(per_shape_parts))
    part_iou = np.full((len(gts), len(all_parts)), np.nan)
    shape_miou = np.empty(len(gts))
    for t, (g, p, present) in enumerate(zip(gts, preds, per_shape_parts)):
        gm = g[:, None] == present[None, :]
        pm = p[:, None] == present[None, :]
        inter = np.sum(gm & pm, axis=0)
        union = np.sum(gm | pm, axis=0)
        iou = inter / (union + 1e-10)
        part_iou[t, np.searchsorted(all_parts, present)] = iou
        shape_miou[t] = iou.mean()
    return LabelTransferResult(float(shape_miou.mean()), shape_miou, part_iou, all_parts)


def choose_sources(labels: Mapping[str, np.ndarray], n: int = 5, parts=None) -> list[str]:
    """Pick ``n`` source shapes that together hold every part (deterministic greedy cover).

    Shapes are considered in sorted id order (DIF-Net's and PDC's source lists are early
    ids in that order). Repeatedly the shape adding the most parts not yet covered is
    taken (ties: the earlier id) until all parts are covered; the remaining slots are
    filled with the earliest ids not taken.

    Parameters
    ----------
    labels : dict id -> (n_s,) int
        Ground-truth labels of each candidate shape.
    n : int
        Number of sources (the protocol: 5); fewer when fewer shapes are given.
    parts : (K,) int array_like, optional
        Parts to cover (default: every label of every candidate).

    Returns
    -------
    list of str
        The chosen ids, in the order they were chosen.
    """
    if not labels:
        raise InputError("labels is empty: no candidate source shapes")
    if int(n) < 1:
        raise InputError(f"n must be >= 1, got {n}")
    ids = sorted(labels)
    sets = {i: set(np.unique(as_labels(labels[i], f"labels[{i!r}]")).tolist()) for i in ids}
    need = set().union(*sets.values()) if parts is None else set(part_list(parts).tolist())
    missing = need - set().union(*sets.values())
    if missing:
        raise InputError(f"no candidate shape has part(s) {sorted(missing)}")
    chosen: list[str] = []
    uncovered = set(need)
    while uncovered:
        best = max((i for i in ids if i not in chosen), key=lambda i: (len(sets[i] & uncovered), -ids.index(i)))
        chosen.append(best)
        uncovered -= sets[best]
    if len(chosen) > n:
        raise InputError(f"{len(chosen)} shapes are needed to cover every part {sorted(need)}, more than n={n}")
    chosen += [i for i in ids if i not in chosen][: max(0, n - len(chosen))]
    return chosen
