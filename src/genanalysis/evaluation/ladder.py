"""The co-segmentation ladder: how much of the true part structure each step of Stage IV keeps.

Each rung is a labelling of the analysis samples (or of the input elements), scored per
input element with the majority-vote mapping (``coseg_vote``). From the top:

- ``samples``: every sample given the true part of the input element it lies on
  (:func:`sample_truth`), mapped back to the input; the loss of the sample-to-input map.
- ``over-segments``: every over-segment given its samples' majority true part
  (:func:`segment_majority`); what the over-segmentation allows.
- ``ideal affinity``: Stage IV's clustering on oracle matches with every within-shape affinity
  replaced by the truth (1 between segments of one true part, 0 between parts,
  :func:`ideal_within`); what the clustering itself allows.
- ``oracle``: Stage IV on part-consistent matches (:func:`oracle_correspondence`, each
  sample to the nearest target sample of the same true part); what the clustering allows
  with the within-shape affinity of Stage II's distance.
- ``frame-nn``: Stage IV on nearest-sample matches in the normalised frame.
- ``ours``: Stage IV on Stage III's matches.
- ``trivial``: k-means of every input element's position in the normalised frame
  (:func:`kmeans_baseline`), no learning at all.

Monotone rungs (samples >= over-segments >= ideal affinity >= oracle >= ours) say where quality is lost.
:func:`affinity_contrast` says why the clustering loses what it does: how much more a
segment is linked to an adjacent segment of its own part than to one of another part,
and how much of the cross-shape affinity joins segments of the same part;
:func:`edge_contrast`, the same question one step earlier, of the within-shape distance itself
at the samples' own edges.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import igl
import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree
from sklearn.cluster import KMeans

from genanalysis.aaap.neighbors import knn_graph
from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config, MatchConfig
from genanalysis.errors import InputError
from genanalysis.evaluation.coseg import category_mean, coseg_vote
from genanalysis.matching.stage import match_purpose, read_correspondence
from genanalysis.segmentation.affinity import BlockAffinity, Correspondence, block_affinity
from genanalysis.segmentation.cosegment import cluster_segments, cosegment
from genanalysis.segmentation.graph import segment_adjacency
from genanalysis.segmentation.overseg import oversegment
from genanalysis.segmentation.stage import (clustering_options, cosegment_options, input_labels, read_input_shape,
                                           shape_distance, stage4_matches, stored_oversegments)
from genanalysis.transfer.stage import element_points
from genanalysis.workspace import Workspace, load_arrays, read_json


def sample_truth(samples: np.ndarray, element_points: np.ndarray, element_labels: np.ndarray,
                 vertices: np.ndarray | None = None, faces: np.ndarray | None = None) -> np.ndarray:
    """True part of each sample: that of the nearest labelled input element.

    Parameters
    ----------
    samples : (n, 3) analysis samples, normalised frame.
    element_points : (E, 3) input points, or face centroids of a mesh (same frame).
    element_labels : (E,) int, -1 = unlabelled (never chosen).
    vertices, faces : the input mesh; when given, the nearest labelled *face* (point-to-triangle
        distance) decides instead of the nearest centroid.

    Returns
    -------
    (n,) int64.
    """
    labels = np.asarray(element_labels, np.int64)
    keep = np.flatnonzero(labels >= 0)
    if keep.size == 0:
        raise InputError("no labelled element to take the true parts from")
    X = np.asarray(samples, np.float64)
    if faces is not None and len(faces):
        F = np.ascontiguousarray(np.asarray(faces, np.int64)[keep])
        _, face, _ = igl.point_mesh_squared_distance(X, np.asarray(vertices, np.float64), F)
        return labels[keep[np.asarray(face, np.int64)]]
    _, idx = cKDTree(np.asarray(element_points, np.float64)[keep]).query(X)
    return labels[keep[idx]]


def segment_parts(segments: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The most frequent label of each segment (ties: the smaller label).

    segments : (n,) int segment ids in [0, m); labels : (n,) int >= 0. Returns (m,) int64.
    """
    seg = np.asarray(segments, np.int64)
    lab = np.asarray(labels, np.int64)
    if seg.shape != lab.shape:
        raise InputError(f"{seg.size} segment ids but {lab.size} labels")
    if lab.size and lab.min() < 0:
        raise InputError("labels must be >= 0")
    counts = np.zeros((seg.max() + 1, lab.max() + 1), np.int64)
    np.add.at(counts, (seg, lab), 1)
    return counts.argmax(axis=1)


def segment_majority(segments: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Each sample takes the most frequent label of its segment (ties: the smaller label).

    segments : (n,) int segment ids; labels : (n,) int >= 0. Returns (n,) int64.
    """
    return segment_parts(segments, labels)[np.asarray(segments, np.int64)]


def oracle_correspondence(points_a: np.ndarray, labels_a: np.ndarray, points_b: np.ndarray,
                          labels_b: np.ndarray) -> Correspondence:
    """Each sample of a to the nearest sample of b with the same true part (weight 1);
    samples whose part b lacks go to the nearest sample of b with weight 0."""
    A, B = np.asarray(points_a, np.float64), np.asarray(points_b, np.float64)
    la, lb = np.asarray(labels_a, np.int64), np.asarray(labels_b, np.int64)
    index = cKDTree(B).query(A)[1].astype(np.int64)
    weight = np.zeros(len(A))
    for part in np.intersect1d(la, lb):
        src, dst = np.flatnonzero(la == part), np.flatnonzero(lb == part)
        index[src] = dst[cKDTree(B[dst]).query(A[src])[1]]
        weight[src] = 1.0
    return Correspondence(index, weight)


def frame_nn_correspondence(points_a: np.ndarray, points_b: np.ndarray) -> Correspondence:
    """Each sample of a to the nearest sample of b in the common frame (weight 1)."""
    index = cKDTree(np.asarray(points_b, np.float64)).query(np.asarray(points_a, np.float64))[1]
    return Correspondence(index.astype(np.int64), np.ones(len(points_a)))


def between_shapes(W, offsets: np.ndarray) -> scipy.sparse.csr_matrix:
    """The entries of a block affinity that join segments of two different shapes (the rest zero).

    W : (T, T) segment affinity; offsets : (S + 1,) int row offsets of the shapes. Returns (T, T) csr.
    """
    offsets = np.asarray(offsets, np.int64)
    shape = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    C = scipy.sparse.coo_matrix(W, dtype=np.float64)
    cross = shape[C.row] != shape[C.col]
    return scipy.sparse.csr_matrix((C.data[cross], (C.row[cross], C.col[cross])), shape=C.shape)


def affinity_contrast(W, offsets: np.ndarray, segment_parts: np.ndarray,
                      adjacency: Sequence[np.ndarray]) -> dict[str, float]:
    """How well a block affinity tells parts apart.

    Parameters
    ----------
    W : (T, T) symmetric segment affinity (``block_affinity``); offsets : (S + 1,) its row offsets.
    segment_parts : (T,) int, the (majority) true part of every segment.
    adjacency : S bool arrays (m_s, m_s), which segments of a shape touch.

    Returns
    -------
    dict with ``within_same`` / ``within_other`` (mean affinity of the adjacent segment pairs
    of one shape with the same / another part; NaN when there are none), ``contrast`` (their
    ratio) and ``cross_same`` (the fraction of the affinity between shapes that joins
    segments of the same part; NaN without cross-shape links).
    """
    W = scipy.sparse.csr_matrix(W, dtype=np.float64)
    parts = np.asarray(segment_parts, np.int64)
    offsets = np.asarray(offsets, np.int64)
    if W.shape != (parts.size, parts.size) or offsets[-1] != parts.size or len(adjacency) != len(offsets) - 1:
        raise InputError(f"W {W.shape}, {parts.size} segment parts and {len(offsets) - 1} shapes disagree")
    same, other = [], []
    for s, adj in enumerate(adjacency):
        lo, hi = offsets[s], offsets[s + 1]
        block = W[lo:hi, lo:hi].toarray()
        p = parts[lo:hi]
        pair = np.triu(np.asarray(adj, bool), 1)
        equal = p[:, None] == p[None, :]
        same.append(block[pair & equal])
        other.append(block[pair & ~equal])
    same, other = np.concatenate(same), np.concatenate(other)
    within_same = float(same.mean()) if same.size else float("nan")
    within_other = float(other.mean()) if other.size else float("nan")
    C = between_shapes(W, offsets).tocoo()
    total = float(C.data.sum())
    joined = float(C.data[parts[C.row] == parts[C.col]].sum())
    return {"within_same": within_same, "within_other": within_other,
            "contrast": within_same / within_other if other.size and within_other > 0 else float("nan"),
            "cross_same": joined / total if total > 0 else float("nan")}


def edge_contrast(distance: np.ndarray, graph, labels: np.ndarray) -> float:
    """How much larger a distance is across a true part boundary than inside a part, sample by sample.

    Parameters
    ----------
    distance : (n, n) a within-shape distance (Stage II's D, or the No-TanAnal angle distance).
    graph : (n, n) sparse sample adjacency (``knn_graph``).
    labels : (n,) int true part of each sample.

    Returns
    -------
    Median of ``distance`` over the graph's edges that join two parts, over its median over the
    edges inside one part; NaN when the shape has no edge of either kind (or the latter median is 0).
    """
    G = scipy.sparse.coo_matrix(graph)
    labels = np.asarray(labels, np.int64)
    if G.shape != (labels.size, labels.size) or np.shape(distance) != G.shape:
        raise InputError(f"distance {np.shape(distance)}, graph {G.shape} and {labels.size} labels disagree")
    d = np.asarray(distance, np.float64)[G.row, G.col]
    across = labels[G.row] != labels[G.col]
    if not across.any() or across.all():
        return float("nan")
    inside = float(np.median(d[~across]))
    return float(np.median(d[across])) / inside if inside > 0 else float("nan")


def normalized_cut(W, labels: np.ndarray, counted=None) -> float:
    """Ncut(A_1..A_K) = Σ_k cut(A_k, rest) / vol(A_k) of a labelling of W's rows (Shi & Malik 2000):
    the objective Stage IV's spectral clustering relaxes. When the truth's value exceeds the
    clustering's, no better optimiser of this objective finds the truth; the affinity is at fault.

    Parameters
    ----------
    W : (T, T) symmetric non-negative affinity;  labels : (T,) int, one cluster per row.
    counted : (T, T), optional: the part of W whose affinity across cluster boundaries is summed
        in the cuts (e.g. W's cross-shape entries alone, to say how much of the cut they carry);
        volumes stay W's. Default: W itself.

    Returns
    -------
    float in [0, K]: 0 when no affinity crosses a cluster boundary (a cluster of zero volume adds 0).
    """
    W = scipy.sparse.csr_matrix(W, dtype=np.float64)
    labels = np.asarray(labels, np.int64)
    if W.shape != (labels.size, labels.size):
        raise InputError(f"W {W.shape} and {labels.size} labels disagree")
    _, labels = np.unique(labels, return_inverse=True)
    C = W if counted is None else scipy.sparse.csr_matrix(counted, dtype=np.float64)
    if C.shape != W.shape:
        raise InputError(f"counted {C.shape} and W {W.shape} disagree")
    Z = scipy.sparse.csr_matrix((np.ones(labels.size), (np.arange(labels.size), labels)))
    cut = np.asarray(Z.T @ np.asarray(C.sum(axis=1)).ravel()).ravel() - (Z.T @ C @ Z).diagonal()
    vol = np.asarray(Z.T @ np.asarray(W.sum(axis=1)).ravel()).ravel()
    keep = vol > 0
    return float(np.sum(cut[keep] / vol[keep]))


def ideal_within(block: BlockAffinity, segment_parts: np.ndarray, other: float = 0.0) -> BlockAffinity:
    """``block`` with every within-shape affinity replaced by the truth: 1 between two segments of
    one true part, ``other`` between segments of two parts (cross-shape entries kept).

    segment_parts : (T,) int, the (majority) true part of every segment, in ``block``'s row order.
    """
    parts = np.asarray(segment_parts, np.int64)
    offsets = np.asarray(block.offsets, np.int64)
    if parts.shape != (offsets[-1],):
        raise InputError(f"{parts.size} segment parts for an affinity of {offsets[-1]} segments")
    within = [scipy.sparse.coo_matrix(np.where(parts[lo:hi, None] == parts[None, lo:hi], 1.0, float(other)))
              for lo, hi in zip(offsets[:-1], offsets[1:])]
    W = scipy.sparse.block_diag(within, format="csr") + between_shapes(block.W, offsets)
    W.setdiag(0.0)
    W.eliminate_zeros()
    return BlockAffinity(W=W.tocsr(), offsets=offsets, neighbours=block.neighbours)


def kmeans_baseline(element_points: Sequence[np.ndarray], num_parts: int, seed: int = 0) -> list[np.ndarray]:
    """k-means of the input elements of all shapes at once (normalised frame): one label array per shape."""
    pts = [np.asarray(p, np.float64) for p in element_points]
    if sum(len(p) for p in pts) < num_parts:
        raise InputError(f"{sum(len(p) for p in pts)} elements cannot make {num_parts} parts")
    km = KMeans(n_clusters=int(num_parts), n_init=10, random_state=seed).fit(np.concatenate(pts))
    return np.split(km.labels_.astype(np.int64), np.cumsum([len(p) for p in pts])[:-1])


# ------------------------------------------------------------------ on a finished workspace
RUNGS = ("samples", "over-segments", "ideal affinity", "oracle", "frame-nn", "ours", "product", "oracle (auto K)",
         "frame-nn (auto K)", "ours (auto K)", "trivial k-means")


class _Collection:
    """What every rung needs of a finished workspace, read once."""

    def __init__(self, ws: Workspace, cfg: Config):
        records = ws.records_by_id()
        self.ids = [i for i in records if ws.analysis(i).exists()]
        self.analyses, self.shapes, self.elements, self.truth, self.gt, self.category = [], [], [], [], [], []
        for shape_id in self.ids:
            shape = read_input_shape(records[shape_id])
            if shape.labels is None:
                raise InputError(f"shape {shape_id!r} has no ground-truth labels", ws.shapes_json)
            a = read_analysis(ws, shape_id)
            is_mesh = shape.faces is not None and len(shape.faces) > 0
            elements = element_points(shape)
            self.analyses.append(a)
            self.shapes.append(shape)
            self.elements.append(elements)
            self.gt.append(np.asarray(shape.labels, np.int64))
            self.truth.append(sample_truth(a["points"], elements, shape.labels,
                                           shape.points if is_mesh else None, shape.faces if is_mesh else None))
            self.category.append(str(records[shape_id].get("category")))
        index = {i: s for s, i in enumerate(self.ids)}
        self.pairs = [(index[a], index[b]) for a in self.ids for b in self.ids
                      if a != b and ws.match(a, b).exists() and match_purpose(ws.match(a, b)) == "match"]
        sc = cfg.segment
        self.distances = [shape_distance(a, sc.tangent_cue) for a in self.analyses]
        self.segments = []
        made = ws.read_config() if ws.config_json.exists() else None
        # the stored over-segments are reused only when made with the same cue and graph
        reuse = made is not None and (made.segment.tangent_cue, made.analysis.k) == (sc.tangent_cue, cfg.analysis.k)
        for shape_id, a, D in zip(self.ids, self.analyses, self.distances):
            m = min(sc.num_oversegments, len(a["points"]))
            path = ws.segmentation_overseg(shape_id)
            seg = stored_oversegments(path, len(a["points"]), m) if reuse else None
            if seg is None:
                seg = oversegment(D, a["points"], m, k=cfg.analysis.k)
            self.segments.append(seg)
        self.num_parts = int(max(len(np.unique(g[g >= 0])) for g in self.gt))
        self.cfg = cfg
        self._graphs: list | None = None

    def affinity_inputs(self) -> tuple[list, np.ndarray, list[np.ndarray]]:
        """What :func:`affinity_contrast` needs of the current segments: the samples' kNN graphs,
        the majority true part of every segment (all shapes in order) and each shape's segment
        adjacency."""
        if self._graphs is None:  # the samples do not change; the segments may (bench/stage4_variants.py)
            self._graphs = [knn_graph(a["points"], self.cfg.analysis.k) for a in self.analyses]
        graphs = self._graphs
        parts = np.concatenate([segment_parts(seg, t) for seg, t in zip(self.segments, self.truth)])
        adjacency = [segment_adjacency(seg, g, seg.max() + 1) for seg, g in zip(self.segments, graphs)]
        return graphs, parts, adjacency

    def score(self, sample_labels: Sequence[np.ndarray]) -> dict[str, float]:
        """Per-category vote mIoU of sample labels mapped to the input elements, and their mean."""
        sc = self.cfg.segment
        return self.score_elements([input_labels(s, a["points"], np.asarray(lab, np.int64), sc.input_mapping,
                                                 sc.input_smoothness)
                                    for s, a, lab in zip(self.shapes, self.analyses, sample_labels)])

    def score_elements(self, element_labels: Sequence[np.ndarray]) -> dict[str, float]:
        by_cat: dict[str, tuple[list, list]] = {}
        for cat, pred, gt in zip(self.category, element_labels, self.gt):
            keep = gt >= 0
            preds, gts = by_cat.setdefault(cat, ([], []))
            preds.append(np.asarray(pred)[keep])
            gts.append(gt[keep])
        results = {cat: coseg_vote(p, g, np.unique(np.concatenate(g))) for cat, (p, g) in by_cat.items()}
        return {"mean": category_mean(results)} | {cat: r.miou for cat, r in results.items()}

    def stage4(self, correspondences: dict, num_parts: int | None) -> tuple[list[np.ndarray], int]:
        res = cosegment(self.distances, self.segments, [a["points"] for a in self.analyses], correspondences,
                        num_parts=num_parts, **cosegment_options(self.cfg))
        return res.sample_labels, int(res.num_parts)

    def ideal(self, correspondences: dict, num_parts: int | None, other: float = 0.0) -> tuple[list[np.ndarray], int]:
        """Stage IV's clustering with :func:`ideal_within`'s affinity (``correspondences`` across shapes)."""
        sc = self.cfg.segment
        graphs, parts, _ = self.affinity_inputs()
        block = block_affinity(self.distances, self.segments, graphs, correspondences, sc.num_similar,
                               sc.cross_weight, within_exponent=sc.within_exponent)
        res = cluster_segments(ideal_within(block, parts, other), self.segments, num_parts,
                               **clustering_options(self.cfg))
        return res.sample_labels, int(res.num_parts)


def ladder(ws: Workspace | str | Path, cfg: Config | None = None, num_parts: int | None = None,
           seed: int = 0) -> list[dict]:
    """The rungs of :data:`RUNGS` on a finished workspace whose inputs carry ground-truth labels.

    Parameters
    ----------
    ws : a workspace with Stages II and III run (``segment`` too for the ``product`` rung).
    cfg : Stage IV settings (default: the workspace's config.json).
    num_parts : K of the fixed-K rungs (default: the largest true part count of a shape).

    Returns
    -------
    One dict per rung: ``rung``, ``K``, ``mean`` (vote mIoU in [0, 1], mean over categories)
    and one entry per category.
    """
    ws = Workspace(ws)
    cfg = cfg or ws.read_config()
    col = _Collection(ws, cfg)
    K = int(num_parts or col.num_parts)
    rows = [{"rung": "samples", "K": col.num_parts} | col.score(col.truth),
            {"rung": "over-segments", "K": col.num_parts}
            | col.score([segment_majority(seg, t) for seg, t in zip(col.segments, col.truth)])]
    matches = _matches(ws, col)
    labels, used = col.ideal(matches["oracle"], K)
    rows.append({"rung": "ideal affinity", "K": used} | col.score(labels))
    for name, corr in matches.items():
        labels, used = col.stage4(corr, K)
        rows.append({"rung": name, "K": used} | col.score(labels))
    summary = ws.segmentation_summary
    if summary.exists() and all(ws.segmentation_input_labels(i).exists() for i in col.ids):
        rows.append({"rung": "product", "K": int(read_json(summary)["num_parts"])}
                    | col.score_elements([load_arrays(ws.segmentation_input_labels(i), "input labels")
                                          for i in col.ids]))
    for name, corr in matches.items():
        labels, used = col.stage4(corr, None)
        rows.append({"rung": f"{name} (auto K)", "K": used} | col.score(labels))
    rows.append({"rung": "trivial k-means", "K": K} | col.score_elements(kmeans_baseline(col.elements, K, seed)))
    return rows


def _matches(ws: Workspace, col: _Collection) -> dict[str, dict]:
    """The oracle, frame-nn and Stage III correspondences of every linked pair."""
    an = col.analyses
    return {
        "oracle": {(a, b): oracle_correspondence(an[a]["points"], col.truth[a], an[b]["points"], col.truth[b])
                   for a, b in col.pairs},
        "frame-nn": {(a, b): frame_nn_correspondence(an[a]["points"], an[b]["points"]) for a, b in col.pairs},
        "ours": {(a, b): _stage3(ws, col.ids[a], col.ids[b], stage4_matches(col.cfg)) for a, b in col.pairs},
    }


def ladder_affinity(ws: Workspace | str | Path, cfg: Config | None = None) -> list[dict]:
    """:func:`affinity_contrast` of Stage IV's block affinity on each rung's matches (oracle,
    frame-nn, ours), on a finished workspace whose inputs carry ground-truth labels, with the
    :func:`normalized_cut` of the segments' majority true parts (``ncut_truth``; ``ncut_truth_cross``:
    the share of it carried by the links between shapes) and of Stage IV's clusters at the true K
    (``ncut_found``)."""
    ws = Workspace(ws)
    cfg = cfg or ws.read_config()
    col = _Collection(ws, cfg)
    _, parts, adjacency = col.affinity_inputs()
    rows = []
    for name, corr in _matches(ws, col).items():
        res = cosegment(col.distances, col.segments, [a["points"] for a in col.analyses], corr,
                        num_parts=col.num_parts, **cosegment_options(cfg))
        between = between_shapes(res.affinity, res.offsets)
        rows.append({"matches": name} | affinity_contrast(res.affinity, res.offsets, parts, adjacency)
                    | {"ncut_truth": normalized_cut(res.affinity, parts),
                       "ncut_truth_cross": normalized_cut(res.affinity, parts, counted=between),
                       "ncut_found": normalized_cut(res.affinity, np.concatenate(res.segment_labels))})
    return rows


def ladder_cues(ws: Workspace | str | Path, cfg: Config | None = None) -> dict[str, float]:
    """:func:`edge_contrast` of Stage II's distance D and of the No-TanAnal angle distance, median
    over the shapes of a finished workspace whose inputs carry ground-truth labels."""
    ws = Workspace(ws)
    cfg = cfg or ws.read_config()
    col = _Collection(ws, cfg)
    graphs, _, _ = col.affinity_inputs()
    out = {}
    for name, cue in (("D", True), ("angle", False)):
        values = [edge_contrast(shape_distance(a, cue), g, t) for a, g, t in zip(col.analyses, graphs, col.truth)]
        values = [v for v in values if np.isfinite(v)]
        out[name] = float(np.median(values)) if values else float("nan")
    return out


def _stage3(ws: Workspace, a: str, b: str, match: MatchConfig | None = None) -> Correspondence:
    mt = read_correspondence(ws, a, b, match)
    return Correspondence(np.asarray(mt["nearest"], np.int64), np.asarray(mt["weight"], np.float64))
