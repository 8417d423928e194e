"""Correspondence error of each way of reading Stage III's matches, beside frame-nn's.

    python bench/correspondence.py WS [WS ...] [--modes paper,round-trip,consistent] [--set match.KEY=VALUE]
    python bench/correspondence.py WS [WS ...] --cues

For each finished workspace of procedural shapes (e.g. the README command's, or the same
with ``builtin:table:12``) and each ``match.correspondence`` reading, one row of the
``procedural-gt`` protocol: mean error / target bounding diagonal, frame-nn's error (nearest
target sample in the common frame, learns nothing) and the ratio of the two, how often ours
is the closer point, the confident fraction (weight > 0.5) on parts the target has and on
parts it lacks, and the pairs where ours is the worse. Nothing is written to the workspace.

``--cues``: how well each per-point cue tells a source sample on a part the target lacks from
one on a shared part (area under the ROC curve, 0.5: no better than chance), over the pairs
matched both ways: ``frame`` (distance from the source sample to the target in the common
frame, the consistent reading's confidence), ``round-trip`` (Stage III's round-trip miss),
``distortion`` (Stage III's weight, reversed), ``disagreement`` (distance between the consistent
point and Stage III's) and ``frame+disagreement`` (the sum of their ranks). Then the ceiling of
each cue as a confidence: with its threshold chosen, using the labels, to leave 80 % of the
shared-part samples confident, the fraction of absent-part samples still confident
(``absent@80``; for frame+disagreement, (d / confidence_distance)² + (e / a)² with the best a).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from scipy.stats import rankdata
from sklearn.metrics import roc_auc_score

from genanalysis.analysis.stage import read_analysis
from genanalysis.config import apply_overrides
from genanalysis.evaluation.procedural import procedural_gt_protocol, procedural_shape, true_matches
from genanalysis.matching.consistency import round_trip_distance
from genanalysis.matching.stage import read_correspondence, read_match
from genanalysis.workspace import Workspace


def cue_auc(ws: Workspace, match) -> dict[str, float]:
    """Area under the ROC curve of each cue for "this sample's part is absent on the target"."""
    records = ws.records_by_id()
    pairs = [(a, b) for a in records for b in records if a != b and ws.match(a, b).exists() and ws.match(b, a).exists()]
    shapes = {i: procedural_shape(records[i]) for i in records}
    cues: dict[str, list] = {"absent": [], "frame": [], "round-trip": [], "distortion": [], "disagreement": []}
    for a, b in pairs:
        x = np.asarray(read_analysis(ws, a)["points"], np.float64)
        raw, back = read_match(ws, a, b), read_match(ws, b, a)
        read = read_correspondence(ws, a, b, match)
        cues["absent"].append(np.isnan(true_matches(shapes[a], records[a], shapes[b], records[b], x)[:, 0]))
        cues["frame"].append(-np.log2(np.maximum(read["weight"], 1e-300)))  # monotone in the distance
        cues["round-trip"].append(round_trip_distance(x, raw["nearest"], back["nearest"]))
        cues["distortion"].append(-np.asarray(raw["weight"], np.float64))
        cues["disagreement"].append(np.linalg.norm(read["target_points"] - raw["target_points"], axis=1))
    c = {k: np.concatenate(v) for k, v in cues.items()}
    y = c.pop("absent")
    out = {k: float(roc_auc_score(y, v)) for k, v in c.items()}
    out["frame+disagreement"] = float(roc_auc_score(y, rankdata(c["frame"]) + rankdata(c["disagreement"])))
    # the ceiling of a threshold: chosen with the labels to leave 80 % of shared samples confident
    ceiling = {f"absent@80 {k}": _absent_at_80(v, y) for k, v in c.items()}
    best = min((_absent_at_80(c["frame"] + (c["disagreement"] / a) ** 2, y), a) for a in (0.05, 0.1, 0.15, 0.2, 0.3, 0.5))
    ceiling[f"absent@80 frame+disagreement (a = {best[1]})"] = best[0]
    return out | ceiling | {"absent fraction": float(y.mean())}


def _absent_at_80(cue: np.ndarray, absent: np.ndarray) -> float:
    """Fraction of absent-part samples below the cue value that 80 % of shared-part samples are below."""
    return float(np.mean(cue[absent] <= np.quantile(cue[~absent], 0.8)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("workspaces", nargs="+", help="finished workspaces of procedural shapes")
    p.add_argument("--modes", default="paper,round-trip,consistent", help="match.correspondence values")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, e.g. "
                   "match.smoothing_passes=0")
    p.add_argument("--cues", action="store_true", help="print the cue table instead (consistent reading)")
    args = p.parse_args()
    if args.cues:
        for path in args.workspaces:
            ws = Workspace(path)
            cfg = apply_overrides(ws.read_config(), args.set + ["match.correspondence=consistent"])
            print(f"{path}: " + "  ".join(f"{k} {v:.3f}" for k, v in cue_auc(ws, cfg.match).items()), flush=True)
        return
    print(f"{'workspace':28s} {'reading':11s} {'error':>7s} {'frame-nn':>8s} {'ratio':>6s} {'closer':>6s} "
          f"{'shared':>6s} {'absent':>6s} {'worse':>7s} {'s':>4s}")
    for path in args.workspaces:
        ws = Workspace(path)
        cfg = apply_overrides(ws.read_config(), args.set)
        for mode in args.modes.split(","):
            t0 = time.perf_counter()
            c = dataclasses.replace(cfg, match=dataclasses.replace(cfg.match, correspondence=mode))
            e = procedural_gt_protocol(ws, c)
            print(f"{str(path)[-28:]:28s} {mode:11s} {e['mean_error']:7.4f} {e['frame_nn_error']:8.4f} "
                  f"{e['mean_error'] / e['frame_nn_error']:6.3f} {e['closer_fraction']:6.3f} "
                  f"{e['confident_shared']:6.3f} {e['confident_absent']:6.3f} "
                  f"{len(e['worse_than_frame_nn']):3d}/{e['pairs']:<3d} {time.perf_counter() - t0:4.0f}", flush=True)


if __name__ == "__main__":
    main()
