"""Time the evaluation protocols of DESIGN §9 at benchmark sizes, on synthetic inputs.

    python bench/eval_protocols.py [--shapes 704]

Sizes: ShapeNetPart chair test set (704 shapes, ~2700 points, 4 parts, 12 predicted
labels) for coseg; 5 pooled sources x 2048 points onto 2048-point targets for
label-transfer-pdc; 200 KeypointNet-like 2048-point clouds with 10 keypoints for
pck-keypointnet; 90 BSRC pairs of 8192 points and 8 regions for region transfer.
Prints seconds per protocol; also the vectorised coseg-vote against DAE-Net's loops.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from genanalysis.evaluation.coseg import coseg_daenet, coseg_vote
from genanalysis.evaluation.keypoints import pck_keypointnet
from genanalysis.evaluation.label_transfer import label_transfer_pdc
from genanalysis.transfer.vote import knn_vote_labels
from genanalysis.evaluation.region_transfer import region_transfer_bsrc, transfer_regions_by_points
from genanalysis.evaluation.table import format_table


def _dae_loops(pred, gt, n_parts, n_branch):
    """DAE-Net's vote + per-shape IoU loops (reference timing)."""
    poll = np.zeros((n_branch, n_parts), np.int64)
    for p, g in zip(pred, gt):
        for i in range(n_branch):
            for j in range(n_parts):
                poll[i, j] += np.sum((p == i) & (g == j))
    mapping = np.argmax(poll, 1)
    out = []
    for p, g in zip(pred, gt):
        lab = mapping[p]
        ious = [1.0 if not np.any(g == i) and not np.any(lab == i)
                else np.sum((g == i) & (lab == i)) / np.sum((g == i) | (lab == i)) for i in range(n_parts)]
        out.append(np.mean(ious))
    return float(np.mean(out))


def _cloud(rng, n):
    """A noisy box surface-ish cloud (points near the faces of a unit box)."""
    pts = rng.random((n, 3)) - 0.5
    axis = rng.integers(0, 3, n)
    pts[np.arange(n), axis] = np.sign(pts[np.arange(n), axis]) * 0.5
    return pts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=int, default=704)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rows = []

    # coseg: 4 GT parts, 12 predicted labels (3 per part), 20 % noise
    gt = [rng.integers(0, 4, size=rng.integers(2500, 2900)) for _ in range(args.shapes)]
    pred = []
    for g in gt:
        p = 3 * g + rng.integers(0, 3, g.size)
        noise = rng.random(g.size) < 0.2
        p[noise] = rng.integers(0, 12, noise.sum())
        pred.append(p)
    t = time.perf_counter()
    vote = coseg_vote(pred, gt, parts=range(4))
    rows.append({"protocol": "coseg-vote", "size": f"{args.shapes} shapes", "seconds": time.perf_counter() - t,
                 "score": vote.miou})
    t = time.perf_counter()
    dae = coseg_daenet(pred, gt, parts=range(4))
    rows.append({"protocol": "coseg-daenet", "size": f"{args.shapes} shapes", "seconds": time.perf_counter() - t,
                 "score": dae.miou})
    n_ref = min(args.shapes, 100)
    t = time.perf_counter()
    ref = _dae_loops(pred[:n_ref], gt[:n_ref], 4, 12)
    rows.append({"protocol": "DAE-Net loops (vote)", "size": f"{n_ref} shapes", "seconds": time.perf_counter() - t,
                 "score": ref})
    t = time.perf_counter()
    mine = coseg_vote(pred[:n_ref], gt[:n_ref], parts=range(4)).miou
    rows.append({"protocol": "coseg-vote", "size": f"{n_ref} shapes", "seconds": time.perf_counter() - t,
                 "score": mine})

    # label transfer: 5 pooled sources of 2048 points, 200 targets of 2048 points
    n_t = 200
    src = np.vstack([_cloud(rng, 2048) for _ in range(5)])
    src_lab = (src[:, 2] > 0.2).astype(int) + 2 * (src[:, 0] > 0.3)
    tgts = [_cloud(rng, 2048) for _ in range(n_t)]
    t = time.perf_counter()
    preds = [knn_vote_labels(q, src, src_lab) for q in tgts]
    gts = [(q[:, 2] > 0.2).astype(int) + 2 * (q[:, 0] > 0.3) for q in tgts]
    res = label_transfer_pdc(gts, preds)
    rows.append({"protocol": "label-transfer-pdc", "size": f"{n_t} targets", "seconds": time.perf_counter() - t,
                 "score": res.miou})

    # PCK: 200 clouds of 2048 points, 10 keypoints, predictions a few points off
    clouds = [_cloud(rng, 2048) for _ in range(200)]
    gt_kp = [rng.choice(2048, 10, replace=False) for _ in clouds]
    pred_kp = []
    for c, g in zip(clouds, gt_kp):
        d = np.linalg.norm(c[:, None] - c[None, g], axis=2)
        pred_kp.append(np.argsort(d, axis=0)[rng.integers(0, 30), np.arange(10)])
    t = time.perf_counter()
    pck = pck_keypointnet(clouds, gt_kp, pred_kp)
    rows.append({"protocol": "pck-keypointnet", "size": "200 shapes", "seconds": time.perf_counter() - t,
                 "score": pck.pck_02})

    # region transfer: 90 pairs, 8192 points, 8 regions, carried samples = jittered target points
    pairs_pred, pairs_gt = [], []
    t = time.perf_counter()
    base = _cloud(rng, 8192)
    regions = np.stack([np.linalg.norm(base - base[i], axis=1) < 0.25 for i in range(8)], axis=1)
    for _ in range(90):
        carried = base + rng.normal(0, 0.01, base.shape)
        pairs_pred.append(transfer_regions_by_points(regions, carried, base))
        pairs_gt.append(regions)
    reg = region_transfer_bsrc(pairs_pred, pairs_gt)
    rows.append({"protocol": "region-transfer-bsrc", "size": "90 pairs", "seconds": time.perf_counter() - t,
                 "score": reg.miou})

    print(format_table(rows, floatfmt={"seconds": ".3f", "score": ".4f"}))


if __name__ == "__main__":
    main()
