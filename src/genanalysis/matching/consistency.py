"""Correspondences made consistent across a pair's two directions and smooth over the source.

Stage III's points are excellent where the latent path between two shapes keeps their
topology and far off where it grows or removes a handle (chair arms, slatted backs). Two
checks find and mend those points without ground truth (``match.correspondence``):

- ``"round-trip"``: a source sample whose round trip source -> target -> source lands
  farther than ``tol`` from where it started takes frame-nn's point instead (the nearest
  target sample in the common normalised frame) (:func:`round_trip_fallback`);
- ``"consistent"`` (default): the same check, the replaced points taken to the closest point
  of the target surface, then the displacement field y - x smoothed over the source, by
  moving each sample by the least-squares affine displacement field of its nearest source
  samples (``smoother="affine"``, :func:`affine_smoothing`; the method's as-affine-as-possible
  prior, read locally) or by their median displacement (``"median"``), and projecting the
  moved sample back onto the target surface, ``passes`` times; a move that would leave
  the target surface keeps the point it had. The confidence of each correspondence is then
  how close its source sample lies to the target surface in the common frame
  (``2 ** -(d / confidence_distance) ** 2``): on aligned collections a part the target lacks
  lies away from it (:func:`consistent_correspondence`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.aaap.neighbors import mean_spacing
from genanalysis.errors import InputError

Projector = Callable[[np.ndarray], np.ndarray]
"""(n, 3) points -> (n, 3) closest points of the target surface (same frame)."""


def _check_pair(A: np.ndarray, B: np.ndarray, forward: dict, backward: dict | None) -> None:
    f = np.asarray(forward["nearest"])
    if f.shape != (len(A),) or (f.size and (f.min() < 0 or f.max() >= len(B))):
        raise InputError(f"the match does not fit the samples ({f.shape} for {len(A)} / {len(B)} samples)")
    if backward is not None:
        g = np.asarray(backward["nearest"])
        if g.shape != (len(B),) or (g.size and (g.min() < 0 or g.max() >= len(A))):
            raise InputError(f"the match back does not fit the samples ({g.shape} for {len(B)} / {len(A)} samples)")


def round_trip_distance(source_samples: np.ndarray, forward_nearest: np.ndarray,
                        backward_nearest: np.ndarray) -> np.ndarray:
    """(n_a,) distance from each source sample to where its round trip a -> b -> a ends.

    forward_nearest : (n_a,) target sample of each source sample; backward_nearest : (n_b,)
    source sample of each target sample.
    """
    A = np.asarray(source_samples, np.float64)
    f = np.asarray(forward_nearest, np.int64)
    g = np.asarray(backward_nearest, np.int64)
    return np.linalg.norm(A - A[g[f]], axis=1)


def round_trip_fallback(source_samples: np.ndarray, target_samples: np.ndarray, forward: dict[str, np.ndarray],
                        backward: dict[str, np.ndarray], tol: float) -> dict[str, np.ndarray]:
    """Source samples whose round trip a -> b -> a misses take frame-nn's point (``"round-trip"``).

    The round trip of source sample i is the source sample that the backward match assigns
    to i's forward nearest target sample; where it lands farther than ``tol`` (normalised
    frame) from i, the forward match is replaced by the nearest target sample in the common
    frame. Such points keep their weight.

    Parameters
    ----------
    source_samples : (n_a, 3), target_samples : (n_b, 3) analysis samples, normalised frames.
    forward, backward : match arrays a -> b and b -> a (``nearest``; forward also
        ``source_points``, ``target_points``, ``weight``).
    tol : float >= 0.

    Returns
    -------
    dict with ``source_points`` (n_a, 3), ``target_points`` (n_a, 3), ``nearest`` (n_a,) int64,
    ``weight`` (n_a,) and ``replaced`` (n_a,) bool.
    """
    A = np.asarray(source_samples, np.float64)
    B = np.asarray(target_samples, np.float64)
    _check_pair(A, B, forward, backward)
    replaced = round_trip_distance(A, forward["nearest"], backward["nearest"]) > tol
    nearest = np.asarray(forward["nearest"], np.int64).copy()
    points = np.asarray(forward["target_points"], np.float64).copy()
    if replaced.any():
        frame = cKDTree(B).query(A[replaced])[1].astype(np.int64)
        nearest[replaced] = frame
        points[replaced] = B[frame]
    return {"source_points": np.asarray(forward["source_points"], np.float64), "target_points": points,
            "nearest": nearest, "weight": np.asarray(forward["weight"], np.float64), "replaced": replaced}


def consistent_correspondence(source_samples: np.ndarray, target_samples: np.ndarray, forward: dict[str, np.ndarray],
                              backward: dict[str, np.ndarray] | None, project: Projector, tol: float = 0.1,
                              neighbours: int = 20, passes: int = 2, confidence_distance: float = 0.1,
                              agreement_distance: float = 0.0, max_gap: float = 3.0,
                              smoother: str = "median") -> dict[str, np.ndarray]:
    """Stage III's match a -> b, checked by its round trip, smoothed, and given a frame confidence.

    1. Where the match back exists, a source sample whose round trip misses by more than
       ``tol`` takes the closest point of the target surface to it (``project``) instead.
    2. ``passes`` times: each sample moves by the displacement its ``neighbours`` nearest
       source samples (itself included) give it, their least-squares affine displacement field
       (``smoother="affine"``, :func:`affine_smoothing`) or their median displacement y - x
       (``"median"``), and is projected onto the target surface; a point that ends farther
       than ``max_gap`` times the target's mean sample spacing from every target sample keeps
       its point of step 1.
    3. weight = 2 ** -((d / confidence_distance) ** 2 + (e / agreement_distance) ** 2), d the
       distance from the source sample to the closest point of the target surface, e the distance
       between the point of step 2 and Stage III's own point (normalised frame; the second term is
       left out when ``agreement_distance`` is 0). A source sample on a part the target lacks is
       often near the target (d small), but there Stage III's path and its smoothed neighbours
       disagree.

    Parameters
    ----------
    source_samples : (n_a, 3), target_samples : (n_b, 3) analysis samples, normalised frames.
    forward : match a -> b (``target_points`` (n_a, 3), ``nearest`` (n_a,)); backward : match
        b -> a (``nearest`` (n_b,)) or None (no round-trip check).
    project : closest point of the target surface, (m, 3) -> (m, 3).
    tol, confidence_distance : normalised-frame lengths (> 0); agreement_distance : >= 0 (0: off);
    neighbours >= 1; passes >= 0; smoother : "affine" or "median".

    Returns
    -------
    dict with ``source_points``, ``target_points`` (n_a, 3) float64, ``nearest`` (n_a,) int64,
    ``weight`` (n_a,) float64 in (0, 1], ``replaced`` (n_a,) bool (the round trip missed), and
    ``frame_distance`` (d) and ``agreement`` (e), (n_a,) float64 (:func:`frame_confidence`).
    """
    A = np.asarray(source_samples, np.float64)
    B = np.asarray(target_samples, np.float64)
    _check_pair(A, B, forward, backward)
    if smoother not in ("affine", "median"):
        raise InputError(f"smoother must be 'affine' or 'median', got {smoother!r}")
    if len(A) == 0 or len(B) < 2:
        raise InputError(f"too few samples to match ({len(A)} source, {len(B)} target)")
    tree = cKDTree(B)
    gap = max_gap * mean_spacing(tree)

    def on_target(points: np.ndarray, otherwise: np.ndarray) -> np.ndarray:
        projected = np.asarray(project(points), np.float64)
        far = ~np.isfinite(projected).all(axis=1)
        far[~far] = tree.query(projected[~far])[0] > gap
        return np.where(far[:, None], otherwise, projected)

    frame = on_target(A, B[tree.query(A)[1]])
    points = np.asarray(forward["target_points"], np.float64).copy()
    replaced = np.zeros(len(A), bool)
    if backward is not None:
        replaced = round_trip_distance(A, forward["nearest"], backward["nearest"]) > tol
        points[replaced] = frame[replaced]
    checked = points
    knn = cKDTree(A).query(A, min(int(neighbours), len(A)))[1].reshape(len(A), -1)
    for _ in range(int(passes)):
        moved = affine_smoothing(A, points, knn) if smoother == "affine" else A + np.median((points - A)[knn], axis=1)
        points = on_target(moved, checked)
    d = np.linalg.norm(frame - A, axis=1)
    e = np.linalg.norm(points - np.asarray(forward["target_points"], np.float64), axis=1)
    return {"source_points": A, "target_points": points, "nearest": tree.query(points)[1].astype(np.int64),
            "weight": frame_confidence(d, e, confidence_distance, agreement_distance), "replaced": replaced,
            "frame_distance": d, "agreement": e}


def affine_smoothing(source: np.ndarray, points: np.ndarray, neighbours: np.ndarray, ridge: float = 1e-3
                     ) -> np.ndarray:
    """Each source sample moved by the least-squares affine displacement field of its neighbours.

    For sample i with neighbours N (a row of ``neighbours``), (G, c) minimise
    sum_j |c + G^T (x_j - m) - u_j|^2 + ridge * tr(C) / 3 * |G|^2, with u_j = y_j - x_j, m the
    neighbours' mean and C their scatter matrix (the ridge keeps flat or collinear neighbourhoods
    solvable, pulling G towards a pure translation); the result is x_i + c + G^T (x_i - m). An
    affine motion y = M x + t is reproduced exactly when ridge is 0.

    Parameters
    ----------
    source : (n, 3) samples x; points : (n, 3) their current points y (same frame);
    neighbours : (n, k) int indices into source (each row usually holds its own sample);
    ridge : >= 0, in units of tr(C) / 3 (scale-free).

    Returns
    -------
    (n, 3) float64 moved samples.
    """
    X = np.asarray(source, np.float64)
    U = np.asarray(points, np.float64) - X
    idx = np.asarray(neighbours, np.int64)
    Xn, Un = X[idx], U[idx]                                   # (n, k, 3)
    m, c = Xn.mean(axis=1), Un.mean(axis=1)
    Xc, Uc = Xn - m[:, None], Un - c[:, None]
    C = np.einsum("nki,nkj->nij", Xc, Xc)
    lam = ridge * np.trace(C, axis1=1, axis2=2) / 3
    # pinv: neighbours that all coincide (C = 0) give G = 0, a pure translation
    G = np.linalg.pinv(C + lam[:, None, None] * np.eye(3)) @ np.einsum("nki,nkj->nij", Xc, Uc)
    return X + c + np.einsum("ni,nij->nj", X - m, G)


def frame_confidence(frame_distance: np.ndarray, agreement: np.ndarray, confidence_distance: float,
                     agreement_distance: float = 0.0) -> np.ndarray:
    """2 ** -((d / confidence_distance) ** 2 + (e / agreement_distance) ** 2), the second term left out
    when ``agreement_distance`` is 0; (n,) arrays d, e in, (n,) float64 in (0, 1] out."""
    exponent = (np.asarray(frame_distance, np.float64) / confidence_distance) ** 2
    if agreement_distance > 0:
        exponent = exponent + (np.asarray(agreement, np.float64) / agreement_distance) ** 2
    return np.exp2(-exponent)
