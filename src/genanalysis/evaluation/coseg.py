"""Unsupervised co-segmentation scores: ``coseg-vote`` and ``coseg-daenet`` (DESIGN §9).

The protocol of DAE-Net's ``model.py::iou``: within one category, every predicted
label is mapped to the ground-truth part it overlaps most, counted over all evaluated
shapes (majority vote); ``coseg-daenet`` then tries, for each predicted label in turn,
every other part and keeps a reassignment when the category mIoU rises. Per shape the
IoU of every part of the category is taken, a part absent from both the prediction and
the ground truth scoring 1; the shape's mIoU is the mean over parts, the category's the
mean over its shapes. The same mapping also gives the per-element labelling accuracy
that COSEG papers report (optionally area-weighted for faces).

Everything is computed from per-shape confusion matrices, so trying one reassignment
costs O(shapes x labels x parts), not a pass over the points.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.checks import as_weights, index_in, label_pairs, part_list


class CosegResult(NamedTuple):
    """Scores of one category under one label mapping.

    Attributes
    ----------
    miou : float
        Category mIoU in [0, 1]: mean over shapes of the shape mIoU.
    shape_miou : (S,) float64
        Mean over the category's parts of the part IoU, per shape.
    part_iou : (S, K) float64
        IoU of each part (columns in the order of ``parts``) on each shape.
    accuracy : float
        Mean over shapes of the fraction of elements (area-weighted when areas are
        given) whose mapped label equals the ground truth.
    shape_accuracy : (S,) float64
    mapping : dict[int, int]
        Predicted label -> ground-truth part.
    parts : (K,) int64
        The category's ground-truth parts.
    """

    miou: float
    shape_miou: np.ndarray
    part_iou: np.ndarray
    accuracy: float
    shape_accuracy: np.ndarray
    mapping: dict
    parts: np.ndarray


class _Confusion(NamedTuple):
    counts: np.ndarray      # (S, P, K) element counts, predicted code x part index
    weighted: np.ndarray    # (S, P, K) area-weighted counts (= counts without areas)
    pred_labels: np.ndarray  # (P,) predicted label of each code
    parts: np.ndarray       # (K,)


def _confusion(pred: Sequence, gt: Sequence, parts, areas: Sequence | None) -> _Confusion:
    """Validate the inputs and build the per-shape confusion matrices."""
    pairs = label_pairs(pred, gt, "pred", "gt")
    parts = part_list(parts)
    if areas is not None and len(areas) != len(gt):
        raise InputError(f"areas has {len(areas)} shapes but gt has {len(gt)}")
    preds, gts, ws = [], [], []
    for s, (p, g) in enumerate(pairs):
        preds.append(p)
        gts.append(index_in(g, parts, f"gt[{s}]"))
        ws.append(None if areas is None else as_weights(areas[s], g.size, f"areas[{s}]"))
    pred_labels, codes = np.unique(np.concatenate(preds), return_inverse=True)
    n_p, n_k = len(pred_labels), len(parts)
    counts = np.zeros((len(preds), n_p, n_k))
    weighted = counts if areas is None else np.zeros_like(counts)
    start = 0
    for s, (g, w) in enumerate(zip(gts, ws)):
        c = codes[start:start + g.size]
        start += g.size
        flat = c * n_k + g
        counts[s] = np.bincount(flat, minlength=n_p * n_k).reshape(n_p, n_k)
        if w is not None:
            weighted[s] = np.bincount(flat, weights=w, minlength=n_p * n_k).reshape(n_p, n_k)
            if weighted[s].sum() <= 0:
                raise InputError(f"areas[{s}] sums to zero")
    return _Confusion(counts, weighted, pred_labels, parts)


def _part_iou(counts: np.ndarray, mapping: np.ndarray) -> np.ndarray:
    """(S, K) IoU of every part under ``mapping`` (code -> part index); absent in both -> 1."""
    n_k = counts.shape[2]
    onehot = np.eye(n_k)[mapping]                        # (P, K)
    mapped = np.einsum("pa,spb->sab", onehot, counts)    # (S, K pred, K gt)
    inter = np.einsum("saa->sa", mapped)
    union = mapped.sum(axis=2) + mapped.sum(axis=1) - inter
    iou = np.ones_like(inter)
    np.divide(inter, union, out=iou, where=union > 0)
    return iou


def _accuracy(weighted: np.ndarray, mapping: np.ndarray) -> np.ndarray:
    """(S,) fraction of (weighted) elements whose mapped label is right."""
    n_p = weighted.shape[1]
    correct = weighted[:, np.arange(n_p), mapping].sum(axis=1)
    return correct / weighted.sum(axis=(1, 2))


def _result(conf: _Confusion, mapping: np.ndarray) -> CosegResult:
    part_iou = _part_iou(conf.counts, mapping)
    shape_miou = part_iou.mean(axis=1)
    shape_acc = _accuracy(conf.weighted, mapping)
    return CosegResult(
        miou=float(shape_miou.mean()),
        shape_miou=shape_miou,
        part_iou=part_iou,
        accuracy=float(shape_acc.mean()),
        shape_accuracy=shape_acc,
        mapping={int(a): int(conf.parts[b]) for a, b in zip(conf.pred_labels, mapping)},
        parts=conf.parts,
    )


def _vote(conf: _Confusion) -> np.ndarray:
    """Majority vote over all shapes (ties go to the earlier part in ``parts``)."""
    return np.argmax(conf.counts.sum(axis=0), axis=1)


def coseg_vote(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], parts,
               areas: Sequence[np.ndarray] | None = None) -> CosegResult:
    """``coseg-vote``: co-segmentation mIoU after the majority-vote label mapping.

    Parameters
    ----------
    pred : list of (n_s,) int arrays
        Predicted labels per point (or face, or edge) of each shape of one category;
        any integers, consistent across the shapes.
    gt : list of (n_s,) int arrays
        Ground-truth part of the same elements; every value must be in ``parts``.
    parts : (K,) int array_like
        All ground-truth parts of the category (a part missing from a shape still
        counts there, with IoU 1 when the prediction does not use it either).
    areas : list of (n_s,) float arrays, optional
        Element areas: weight the accuracy (not the IoU, which counts elements).

    Returns
    -------
    CosegResult
    """
    conf = _confusion(pred, gt, parts, areas)
    return _result(conf, _vote(conf))


def coseg_daenet(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], parts,
                 areas: Sequence[np.ndarray] | None = None, decimals: int | None = 1) -> CosegResult:
    """``coseg-daenet``: majority vote, then DAE-Net's greedy single-label reassignment.

    For each predicted label in increasing order, and each other part in the order of
    ``parts``, the label is reassigned to that part; the change is kept when the
    category mIoU (in percent, rounded to ``decimals`` as DAE-Net does; ``None``: exact)
    rises strictly above the best so far, otherwise the label goes back to its best
    part so far. (DAE-Net's loop puts it back to its *vote* part even after an accepted
    change, so the mIoU it prints can belong to no single mapping; here the returned
    scores are always those of the returned mapping.) One pass, as in DAE-Net.

    Parameters
    ----------
    pred, gt, parts, areas
        As in :func:`coseg_vote`.
    decimals : int or None
        Rounding of the percent mIoU used to compare candidates (DAE-Net: 1).

    Returns
    -------
    CosegResult
        Scores under the final mapping; this mapping is tuned on the evaluated shapes.
    """
    conf = _confusion(pred, gt, parts, areas)
    mapping = _vote(conf)

    def score(m: np.ndarray) -> float:
        value = 100.0 * _part_iou(conf.counts, m).mean()
        return value if decimals is None else float(np.round(value, decimals))

    best = score(mapping)
    n_k = len(conf.parts)
    for x in range(len(mapping)):
        kept = mapping[x]
        for y in range(n_k):
            if y == kept:
                continue
            mapping[x] = y
            value = score(mapping)
            if value > best:
                best, kept = value, y
            else:
                mapping[x] = kept
    return _result(conf, mapping)


def category_mean(results: Mapping[str, CosegResult], exclude: Sequence[str] = ()) -> float:
    """Mean of the categories' mIoU (the "Mean" column of the co-segmentation table).

    Parameters
    ----------
    results : dict category -> CosegResult
    exclude : list of str
        Categories left out of the mean (the paper's table: ShapeNetPart without car),
        compared case-insensitively.
    """
    skip = {c.lower() for c in exclude}
    values = [r.miou for c, r in results.items() if c.lower() not in skip]
    if not values:
        raise InputError("no category left to average")
    return float(np.mean(values))
