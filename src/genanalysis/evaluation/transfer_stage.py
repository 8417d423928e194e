"""Workspace-level ``label-transfer-pdc``, ``pck-keypointnet`` and ``region-transfer-bsrc`` (DESIGN §9).

Each carries ground truth of source shapes through the Stage III matches
source -> target (``genanalysis.transfer.stage``; missing pairs are matched unless
``transfer.run_missing`` is False) and scores it against the target's own ground
truth. For scale, each entry also holds ``baseline``: the same vote made from the
sources' input points in the common normalised frame, with no correspondence (PDC's
frame, "frame-nn"). Entries carry ``rows`` for a printed table.

- ``label-transfer-pdc``: per category, ``transfer.sources`` (those of the category)
  or :func:`~genanalysis.evaluation.label_transfer.choose_sources` (at most
  ``transfer.num_sources``, leaving a target); labels per input face or point, scored
  on the elements with a ground-truth label; mean of the categories' mIoU.
- ``pck-keypointnet``: ``--gt`` a KeypointNet annotation JSON; a shape takes part when
  its id or key is an annotated ``model_id``. Each source's keypoints (annotated xyz in
  its input frame) are carried to the target and averaged per semantic id
  (:func:`~genanalysis.evaluation.keypoints.transfer_keypoints_pdc`); the ground-truth
  point is the target input point nearest its annotated xyz (its ``point_index`` on a
  KeypointNet pcd); geodesic PCK on the target's input points.
- ``region-transfer-bsrc``: every ordered pair of objects of a category; the source's
  regions (``Shape.extra["regions"]``) read at its samples, carried and voted at the
  target's input points (:func:`~genanalysis.evaluation.region_transfer.transfer_regions_by_points`),
  IoU with the target's own regions.

In label and region transfer, a target element that the target's analysis samples do not
reach (``transfer.frame_fallback`` sample spacings; a thin part the reconstruction lost)
takes the frame vote instead: the carried samples know nothing of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config
from genanalysis.errors import ConfigError, GenAnalysisError, InputError, WorkspaceError
from genanalysis.evaluation.keypoints import pck_keypointnet, snap_to_points, transfer_keypoints_pdc
from genanalysis.evaluation.label_transfer import choose_sources, label_transfer_pdc
from genanalysis.evaluation.region_transfer import region_transfer_bsrc, transfer_regions_by_points
from genanalysis.io.keypointnet import read_annotations
from genanalysis.progress import tqdm
from genanalysis.sdf.normalize import to_frame
from genanalysis.segmentation.stage import read_input_shape
from genanalysis.transfer.carry import uncovered, values_at_samples
from genanalysis.transfer.stage import (carried, carry_keypoints_to, element_points, ensure_matches, frame_vote,
                                        parse_ids, source_sample_labels, vote_target_labels)
from genanalysis.workspace import Workspace


def _inputs(ws: Workspace, want) -> tuple[dict[str, dict], dict[str, Any], dict[str, str]]:
    """Records, input shapes (normalised frame) of the analysed shapes passing ``want(shape)``, failures."""
    records = ws.records_by_id()
    shapes, failed = {}, {}
    for i, rec in tqdm(list(records.items()), desc="inputs"):
        if not ws.analysis(i).exists():
            continue
        try:
            shape = read_input_shape(rec)
        except GenAnalysisError as err:
            failed[i] = str(err)
            continue
        if want(shape):
            shapes[i] = shape
    return records, shapes, failed


def _by_category(records: dict, ids) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for i in sorted(ids):
        out.setdefault(str(records[i].get("category")), []).append(i)
    return out


def _pick_sources(cfg: Config, labels: dict[str, np.ndarray]) -> list[str]:
    """Given sources of this category, else a greedy part cover of at most num_sources, leaving a target."""
    given = [i for i in parse_ids(cfg.transfer.sources) if i in labels]
    if given:
        return given
    n = min(int(cfg.transfer.num_sources), len(labels) - 1)
    if n < 1:
        return []
    try:
        return choose_sources(labels, n)
    except InputError:  # covering every part needs more shapes: take the cover's first n
        return choose_sources(labels, len(labels))[:n]


def _category_means(cfg: Config, per_category: dict[str, dict], rows: list[dict]) -> dict[str, float]:
    """``mean`` and ``baseline``: the categories' mIoU and frame-nn mIoU averaged; appends the table's mean row."""
    mean = float(np.mean([c["miou"] for c in per_category.values()]))
    baseline = float(np.mean([c["baseline"] for c in per_category.values()]))
    rows.append({"category": "mean", "preset": cfg.preset, "mIoU": mean, "frame-nn": baseline})
    return {"mean": mean, "baseline": baseline}


def label_transfer_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``label-transfer-pdc`` on the workspace's labelled, analysed shapes (see the module docstring)."""
    def labelled(shape):
        return shape.labels is not None and np.any(np.asarray(shape.labels) >= 0)

    records, shapes, failed = _inputs(ws, labelled)
    per_category, per_shape, rows = {}, {}, []
    for cat, ids in _by_category(records, shapes).items():
        gt_labels = {i: np.asarray(shapes[i].labels, np.int64) for i in ids}
        sources = _pick_sources(cfg, {i: g[g >= 0] for i, g in gt_labels.items()})
        targets = [i for i in ids if i not in sources]
        if not sources or not targets:
            failed[cat] = f"category {cat}: {len(ids)} labelled shapes, need a source and a target"
            continue
        sample_labels = {s: source_sample_labels(ws, s, shapes[s], gt_labels[s]) for s in sources}
        source_elements = {s: (element_points(shapes[s]), gt_labels[s]) for s in sources}
        failed_pairs = ensure_matches(ws, cfg, [(s, t) for t in targets for s in sources])
        gts, preds, base, done = [], [], [], []
        for t in tqdm(targets, desc=f"label transfer {cat}"):
            try:
                pred, _ = vote_target_labels(ws, cfg, t, shapes[t], sample_labels, failed_pairs, source_elements)
            except GenAnalysisError as err:
                failed[t] = str(err)
                continue
            keep = gt_labels[t] >= 0
            frame = frame_vote(cfg, [source_elements[s] for s in sources], element_points(shapes[t]))
            gts.append(gt_labels[t][keep])
            preds.append(pred[keep])
            base.append(frame[keep])
            done.append(t)
        if not done:
            continue
        res, ref = label_transfer_pdc(gts, preds), label_transfer_pdc(gts, base)
        per_shape.update({t: float(m) for t, m in zip(done, res.shape_miou)})
        per_category[cat] = {"miou": res.miou, "baseline": ref.miou, "sources": sources, "targets": done,
                             "parts": res.parts.tolist()}
        rows.append({"category": cat, "preset": cfg.preset, "sources": len(sources), "targets": len(done),
                     "mIoU": res.miou, "frame-nn": ref.miou})
    if not per_category:
        raise WorkspaceError("no category has a source and a target with labels and analyses for label-transfer-pdc "
                             f"({next(iter(failed.values()), 'no labelled shape')})", ws.analysis_dir)
    return {"protocol": "label-transfer-pdc", **_category_means(cfg, per_category, rows), "per_category": per_category,
            "per_shape": per_shape, "failed": failed, "rows": rows, "k": cfg.transfer.k, "tau": cfg.transfer.tau}


def _annotations(gt: Any) -> dict[str, dict]:
    if gt is None:
        raise ConfigError("pck-keypointnet needs --gt: a KeypointNet annotation JSON (annotations/<category>.json)")
    return {str(a["model_id"]): a for a in read_annotations(Path(gt))}


def _keypoints_of(entry: dict, path: Any) -> dict[int, np.ndarray]:
    """semantic id -> annotated xyz (3,) of one annotation entry."""
    out = {}
    for kp in entry["keypoints"]:
        try:
            out[int(kp["semantic_id"])] = np.asarray(kp["xyz"], np.float64).reshape(3)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"model {entry['model_id']}: keypoints need semantic_id and xyz", path) from None
    return out


def pck_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``pck-keypointnet`` of keypoints carried between the workspace's annotated shapes."""
    anns = _annotations(gt)
    records, shapes, failed = _inputs(ws, lambda s: True)

    def model_of(i):
        for name in (i, str(records[i].get("key") or "")):
            if name in anns:
                return name
        return None

    kps = {i: _keypoints_of(anns[model_of(i)], gt) for i in shapes if model_of(i) is not None}
    if len(kps) < 2:
        raise WorkspaceError(f"{len(kps)} analysed shape(s) have annotations in {gt}; need a source and a target",
                             ws.shapes_json)
    ids = sorted(kps)
    given = [i for i in parse_ids(cfg.transfer.sources) if i in kps]
    if given:
        sources = given
    else:
        sem = {i: np.array(sorted(kps[i]), np.int64) for i in ids}
        n = min(int(cfg.transfer.num_sources), len(ids) - 1)
        try:
            sources = choose_sources(sem, n)
        except InputError:
            sources = choose_sources(sem, len(ids))[:n]
    targets = [i for i in ids if i not in sources]
    semantic = sorted(set().union(*(kps[i] for i in ids)))
    failed_pairs = ensure_matches(ws, cfg, [(s, t) for t in targets for s in sources])
    clouds, gt_index, pred_index, done, conf = [], [], [], [], []
    for t in tqdm(targets, desc="keypoints"):
        carried_kps = []
        for s in sources:
            if (s, t) in failed_pairs:
                continue
            try:
                xyz = to_frame(records[s], np.stack([kps[s][k] for k in sorted(kps[s])]))
                moved = carry_keypoints_to(ws, s, t, xyz)
            except GenAnalysisError as err:
                failed[f"{s}:{t}"] = str(err)
                continue
            row = np.full((len(semantic), 3), np.nan)
            row[np.searchsorted(semantic, sorted(kps[s]))] = moved.points
            carried_kps.append(row)
            conf.append(float(np.mean(moved.confidence)))
        if not carried_kps:
            failed[t] = next((failed_pairs[(s, t)] for s in sources if (s, t) in failed_pairs), "no usable source")
            continue
        shape = shapes[t]
        pred = transfer_keypoints_pdc(carried_kps, shape.points)
        true_xyz = np.full((len(semantic), 3), np.nan)
        true_xyz[np.searchsorted(semantic, sorted(kps[t]))] = to_frame(
            records[t], np.stack([kps[t][k] for k in sorted(kps[t])]))
        clouds.append(shape.points)
        gt_index.append(snap_to_points(shape.points, true_xyz))
        pred_index.append(pred)
        done.append(t)
    if not done:
        raise WorkspaceError(f"no target could be evaluated ({next(iter(failed.values()), '')})", ws.matches_dir)
    res = pck_keypointnet(clouds, gt_index, pred_index)
    rows = [{"preset": cfg.preset, "sources": len(sources), "targets": len(done), "PCK@0.01": res.pck_01,
             "PCK@0.02": res.pck_02}]
    return {"protocol": "pck-keypointnet", "pck_01": res.pck_01, "pck_02": res.pck_02, "mean": res.pck_02,
            "thresholds": res.thresholds.tolist(), "curve": res.curve.tolist(),
            "per_shape": {t: float(p[2]) for t, p in zip(done, res.shape_pck) if len(p) > 2},
            "sources": sources, "semantic_ids": semantic, "mean_confidence": float(np.mean(conf)),
            "failed": failed, "rows": rows, "cloud": "target input points"}


def region_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``region-transfer-bsrc`` over every ordered pair of analysed objects of each category."""
    records, shapes, failed = _inputs(ws, lambda s: "regions" in s.extra)
    tc = cfg.transfer
    per_category, per_pair, rows = {}, {}, []
    for cat, ids in _by_category(records, shapes).items():
        pairs = [(a, b) for a in ids for b in ids if a != b]
        if not pairs:
            failed[cat] = f"category {cat}: one object only"
            continue
        names = {i: list(shapes[i].extra.get("region_names") or []) for i in ids}
        failed_pairs = ensure_matches(ws, cfg, pairs)
        preds, gts, base, done = [], [], [], []
        for a, b in tqdm(pairs, desc=f"regions {cat}"):
            if (a, b) in failed_pairs:
                failed[f"{a}:{b}"] = failed_pairs[(a, b)]
                continue
            if names[a] != names[b]:
                failed[f"{a}:{b}"] = f"{records[a].get('source_path')}: regions {names[a]} differ from {names[b]}"
                continue
            try:
                c = carried(ws, a, b, match=cfg.match)
                samples = np.asarray(read_analysis(ws, a)["points"], np.float64)
                src = values_at_samples(shapes[a].points, None, shapes[a].extra["regions"], samples, "points")
                pred = transfer_regions_by_points(src, c.points, shapes[b].points, c.weight, tc.k, tc.tau)
                # where b's samples never reach its points, the frame vote (below)
                far = (uncovered(shapes[b].points, read_analysis(ws, b)["points"], tc.frame_fallback)
                       if tc.frame_fallback > 0 else np.zeros(len(shapes[b].points), bool))
            except GenAnalysisError as err:
                failed[f"{a}:{b}"] = str(err)
                continue
            frame = transfer_regions_by_points(shapes[a].extra["regions"], shapes[a].points, shapes[b].points,
                                               None, tc.k, tc.tau)
            pred = np.where(far[:, None], frame, pred)  # (P, 8) region memberships
            preds.append(pred)
            base.append(frame)
            gts.append(shapes[b].extra["regions"])
            done.append(f"{a}:{b}")
        if not done:
            continue
        res, ref = region_transfer_bsrc(preds, gts), region_transfer_bsrc(base, gts)
        per_pair.update({p: float(m) for p, m in zip(done, res.pair_miou)})
        per_category[cat] = {"miou": res.miou, "baseline": ref.miou, "objects": ids, "pairs": done,
                             "region_iou": dict(zip(names[ids[0]], res.region_iou.mean(axis=0).tolist()))}
        rows.append({"category": cat, "preset": cfg.preset, "objects": len(ids), "pairs": len(done),
                     "mIoU": res.miou, "frame-nn": ref.miou})
    if not per_category:
        raise WorkspaceError("no pair of analysed objects with regions could be evaluated for region-transfer-bsrc "
                             f"({next(iter(failed.values()), 'no shape with regions')})", ws.analysis_dir)
    return {"protocol": "region-transfer-bsrc", **_category_means(cfg, per_category, rows),
            "per_category": per_category, "per_pair": per_pair, "failed": failed, "rows": rows}
