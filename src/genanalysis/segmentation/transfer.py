"""Sample labels → labels of a shape's own points or faces (DESIGN §8.4)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.errors import ConfigError, InputError


def _check(sample_points: np.ndarray, sample_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    S = np.asarray(sample_points, dtype=np.float64)
    lab = np.asarray(sample_labels)
    if S.ndim != 2 or S.shape[1] != 3 or S.shape[0] == 0:
        raise InputError(f"sample_points must have shape (n, 3), got {S.shape}")
    if lab.shape != (S.shape[0],) or not np.issubdtype(lab.dtype, np.integer):
        raise InputError(f"sample_labels must be {S.shape[0]} integers, got {lab.dtype} {lab.shape}")
    if not np.all(np.isfinite(S)):
        raise InputError("sample_points hold non-finite values")
    return S, lab


def transfer_point_labels(sample_points: np.ndarray, sample_labels: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Label of the nearest sample for every query point.

    Parameters
    ----------
    sample_points : (n, 3) float, samples in the normalised frame.
    sample_labels : (n,) int.
    points : (P, 3) float, the shape's own points in the same frame.

    Returns
    -------
    (P,) int64.
    """
    S, lab = _check(sample_points, sample_labels)
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"points must have shape (P, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("points hold non-finite values")
    if X.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    _, idx = cKDTree(S).query(X)
    return lab[idx].astype(np.int64)


def transfer_face_labels(
    sample_points: np.ndarray,
    sample_labels: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    mode: str = "centroid",
) -> np.ndarray:
    """Label per face: of the sample nearest its centroid, or the majority of its vertices.

    Parameters
    ----------
    sample_points : (n, 3) float;  sample_labels : (n,) int.
    vertices : (V, 3) float, in the samples' frame;  faces : (F, 3) int.
    mode : {"centroid", "majority"}; "majority" breaks ties by the smallest label.

    Returns
    -------
    (F,) int64.
    """
    if mode not in ("centroid", "majority"):
        raise ConfigError(f"mode must be 'centroid' or 'majority', got {mode!r}")
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"faces must be an integer array of shape (F, 3), got {F.dtype} {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise InputError(f"faces index vertices outside [0, {V.shape[0]})")
    if mode == "centroid":
        return transfer_point_labels(sample_points, sample_labels, V[F].mean(axis=1) if F.size else np.zeros((0, 3)))
    vl = transfer_point_labels(sample_points, sample_labels, V)[F]  # (F, 3)
    a, b, c = vl[:, 0], vl[:, 1], vl[:, 2]
    # majority of three: a label shared by two vertices wins; all distinct: the smallest
    return np.where((a == b) | (a == c), a, np.where(b == c, b, np.minimum(np.minimum(a, b), c))).astype(np.int64)
