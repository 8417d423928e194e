"""Few-shot part-label transfer, ``label-transfer-pdc`` (DIF-Net / PDC protocol, DESIGN §9).

A few labelled source shapes per category (5 in the protocol, chosen so that together
they hold every part) give their labels to each target shape through a
correspondence; the score is, per target, the mIoU over the parts present in its
ground truth, averaged over targets.

PDC (``mlvlab/PDC: evaluate/utils_eval.py``) votes in a common frame: the points of
all source shapes are pooled, and each target point takes the 10 nearest of them with
weights softmax(-3 d) (d the Euclidean distance) and the label of highest summed
weight (``genanalysis.transfer.vote.knn_vote_labels``). With our Stage III correspondences the frame is the
target's own: the pooled source points are the sources' samples carried onto the
target, and their match weights may weight the votes. A correspondence given as an
index per target point is voted by :func:`~genanalysis.transfer.vote.index_vote_labels`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from genanalysis.checks import as_labels, label_pairs, part_list
from genanalysis.errors import InputError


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
    pairs = label_pairs(pred_labels, gt_labels, "pred_labels", "gt_labels", item="target")
    fixed = None if parts is None else part_list(parts)
    gts, preds, per_shape_parts = [], [], []
    for p, g in pairs:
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
