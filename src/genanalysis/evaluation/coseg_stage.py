"""Workspace-level ``coseg-vote`` / ``coseg-daenet`` (DESIGN §9): exported labels against the input's labels.

The predicted labels are ``WS/segmentation/input/<id>.npy`` (one per input face for
meshes, per input point for point clouds); the ground truth is the labels the
input reader returns for the same elements: per point for ShapeNetPart, per face
for PSB, COSEG and procedural shapes. MeshCNN's COSEG copy labels edges: its
reader converts them to per-face labels (:func:`genanalysis.io.coseg.edge_to_face_labels`),
and faces without a label (-1) are left out. Shapes are grouped by category; the
entry's ``mean`` is the mean of the categories' mIoU.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from genanalysis.config import Config
from genanalysis.errors import GenAnalysisError, WorkspaceError
from genanalysis.evaluation.coseg import category_mean, coseg_daenet, coseg_vote
from genanalysis.io.dataset import load
from genanalysis.progress import tqdm
from genanalysis.segmentation.stage import record_entry
from genanalysis.workspace import Workspace, load_arrays


def collect_labels(ws: Workspace) -> tuple[dict[str, tuple[list, list]], dict[str, str], str]:
    """Category -> (predicted, true) label arrays of the shapes with both; failures; the element kind."""
    by_cat: dict[str, tuple[list, list]] = {}
    failed: dict[str, str] = {}
    kinds = set()
    for rec in tqdm(ws.read_shapes(), desc="labels"):
        shape_id = str(rec["id"])
        path = ws.segmentation_input_labels(shape_id)
        if not path.exists():
            continue
        try:
            shape = load(record_entry(rec))
        except GenAnalysisError as err:
            failed[shape_id] = str(err)
            continue
        if shape.labels is None:
            continue
        pred = load_arrays(path, "input labels")
        true = np.asarray(shape.labels, np.int64)
        if pred.shape != true.shape:
            failed[shape_id] = f"{path}: {pred.size} predicted labels but the input has {true.size} labelled elements"
            continue
        keep = true >= 0
        kinds.add("face" if shape.faces is not None and len(shape.faces) == true.size else "point")
        preds, gts = by_cat.setdefault(str(rec.get("category")), ([], []))
        preds.append(pred[keep])
        gts.append(true[keep])
    return by_cat, failed, "/".join(sorted(kinds))


def _protocol(ws: Workspace, name: str) -> dict[str, Any]:
    fn = coseg_vote if name == "coseg-vote" else coseg_daenet
    by_cat, failed, kind = collect_labels(ws)
    if not by_cat:
        raise WorkspaceError(f"no shape has both exported part labels and ground-truth labels for {name} "
                             "(run `genanalysis segment` on a labelled source)", ws.segmentation_dir)
    results, per_category = {}, {}
    for cat, (preds, gts) in by_cat.items():
        parts = np.unique(np.concatenate(gts))
        res = fn(preds, gts, parts)
        results[cat] = res
        per_category[cat] = {"miou": res.miou, "accuracy": res.accuracy, "shapes": len(preds),
                             "parts": parts.tolist(), "mapping": {str(k): v for k, v in res.mapping.items()}}
    return {"protocol": name, "mean": category_mean(results), "per_category": per_category, "elements": kind,
            "failed": failed}


def coseg_vote_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``coseg-vote`` of the exported labels (majority-vote mapping per category)."""
    return _protocol(ws, "coseg-vote")


def coseg_daenet_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``coseg-daenet`` of the exported labels (vote + DAE-Net's greedy reassignment)."""
    return _protocol(ws, "coseg-daenet")
