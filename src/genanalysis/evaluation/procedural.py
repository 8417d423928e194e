"""Workspace-level ``procedural-gt`` (DESIGN §9): matches and part labels against exact ground truth.

For a workspace prepared from procedural shapes (``builtin:<family>`` or a
``make-shapes`` folder), every Stage III match ``WS/matches/<src>__<tgt>.npz`` is
scored against the true correspondence: each source sample (normalised frame) is
taken to the source's input frame, snapped to the closest point of the source's
exact mesh (its face gives the part instance), carried to the target by the part's
local coordinates (:func:`~genanalysis.procedural.true_correspondence`, projected
onto the target instance's visible faces) and normalised in the target's frame.
Scores are those of :func:`~genanalysis.evaluation.procedural_gt.procedural_gt`,
pooled over pairs. Beside each error stands frame-nn's, the baseline that learns nothing: each
source sample matched to the nearest target analysis sample in the normalised frame
(``frame_nn_error``; ``closer_fraction``: how often our point is the closer one;
``worse_than_frame_nn``: the pairs where our mean error is the larger). The exported per-face
part labels are scored against the exact face labels with ``coseg-vote`` and ``coseg-daenet``.
"""

from __future__ import annotations

from typing import Any

import igl
import numpy as np
from scipy.spatial import cKDTree

from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config
from genanalysis.errors import GenAnalysisError, WorkspaceError
from genanalysis.evaluation.coseg import coseg_daenet, coseg_vote
from genanalysis.evaluation.procedural_gt import pool_procedural, procedural_gt
from genanalysis.matching.stage import read_correspondence
from genanalysis.procedural.correspondence import true_correspondence
from genanalysis.procedural.folder import read_procedural
from genanalysis.progress import tqdm
from genanalysis.workspace import Workspace, load_arrays


def procedural_shape(record: dict[str, Any]):
    """The procedural ground truth (``ProceduralShape``) of a shapes.json record of a procedural shape."""
    folder = (record.get("files") or {}).get("folder")
    if record.get("format") != "procedural" or not folder:
        raise WorkspaceError(f"shape {record['id']!r} is not procedural (format {record.get('format')!r}); "
                             "procedural-gt needs a workspace prepared from builtin:<family> or a make-shapes folder")
    return read_procedural(folder, str(record.get("key") or record["id"]))


def _frame(record: dict[str, Any]) -> tuple[np.ndarray, float]:
    return np.asarray(record["center"], np.float64), float(record["scale"])


def true_matches(source_shape, source_record: dict, target_shape, target_record: dict,
                 points: np.ndarray) -> np.ndarray:
    """True match in the target's normalised frame of source samples in the source's normalised frame.

    Parameters
    ----------
    source_shape, target_shape : ProceduralShape (input frames).
    source_record, target_record : shapes.json records (``center``, ``scale``).
    points : (n, 3) float source samples, normalised frame.

    Returns
    -------
    (n, 3) float64, NaN rows where the sample's part is absent on the target.
    """
    c_s, s_s = _frame(source_record)
    c_t, s_t = _frame(target_record)
    x = np.asarray(points, np.float64) / s_s + c_s
    _, face, closest = igl.point_mesh_squared_distance(x, np.asarray(source_shape.vertices, np.float64),
                                                       np.asarray(source_shape.faces, np.int64))
    corr = true_correspondence(source_shape, closest, np.asarray(face, np.int64), target_shape, project=True)
    return (corr.points - c_t) * s_t


def procedural_gt_protocol(ws: Workspace, cfg: Config, gt: Any = None) -> dict[str, Any]:
    """``procedural-gt`` of every match in the workspace, plus co-seg mIoU of the exported face labels."""
    records = ws.records_by_id()
    shapes: dict[str, Any] = {}
    samples: dict[str, np.ndarray] = {}  # analysis samples of each target, for frame-nn

    def shape(i: str):
        if i not in shapes:
            shapes[i] = procedural_shape(records[i])
        return shapes[i]

    for i in records:  # fail early, naming the first non-procedural shape
        if records[i].get("format") != "procedural":
            shape(i)
    pairs = [(a, b) for a in records for b in records if a != b and ws.match(a, b).exists()]
    per_pair, results, baselines, failed = {}, [], [], {}
    for a, b in tqdm(pairs, desc="procedural-gt", disable=not pairs):
        try:
            mt = read_correspondence(ws, a, b, cfg.match)
            true = true_matches(shape(a), records[a], shape(b), records[b], mt["source_points"])
            c_t, s_t = _frame(records[b])
            target = (np.asarray(shape(b).vertices, np.float64) - c_t) * s_t
            res = procedural_gt(mt["target_points"], true, mt["weight"], target)
            if b not in samples:
                samples[b] = np.asarray(read_analysis(ws, b)["points"], np.float64)
            nearest = samples[b][cKDTree(samples[b]).query(mt["source_points"])[1]]
            base = procedural_gt(nearest, true, np.ones(len(nearest)), target)
        except GenAnalysisError as err:
            failed[f"{a}:{b}"] = str(err)
            continue
        results.append(res)
        baselines.append(base)
        per_pair[f"{a}:{b}"] = {"mean_error": res.mean_error, "frame_nn_error": base.mean_error,
                                "confident_shared": res.confident_shared,
                                "confident_absent": res.confident_absent, "n_shared": res.n_shared,
                                "n_absent": res.n_absent}
    entry: dict[str, Any] = {"protocol": "procedural-gt", "frame": "normalised, error / target bounding diagonal",
                             "pairs": len(results), "per_pair": per_pair, "failed": failed}
    if results:
        pooled = pool_procedural(results)
        baseline = pool_procedural(baselines)
        ours, theirs = pooled.errors, baseline.errors
        shared = ~np.isnan(ours)
        entry.update(mean_error=pooled.mean_error, frame_nn_error=baseline.mean_error,
                     closer_fraction=float(np.mean(ours[shared] < theirs[shared])) if shared.any() else None,
                     worse_than_frame_nn=sorted(k for k, v in per_pair.items()
                                                if v["mean_error"] > v["frame_nn_error"]),
                     confident_shared=pooled.confident_shared, confident_absent=pooled.confident_absent,
                     n_shared=pooled.n_shared, n_absent=pooled.n_absent)
    # co-segmentation of the exported per-face labels against the exact face labels
    by_cat: dict[str, tuple[list, list]] = {}
    for i, rec in records.items():
        path = ws.segmentation_input_labels(i)
        if not path.exists():
            continue
        pred = load_arrays(path, "input labels")
        true = np.asarray(shape(i).face_labels, np.int64)
        if pred.shape != true.shape:
            failed[i] = f"{path}: {pred.size} labels for {true.size} faces"
            continue
        preds, gts = by_cat.setdefault(str(rec.get("category")), ([], []))
        preds.append(pred)
        gts.append(true)
    coseg: dict[str, Any] = {}
    for cat, (preds, gts) in by_cat.items():
        parts = np.unique(np.concatenate(gts))
        vote, dae = coseg_vote(preds, gts, parts), coseg_daenet(preds, gts, parts)
        coseg[cat] = {"coseg_vote": vote.miou, "coseg_daenet": dae.miou, "shapes": len(preds),
                      "parts": parts.tolist(), "accuracy_vote": vote.accuracy}
    if coseg:
        entry["coseg"] = coseg
        entry["coseg_vote"] = float(np.mean([c["coseg_vote"] for c in coseg.values()]))
        entry["coseg_daenet"] = float(np.mean([c["coseg_daenet"] for c in coseg.values()]))
    if not results and not coseg:
        raise WorkspaceError("nothing to evaluate: no matches and no exported labels "
                             "(run `genanalysis match` and `genanalysis segment` first)", ws.matches_dir)
    return entry
