"""Surface-region transfer, ``region-transfer-bsrc`` (BSRC benchmark, DESIGN §9).

BSRC gives, per category, objects with the same hand-cropped regions (region r of one
object corresponds to region r of every other). A region of a source object is
carried to a target object through a correspondence and compared, by IoU over the
target's points, with the target's own region r; the score is the mean over regions,
then over (ordered) object pairs.

Regions are boolean memberships over an object's points, (n, R) as the BSRC reader
returns them (``Shape.extra["regions"]``); regions may overlap, so each is transferred
on its own. Two forms of correspondence are supported:

- for each target point, the index of its corresponding source point
  (:func:`transfer_regions_by_index`);
- for each source sample, a point on the target (Stage III's final points, or the
  target point at its nearest-target index) and a weight: each target point then takes
  a softmax(-tau d) vote of its k nearest carried samples, as in PDC's label transfer
  (:func:`transfer_regions_by_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.checks import as_labels, as_points
from genanalysis.transfer.vote import softmax_knn


class RegionTransferResult(NamedTuple):
    """Region IoUs over the evaluated object pairs.

    Attributes
    ----------
    miou : float
        Mean over pairs of the pair's mean region IoU, in [0, 1].
    pair_miou : (P,) float64
    region_iou : (P, R) float64
        IoU of each region on each pair (a region empty in both prediction and ground
        truth scores 1).
    """

    miou: float
    pair_miou: np.ndarray
    region_iou: np.ndarray


def _as_masks(values, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.dtype.kind not in "bui":
        raise InputError(f"{name} must be an (n, R) boolean membership, got shape {arr.shape}, dtype {arr.dtype}")
    if arr.dtype.kind != "b":
        if np.any((arr != 0) & (arr != 1)):
            raise InputError(f"{name} must hold only 0/1 or booleans")
        arr = arr.astype(bool)
    if n is not None and len(arr) != n:
        raise InputError(f"{name} has {len(arr)} points, expected {n}")
    return arr


def region_iou(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """IoU of each region of one object.

    Parameters
    ----------
    pred, gt : (n, R) bool
        Predicted and ground-truth membership of the object's points.

    Returns
    -------
    (R,) float64
        |pred & gt| / |pred | gt|, 1 where both are empty.
    """
    gt = _as_masks(gt, "gt")
    pred = _as_masks(pred, "pred", len(gt))
    if pred.shape[1] != gt.shape[1]:
        raise InputError(f"pred has {pred.shape[1]} regions but gt has {gt.shape[1]}")
    inter = np.sum(pred & gt, axis=0).astype(np.float64)
    union = np.sum(pred | gt, axis=0).astype(np.float64)
    out = np.ones_like(inter)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def transfer_regions_by_index(source_regions: np.ndarray, target_to_source: np.ndarray) -> np.ndarray:
    """Carry regions to the target through an index per target point.

    Parameters
    ----------
    source_regions : (n_s, R) bool
    target_to_source : (n_t,) int
        Corresponding source point of each target point, -1 where there is none
        (such a point is in no region).

    Returns
    -------
    (n_t, R) bool
    """
    src = _as_masks(source_regions, "source_regions")
    idx = as_labels(target_to_source, "target_to_source")
    if np.any(idx < -1) or np.any(idx >= len(src)):
        raise InputError(f"target_to_source has indices outside -1..{len(src) - 1}")
    out = src[np.maximum(idx, 0)]
    out[idx < 0] = False
    return out


def transfer_regions_by_points(source_regions: np.ndarray, carried_points: np.ndarray, target_points: np.ndarray,
                               weights: np.ndarray | None = None, k: int = 10, tau: float = 3.0) -> np.ndarray:
    """Carry regions to the target through source samples placed on it (Stage III's form).

    Each target point takes its k nearest carried samples with weights
    softmax(-tau d) (times ``weights``) and is in region r when the samples inside r
    weigh strictly more than those outside.

    Parameters
    ----------
    source_regions : (n_s, R) bool
        Membership of each source sample.
    carried_points : (n_s, 3) float
        Each source sample's point on the target (for a nearest-target-index output,
        pass ``target_points[index]``).
    target_points : (n_t, 3) float
    weights : (n_s,) float, optional
        Confidence of each sample's correspondence.
    k, tau
        As in PDC's vote (10, 3).

    Returns
    -------
    (n_t, R) bool
    """
    carried = as_points(carried_points, "carried_points")
    src = _as_masks(source_regions, "source_regions", len(carried))
    idx, w = softmax_knn(target_points, carried, k, tau, weights)
    inside = np.einsum("nk,nkr->nr", w, src[idx].astype(np.float64))
    return inside > w.sum(axis=1, keepdims=True) - inside


def region_transfer_bsrc(pred_regions: Sequence[np.ndarray], gt_regions: Sequence[np.ndarray]) -> RegionTransferResult:
    """``region-transfer-bsrc``: mean region IoU over object pairs.

    Parameters
    ----------
    pred_regions : list over pairs of (n_t, R) bool
        The source's regions carried onto the pair's target.
    gt_regions : list over pairs of (n_t, R) bool
        The target's own regions, in the same region order.

    Returns
    -------
    RegionTransferResult
    """
    if len(pred_regions) != len(gt_regions) or len(gt_regions) == 0:
        raise InputError(f"pred_regions has {len(pred_regions)} pairs but gt_regions has {len(gt_regions)}; "
                         "need the same non-zero number")
    ious = []
    for p, (pred, gt) in enumerate(zip(pred_regions, gt_regions)):
        try:
            ious.append(region_iou(pred, gt))
        except InputError as err:
            raise InputError(f"pair {p}: {err.problem}") from None
    if len({len(i) for i in ious}) != 1:
        raise InputError(f"pairs have different numbers of regions: {[len(i) for i in ious]}")
    region = np.stack(ious)
    pair = region.mean(axis=1)
    return RegionTransferResult(float(pair.mean()), pair, region)
