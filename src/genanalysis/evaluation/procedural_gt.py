"""Correspondence scores against procedural ground truth, ``procedural-gt`` (DESIGN §9).

On procedural shapes every source sample knows its part instance and part-local
coordinates, so its true match on the target is known, or known to be absent (the
part does not exist there). For one source -> target pair this gives the mean
correspondence error over samples whose true match exists, normalised by the target's
bounding-box diagonal, and how often the confidence weight exceeds 0.5 on samples of
shared parts (should be high) and of absent parts (should be low).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.checks import as_points, as_weights


class ProceduralResult(NamedTuple):
    """Scores of one pair (or of several pooled by :func:`pool_procedural`).

    Attributes
    ----------
    mean_error : float
        Mean over samples with a true match of |predicted - true| / diagonal
        (NaN when no sample has one).
    confident_shared : float
        Fraction of samples with a true match whose weight > threshold (NaN if none).
    confident_absent : float
        Fraction of samples without a true match whose weight > threshold (NaN if none).
    n_shared, n_absent : int
    errors : (n,) float64
        Normalised error per sample, NaN where the true match is absent.
    """

    mean_error: float
    confident_shared: float
    confident_absent: float
    n_shared: int
    n_absent: int
    errors: np.ndarray


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else float("nan")


def procedural_gt(pred_points: np.ndarray, true_points: np.ndarray, weights: np.ndarray,
                  target_points: np.ndarray, threshold: float = 0.5) -> ProceduralResult:
    """``procedural-gt`` for one source -> target pair.

    Parameters
    ----------
    pred_points : (n, 3) float
        Predicted point on the target of each source sample.
    true_points : (n, 3) float
        True match of each sample; a row of NaN where its part is absent on the target.
    weights : (n,) float
        Confidence weight of each predicted match.
    target_points : (m, 3) float
        Points of the target surface, for its bounding-box diagonal.
    threshold : float
        Weight above which a match counts as confident (0.5).

    Returns
    -------
    ProceduralResult
    """
    pred = as_points(pred_points, "pred_points")
    true = as_points(true_points, "true_points", allow_nan=True)
    if len(true) != len(pred):
        raise InputError(f"true_points has {len(true)} rows but pred_points has {len(pred)}")
    w = as_weights(weights, len(pred), "weights")
    tgt = as_points(target_points, "target_points")
    if len(tgt) == 0:
        raise InputError("target_points is empty")
    nan = np.isnan(true)
    if np.any(nan.any(axis=1) & ~nan.all(axis=1)):
        raise InputError("true_points has rows that are partly NaN: a row is a point or all NaN")
    diagonal = float(np.linalg.norm(tgt.max(axis=0) - tgt.min(axis=0)))
    if not diagonal > 0:
        raise InputError("target_points has a zero bounding box")
    shared = ~nan[:, 0]
    errors = np.full(len(pred), np.nan)
    errors[shared] = np.linalg.norm(pred[shared] - true[shared], axis=1) / diagonal
    confident = w > threshold
    return ProceduralResult(
        mean_error=_mean(errors[shared]),
        confident_shared=_mean(confident[shared].astype(np.float64)),
        confident_absent=_mean(confident[~shared].astype(np.float64)),
        n_shared=int(shared.sum()),
        n_absent=int((~shared).sum()),
        errors=errors,
    )


def pool_procedural(results: Sequence[ProceduralResult]) -> ProceduralResult:
    """Pool the samples of several pairs (each sample counts once; errors concatenated).

    The fractions are recomputed from the pairs' counts, so a pair with more samples
    weighs more; ``errors`` is the concatenation over pairs.
    """
    if len(results) == 0:
        raise InputError("results is empty: nothing to pool")
    n_shared = sum(r.n_shared for r in results)
    n_absent = sum(r.n_absent for r in results)

    def pooled(attr: str, count: str, total: int) -> float:
        if total == 0:
            return float("nan")
        return float(sum(getattr(r, attr) * getattr(r, count) for r in results if getattr(r, count)) / total)

    return ProceduralResult(
        mean_error=pooled("mean_error", "n_shared", n_shared),
        confident_shared=pooled("confident_shared", "n_shared", n_shared),
        confident_absent=pooled("confident_absent", "n_absent", n_absent),
        n_shared=n_shared,
        n_absent=n_absent,
        errors=np.concatenate([r.errors for r in results]),
    )
