"""Consistent segmentation of a collection (DESIGN §8, paper §4.4, Algorithm 1).

Over-segments of every shape become the nodes of one graph (``block_affinity``:
intra-shape affinities from the Stage II distance, inter-shape links from the
Stage III correspondences); its spectral embedding is clustered into K parts, and
each sample takes the part of its segment. The embedding is by default taken
orthogonal to the functions constant on one shape (a departure from DESIGN §8.3:
with each shape linked to a few near ones its smallest eigenvectors otherwise
separate groups of shapes). Clustering ``"njw"`` (default: unit rows,
k-means or Ward's agglomeration, K by the eigengap) or ``"fps-gmm"`` (DESIGN §8.3: FPS centres, spherical
mixture, K by the FPS radii).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple, Sequence

import numpy as np
import scipy.sparse

from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.affinity import BlockAffinity, Correspondence, block_affinity
from genanalysis.segmentation.symmetry import mirror_partners, symmetry_axes
from genanalysis.aaap.neighbors import knn_graph
from genanalysis.segmentation.spectral import (
    choose_num_parts,
    eigengap_num_parts,
    farthest_point_centres,
    fps_radii,
    kmeans_parts,
    ward_parts,
    merge_clusters,
    normalize_rows,
    soft_kmeans,
    spectral_embedding,
    typical_shape_num_parts,
)

CLUSTERINGS = ("njw", "fps-gmm")
ASSIGNMENTS = ("kmeans", "ward")
NUM_PARTS_RULES = ("eigengap", "typical-shape")


class CoSegmentation(NamedTuple):
    """Part labels of a collection, consistent across shapes."""

    num_parts: int
    """K, chosen or given."""
    segment_labels: list[np.ndarray]
    """Per shape, (m_s,) int64 part of each over-segment."""
    sample_labels: list[np.ndarray]
    """Per shape, (n_s,) int64 part of each sample."""
    probabilities: np.ndarray
    """(T, K) float64 soft assignment of every segment (rows: shapes' segments in order)."""
    embedding: np.ndarray
    """(T, e − 1) float64 scaled spectral embedding of the segments."""
    k_scores: np.ndarray
    """What K was chosen by: Laplacian eigenvalues λ_1 = 0, λ_2.. ("njw", eigengap) or FPS radii r_1.. ("fps-gmm")."""
    affinity: scipy.sparse.csr_matrix
    """(T, T) block affinity W."""
    offsets: np.ndarray
    """(S + 1,) int64 row offsets of each shape's segments in W."""


def cosegment(
    distances: Sequence[np.ndarray],
    segments: Sequence[np.ndarray],
    points: Sequence[np.ndarray],
    correspondences: Mapping[tuple[int, int], Correspondence | tuple[np.ndarray, np.ndarray]],
    num_parts: int | None = None,
    num_similar: int = 10,
    cross_weight: float = 2.0,
    num_eigenvectors: int = 10,
    max_parts: int = 10,
    min_parts: int = 2,
    k: int = 10,
    seed: int = 0,
    clustering: str = "njw",
    project_shapes: bool = True,
    embedding_columns: int | None = None,
    over_clustering: float = 1.0,
    mirror_weight: float = 0.0,
    num_parts_rule: str = "eigengap",
    assignment: str = "kmeans",
    within_exponent: float = 1.0,
) -> CoSegmentation:
    """Algorithm 1: co-segment S shapes from their over-segments and correspondences.

    Parameters
    ----------
    distances : S arrays (n_s, n_s), Stage II distance matrices.
    segments : S int arrays (n_s,), over-segment ids (``oversegment``).
    points : S arrays (n_s, 3), the samples (their kNN graph gives segment adjacency).
    correspondences : {(a, b): (index (n_a,) int into b's samples, weight (n_a,))}
        for ordered pairs of shape indices (Stage III output); either direction or both.
    num_parts : K, or None to choose it from the farthest-point radii.
    num_similar : links per shape to its most similar shapes (mean weight).
    cross_weight : λ of the inter-shape blocks.
    num_eigenvectors : e; the embedding uses u_2..u_e.
    max_parts : largest K considered when choosing automatically.
    min_parts : smallest K considered when choosing automatically (>= 2).
    k : neighbours of the kNN graph.
    seed : seed of the mixture fit.
    clustering : "njw" or "fps-gmm" (module docstring).
    project_shapes : embed orthogonally to the per-shape constant functions
        (``spectral_embedding(groups=...)``); ignored when no shape has 2 segments.
    embedding_columns : "njw": k-means on the first this many embedding columns; None: all of
        them (num_eigenvectors − 1). K columns (one per part) lifts the oracle rung of the
        README run (79 -> 90: the small arm part gets its own cluster) but drops COSEG
        chairs' (69 -> 54), so it is not the default (README).
    over_clustering : "njw": k-means into round(over_clustering · K) clusters, then the most
        associated ones merged until K are left (``merge_clusters``); 1: plain k-means.
    mirror_weight : weight of the links between each segment and its mirror image's segments, on
        the collection's planes of mirror symmetry (``symmetry_axes``); 0: none,
        the paper's affinity.
    num_parts_rule : "njw", num_parts None: "eigengap" (K at the largest spectral gap) or
        "typical-shape" (the eigengap's K, lowered to the largest K whose clustering gives the
        median shape all K parts, ``typical_shape_num_parts``).
    assignment : "njw": the clusters of the unit rows by k-means with 10 restarts ("kmeans",
        ``kmeans_parts``) or by Ward's agglomeration ("ward", ``ward_parts``).
    within_exponent : p of the within-shape kernel exp(−(D_O / σ̄)^(2p) / 2) (``block_affinity``).

    Returns
    -------
    CoSegmentation
    """
    if len(points) != len(distances):
        raise InputError("distances and points must list the same number of shapes")
    graphs = [knn_graph(p, k) for p in points]
    for s, (p, seg) in enumerate(zip(points, segments)):
        if np.asarray(p).shape[0] != np.asarray(seg).shape[0]:
            raise InputError(f"shape {s}: {np.asarray(p).shape[0]} points but {np.asarray(seg).shape[0]} segment ids")
    mirrors = None
    if mirror_weight > 0:
        axes = symmetry_axes(points)
        mirrors = [mirror_partners(p, axes) for p in points]
    block = block_affinity(distances, segments, graphs, correspondences, num_similar, cross_weight,
                           mirrors=mirrors, mirror_weight=mirror_weight, within_exponent=within_exponent)
    return cluster_segments(block, segments, num_parts, num_eigenvectors, max_parts, min_parts, seed, clustering,
                            project_shapes, embedding_columns, over_clustering, num_parts_rule, assignment)


def cluster_segments(
    block: BlockAffinity,
    segments: Sequence[np.ndarray],
    num_parts: int | None = None,
    num_eigenvectors: int = 10,
    max_parts: int = 10,
    min_parts: int = 2,
    seed: int = 0,
    clustering: str = "njw",
    project_shapes: bool = True,
    embedding_columns: int | None = None,
    over_clustering: float = 1.0,
    num_parts_rule: str = "eigengap",
    assignment: str = "kmeans",
) -> CoSegmentation:
    """The clustering half of :func:`cosegment`: K parts from a block affinity (same parameters).

    segments : S int arrays (n_s,), the over-segment id of each sample (``block``'s rows).
    """
    if clustering not in CLUSTERINGS:
        raise ConfigError(f"clustering = {clustering!r}: choose one of {', '.join(CLUSTERINGS)}")
    if num_parts_rule not in NUM_PARTS_RULES:
        raise ConfigError(f"num_parts_rule = {num_parts_rule!r}: choose one of {', '.join(NUM_PARTS_RULES)}")
    if assignment not in ASSIGNMENTS:
        raise ConfigError(f"assignment = {assignment!r}: choose one of {', '.join(ASSIGNMENTS)}")
    T = int(block.offsets[-1])
    if num_parts is not None:
        K = int(num_parts)
        if K < 1:
            raise ConfigError(f"num_parts = {num_parts} must be >= 1")
        if K > T:
            raise ConfigError(f"num_parts = {K} exceeds the {T} over-segments of the collection")
    if T < 2:
        labels = np.zeros(T, dtype=np.int64)
        return _result(1, labels, np.ones((T, 1)), np.zeros((T, 0)), np.zeros(0), block, segments)
    groups = block.offsets if project_shapes and T > len(segments) else None
    X, lam = spectral_embedding(block.W, num_eigenvectors, groups=groups, return_eigenvalues=True)
    if clustering == "njw":
        scores = lam
        if embedding_columns is not None and int(embedding_columns) < 1:
            raise ConfigError(f"embedding_columns = {embedding_columns} must be >= 1")
        rows = normalize_rows(X[:, :embedding_columns])

        def cluster(K: int):
            pieces = min(max(K, int(round(over_clustering * K))), T)
            found = kmeans_parts(rows, pieces, seed=seed) if assignment == "kmeans" else ward_parts(rows, pieces)
            return merge_clusters(block.W, found, K) if pieces > K else found

        if num_parts is not None:
            clusters = cluster(K)
        else:
            K = eigengap_num_parts(lam, max_parts, min_parts)
            if num_parts_rule == "typical-shape":
                K, clusters = typical_shape_num_parts(cluster, block.offsets, K, min_parts)
            else:
                clusters = cluster(K)
    else:
        if num_parts is None:
            centres, scores = fps_radii(X, min(int(max_parts), T))
            K = choose_num_parts(scores, min_parts)
        else:
            centres, scores = farthest_point_centres(X, K)
        clusters = soft_kmeans(X, X[centres[:K]], seed=seed)
    K_used = int(clusters.labels.max()) + 1
    return _result(K_used, clusters.labels, clusters.probabilities[:, :K_used], X, scores, block, segments)


def _result(K, labels, prob, X, scores, block, segments) -> CoSegmentation:
    seg_labels = [labels[block.offsets[s]: block.offsets[s + 1]] for s in range(len(segments))]
    sample_labels = [sl[np.asarray(seg)] for sl, seg in zip(seg_labels, segments)]
    return CoSegmentation(
        num_parts=K,
        segment_labels=seg_labels,
        sample_labels=sample_labels,
        probabilities=prob,
        embedding=X,
        k_scores=np.asarray(scores, np.float64),
        affinity=block.W,
        offsets=block.offsets,
    )
