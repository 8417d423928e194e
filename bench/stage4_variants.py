"""Stage IV on oracle and Stage III matches under variants of its distance and its clusterer.

    python bench/stage4_variants.py WS [WS ...]

For finished workspaces whose shapes carry ground truth (those of ``bench/ladder.py``), the
oracle and ours rungs of the ladder (vote mIoU x 100 at the true K and at automatic K, K in
brackets) and the within-shape contrast of the affinity (``affinity_contrast``) when:

- ``stored``: the workspace's D and over-segments (the ladder's rungs);
- ``recomputed``: D recomputed from the stored fields in float64 with the same settings, and
  the over-segments from it (how much Stage IV moves under a perturbation of D alone);
- ``fields=8`` / ``fields=4``: D from the 8 / 4 stiffest fields only;
- ``uniform``: every field weighted 1 instead of lambda_1 / lambda_l;
- ``neighbours=20``: each sample's affine fit on its 20 nearest samples instead of the stored
  neighbourhood (k of Stage II);
- ``penalty=1e-2``: the fit's penalty on the symmetric traceless part 10x the default;
- ``max``: D symmetrised by max(D, D^T) instead of the mean;
- ``gmm`` / ``ward``: the stored D, the embedding clustered by a full-covariance Gaussian mixture /
  Ward agglomeration instead of k-means (true K only);
- ``ideal, other=c``: the clustering on oracle matches with the within-shape affinity replaced by
  the truth, 1 within a true part and c between parts (``ideal_within``; the ladder's ``ideal
  affinity`` rung is c = 0): how sharp a within-shape affinity the clustering needs (contrast 1 / c).

Nothing is written to the workspaces.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from scipy.spatial import cKDTree
from sklearn.cluster import AgglomerativeClustering
from sklearn.mixture import GaussianMixture

from genanalysis.analysis.distance import affine_fit_distance
from genanalysis.evaluation.ladder import _Collection, _matches, affinity_contrast
from genanalysis.segmentation.cosegment import cosegment
from genanalysis.segmentation.overseg import oversegment
from genanalysis.segmentation.spectral import normalize_rows
from genanalysis.segmentation.stage import cosegment_options
from genanalysis.workspace import Workspace

DISTANCES = ("stored", "recomputed", "fields=8", "fields=4", "uniform", "neighbours=20", "penalty=1e-2", "max")
CLUSTERERS = ("gmm", "ward")
IDEAL_OTHER = (0.0, 0.1, 0.3, 0.6)


def _distances(col: _Collection, variant: str) -> list[np.ndarray]:
    fields = {"fields=8": 8, "fields=4": 4}.get(variant)
    out = []
    for a in col.analyses:
        lam = np.asarray(a["eigenvalues"], np.float64)
        U = np.asarray(a["fields"], np.float64)
        if fields:
            U, lam = U[:fields], lam[:fields]
        if variant == "uniform":
            lam = np.ones_like(lam)
        neighbours = a["neighbors"]
        if variant == "neighbours=20":
            neighbours = cKDTree(a["points"]).query(a["points"], 20)[1].astype(np.int64)
        penalty = 1e-2 if variant == "penalty=1e-2" else col.cfg.analysis.fit_penalty
        out.append(affine_fit_distance(a["points"], U, lam, neighbours, sym_penalty=penalty,
                                       symmetrize="max" if variant == "max" else "mean").astype(np.float64))
    return out


def _cluster(clusterer: str, embedding: np.ndarray, K: int) -> np.ndarray:
    X = normalize_rows(embedding)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if clusterer == "gmm":
            return GaussianMixture(K, covariance_type="full", n_init=5, random_state=0, reg_covar=1e-4).fit_predict(X)
        return AgglomerativeClustering(K, linkage="ward").fit_predict(X)


def _score(col: _Collection, res, segment_labels: np.ndarray | None = None) -> float:
    if segment_labels is None:
        return 100 * col.score(res.sample_labels)["mean"]
    labels = [segment_labels[res.offsets[s]:res.offsets[s + 1]][seg] for s, seg in enumerate(col.segments)]
    return 100 * col.score(labels)["mean"]


def rows_of(path: str) -> list[dict]:
    ws = Workspace(path)
    col = _Collection(ws, ws.read_config())
    matches = _matches(ws, col)
    stored = (col.distances, col.segments)
    points = [a["points"] for a in col.analyses]
    m, k = col.cfg.segment.num_oversegments, col.cfg.analysis.k
    rows, other = [], {c: {"variant": c} for c in CLUSTERERS}
    for variant in DISTANCES:
        if variant == "stored":
            col.distances, col.segments = stored
        else:
            col.distances = _distances(col, variant)
            col.segments = [oversegment(D, p, min(m, len(p)), k=k) for D, p in zip(col.distances, points)]
        _, parts, adjacency = col.affinity_inputs()
        row = {"variant": variant}
        for name in ("oracle", "ours"):
            for K in (col.num_parts, None):
                res = cosegment(col.distances, col.segments, points, matches[name], num_parts=K,
                                **cosegment_options(col.cfg))
                row[f"{name} {'K' if K else 'auto'}"] = f"{_score(col, res):.1f} ({res.num_parts})"
                if K and name == "oracle":
                    row["contrast"] = f"{affinity_contrast(res.affinity, res.offsets, parts, adjacency)['contrast']:.2f}"
                if K and variant == "stored":
                    for c in CLUSTERERS:
                        other[c][f"{name} K"] = f"{_score(col, res, _cluster(c, res.embedding, K)):.1f} ({K})"
        rows.append(row)
    col.distances, col.segments = stored
    ideal = []
    for c in IDEAL_OTHER:
        labels = {K: col.ideal(matches["oracle"], K, other=c) for K in (col.num_parts, None)}
        ideal.append({"variant": f"ideal, other={c:g}", "contrast": f"{1 / c:.0f}" if c else "inf"}
                     | {f"oracle {'K' if K else 'auto'}": f"{100 * col.score(lab)['mean']:.1f} ({used})"
                        for K, (lab, used) in labels.items()})
    return rows + list(other.values()) + ideal


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("workspaces", nargs="+")
    args = p.parse_args()
    cols = ("variant", "oracle K", "oracle auto", "ours K", "ours auto", "contrast")
    for path in args.workspaces:
        print(f"\n{path} (vote mIoU x 100, K in brackets)")
        print("  ".join(f"{c:>14s}" for c in cols))
        for row in rows_of(path):
            print("  ".join(f"{row.get(c, '-'):>14s}" for c in cols), flush=True)


if __name__ == "__main__":
    main()
