"""Normalisation into the unit-sphere frame of DeepSDF (DESIGN §4.1).

``x_norm = (x - center) * scale``: the bounding-box centre goes to the origin and
the bounding sphere around it gets radius ``1 / margin``.
"""

from __future__ import annotations

from typing import Any, Mapping, NamedTuple

import numpy as np

from genanalysis.errors import InputError, WorkspaceError


class Normalization(NamedTuple):
    """``x_norm = (x - center) * scale``.

    Attributes
    ----------
    center : (3,) float64
        Bounding-box centre, input units.
    scale : float
        Factor from input units to normalised units.
    """

    center: np.ndarray
    scale: float


def normalization(points: np.ndarray, margin: float = 1.03) -> Normalization:
    """Centre and scale that map ``points`` into the sphere of radius ``1 / margin``.

    Parameters
    ----------
    points : (n, 3) float array
        Mesh vertices or point-cloud points, input units.
    margin : float
        The bounding sphere (around the bounding-box centre) gets radius ``1 / margin``.

    Returns
    -------
    Normalization
        ``center`` (3,) float64 and ``scale`` (float).
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise InputError(f"points must be a non-empty (n, 3) array, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("points have non-finite (NaN or inf) coordinates")
    if not margin > 0:
        raise InputError(f"margin must be positive, got {margin}")
    center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = float(np.linalg.norm(points - center, axis=1).max())
    if not radius > 0:
        raise InputError("all points coincide (zero extent): cannot normalise")
    return Normalization(center, 1.0 / (margin * radius))


def normalize(points: np.ndarray, norm: Normalization) -> np.ndarray:
    """Input units -> normalised frame: ``(points - center) * scale``, (n, 3) float64."""
    return (np.asarray(points, dtype=np.float64) - norm.center) * norm.scale


def denormalize(points: np.ndarray, norm: Normalization) -> np.ndarray:
    """Normalised frame -> input units: ``points / scale + center``, (n, 3) float64."""
    return np.asarray(points, dtype=np.float64) / norm.scale + norm.center


def record_normalization(record: Mapping[str, Any]) -> Normalization:
    """The normalisation stored in a shapes.json record (``center``, ``scale``)."""
    if record.get("center") is None or record.get("scale") is None:
        raise WorkspaceError(f"shape {record.get('id')!r} has no stored center/scale")
    return Normalization(np.asarray(record["center"], np.float64), float(record["scale"]))


def to_frame(record: Mapping[str, Any], points: np.ndarray) -> np.ndarray:
    """A shape's input-unit points in its normalised frame, by its shapes.json record, (n, 3) float64."""
    return normalize(points, record_normalization(record))


def from_frame(record: Mapping[str, Any], points: np.ndarray) -> np.ndarray:
    """Points of a shape's normalised frame back in its input units, (n, 3) float64."""
    return denormalize(points, record_normalization(record))
