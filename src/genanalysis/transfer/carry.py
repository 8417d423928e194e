"""Carry per-element data of a source shape onto a target through Stage III points.

A Stage III match source -> target gives, for every analysis sample of the source,
the point it lands on at the target (normalised frame) and a confidence weight
(DESIGN §7). Data on the source's input (a label or value per input point or face)
is first read at the source's samples (:func:`values_at_samples`); the samples then
vote, from where they landed, for the target's points: each query point takes its
k nearest carried samples with weights softmax(-tau d) times the match weight, as
in PDC's label transfer (``evaluation.label_transfer.softmax_knn``).

Where the target's analysis samples never reach its input surface (a thin part its
reconstruction lost), the carried samples know nothing of it: :func:`uncovered` finds
those elements, and the transfer gives them the vote of the sources' input elements in
the common frame instead (``transfer.frame_fallback``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from genanalysis.aaap.neighbors import mean_spacing
from genanalysis.errors import InputError
from genanalysis.transfer.vote import knn_vote_labels, softmax_knn


class CarriedKeypoints(NamedTuple):
    """Keypoints carried onto a target.

    Attributes
    ----------
    points : (K, 3) float64
        Positions in the target's normalised frame.
    confidence : (K,) float64
        Mean match weight of the carried samples used (in [0, 1]).
    """

    points: np.ndarray
    confidence: np.ndarray


def values_at_samples(points: np.ndarray, faces: np.ndarray | None, values: np.ndarray,
                      sample_points: np.ndarray, on: str) -> np.ndarray:
    """Values of the input elements read at the analysis samples.

    Parameters
    ----------
    points : (P, 3) float
        Input points (or mesh vertices) in the samples' frame.
    faces : (F, 3) int or None
        Mesh faces (needed for ``on="faces"``).
    values : (P, ...) or (F, ...) array
        One row per input point or face.
    sample_points : (n, 3) float
    on : {"points", "faces"}
        ``"points"``: the row of the nearest input point; ``"faces"``: the row of the
        face holding the closest surface point (``trimesh.proximity.closest_point``).

    Returns
    -------
    (n, ...) array of ``values``' dtype.
    """
    pts = np.asarray(points, dtype=np.float64)
    samples = np.asarray(sample_points, dtype=np.float64)
    if on == "faces":
        if faces is None or len(faces) == 0:
            raise InputError("values on faces need a mesh with faces")
        if len(values) != len(faces):
            raise InputError(f"{len(values)} values but the mesh has {len(faces)} faces")
        mesh = trimesh.Trimesh(pts, np.asarray(faces, np.int64), process=False)
        _, _, face = trimesh.proximity.closest_point(mesh, samples)
        return np.asarray(values)[np.asarray(face, np.int64)]
    if on != "points":
        raise InputError(f"on must be 'points' or 'faces', got {on!r}")
    if len(values) != len(pts):
        raise InputError(f"{len(values)} values but the shape has {len(pts)} points")
    _, idx = cKDTree(pts).query(samples)
    return np.asarray(values)[idx]


def _usable(carried_points: np.ndarray, weights: np.ndarray | None, keep: np.ndarray | None) -> np.ndarray:
    """Rows that may vote: positive weight (when weights are given) and ``keep``."""
    ok = np.ones(len(carried_points), dtype=bool) if keep is None else np.asarray(keep, bool).copy()
    if weights is not None:
        ok &= np.asarray(weights, np.float64) > 0
    return ok


def carry_labels(carried_points: np.ndarray, labels: np.ndarray, query_points: np.ndarray,
                 weights: np.ndarray | None = None, k: int = 10, tau: float = 3.0) -> np.ndarray:
    """Label query points by a weighted softmax k-NN vote of carried, labelled samples.

    Samples with weight 0 (landed off the target) or label < 0 (unlabelled) do not vote.

    Parameters
    ----------
    carried_points : (m, 3) float
        Source samples where they landed on the target (pooled over sources).
    labels : (m,) int
    query_points : (n, 3) float
        Target points in the same frame.
    weights : (m,) float, optional
        Match weights.
    k, tau : neighbours and softmax temperature (PDC: 10, 3).

    Returns
    -------
    (n,) int64
    """
    labels = np.asarray(labels)
    ok = _usable(carried_points, weights, labels >= 0)
    if not np.any(ok):
        raise InputError("no carried sample with a label and positive weight: nothing votes")
    w = None if weights is None else np.asarray(weights, np.float64)[ok]
    return knn_vote_labels(query_points, np.asarray(carried_points)[ok], labels[ok], k=k, tau=tau,
                           source_weights=w)


def carry_values(carried_points: np.ndarray, values: np.ndarray, query_points: np.ndarray,
                 weights: np.ndarray | None = None, k: int = 10, tau: float = 3.0) -> np.ndarray:
    """Interpolate per-sample values at query points from the nearest carried samples.

    Each query point averages its k nearest carried samples (of positive weight) with
    weights softmax(-tau d) times the match weight, normalised to sum 1.

    Parameters
    ----------
    carried_points : (m, 3) float
    values : (m, ...) float or int
    query_points : (n, 3) float
    weights : (m,) float, optional
    k, tau : as in :func:`carry_labels`.

    Returns
    -------
    (n, ...) float64
    """
    vals = np.asarray(values, dtype=np.float64)
    if len(vals) != len(carried_points):
        raise InputError(f"values has {len(vals)} rows but carried_points has {len(carried_points)}")
    ok = _usable(carried_points, weights, None)
    if not np.any(ok):
        raise InputError("no carried sample with positive weight: nothing to interpolate")
    w_src = None if weights is None else np.asarray(weights, np.float64)[ok]
    idx, w = softmax_knn(query_points, np.asarray(carried_points)[ok], k, tau, w_src)
    w = w / w.sum(axis=1, keepdims=True)
    return np.einsum("nk,nk...->n...", w, vals[ok][idx])


def carry_keypoints(keypoints: np.ndarray, sample_points: np.ndarray, carried_points: np.ndarray,
                    weights: np.ndarray, k: int = 4) -> CarriedKeypoints:
    """Carry keypoints given near the source's samples onto the target.

    Each keypoint moves by the displacement of its k nearest source samples
    (landed minus original position), averaged with inverse-distance weights times
    the match weights (inverse-distance only where all match weights are 0): a
    keypoint off the sampled surface keeps its offset, and the identity or a rigid
    translation of the samples carries it exactly.

    Parameters
    ----------
    keypoints : (K, 3) float
        On the source, in its normalised frame.
    sample_points : (m, 3) float
        The source's analysis samples.
    carried_points : (m, 3) float
        Where they landed on the target.
    weights : (m,) float
        Match weights.
    k : int
        Samples per keypoint.

    Returns
    -------
    CarriedKeypoints
    """
    kp = np.asarray(keypoints, np.float64).reshape(-1, 3)
    src = np.asarray(sample_points, np.float64)
    dst = np.asarray(carried_points, np.float64)
    w_match = np.asarray(weights, np.float64)
    if src.shape != dst.shape or w_match.shape != (len(src),) or len(src) == 0:
        raise InputError(f"sample_points {src.shape}, carried_points {dst.shape} and weights {w_match.shape} "
                         "must describe the same non-empty samples")
    k = min(int(k), len(src))
    dist, idx = cKDTree(src).query(kp, k=k)
    dist, idx = dist.reshape(len(kp), k), idx.reshape(len(kp), k)
    inv = 1.0 / np.maximum(dist, 1e-12)
    inv /= inv.sum(axis=1, keepdims=True)
    w = inv * w_match[idx]
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), inv)
    points = kp + np.einsum("kj,kjd->kd", w, dst[idx] - src[idx])
    confidence = np.sum(inv * w_match[idx], axis=1)
    return CarriedKeypoints(points, confidence)


def uncovered(points: np.ndarray, samples: np.ndarray, reach: float = 2.0) -> np.ndarray:
    """Which points lie farther than ``reach`` mean sample spacings from every sample.

    Parameters
    ----------
    points : (E, 3) query points (input points or face centroids), samples : (n, 3), n >= 2,
        same frame; reach : > 0, in units of the samples' mean nearest-neighbour distance.

    Returns
    -------
    (E,) bool.
    """
    S = np.asarray(samples, np.float64)
    if len(S) < 2:
        raise InputError(f"need at least 2 samples to measure their spacing, got {len(S)}")
    tree = cKDTree(S)
    return tree.query(np.asarray(points, np.float64))[0] > reach * mean_spacing(tree)
