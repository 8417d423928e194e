"""Colourings of point sets: part labels, scalars, correspondence (xyz) colours.

Every function returns a :class:`Coloring`: RGB in [0, 1] per item, plus the
scalar bar to draw beside the picture when the colours encode a number.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError

#: Fixed part palette (matplotlib tab10 then tab20's light tones): label k has
#: colour ``PALETTE[k % len(PALETTE)]`` in every picture of every report.
PALETTE = np.array([
    [0.122, 0.467, 0.706], [1.000, 0.498, 0.055], [0.173, 0.627, 0.173], [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741], [0.549, 0.337, 0.294], [0.890, 0.467, 0.761], [0.498, 0.498, 0.498],
    [0.737, 0.741, 0.133], [0.090, 0.745, 0.812], [0.682, 0.780, 0.910], [1.000, 0.733, 0.471],
    [0.596, 0.875, 0.541], [1.000, 0.596, 0.588], [0.773, 0.690, 0.835], [0.769, 0.612, 0.580],
    [0.969, 0.714, 0.824], [0.780, 0.780, 0.780], [0.859, 0.859, 0.553], [0.620, 0.855, 0.898],
])

#: Colour of items without a value (unlabelled, unmatched): light grey.
MISSING = np.array([0.85, 0.85, 0.85])

#: Neutral surface colour of uncoloured renders.
NEUTRAL = np.array([0.62, 0.68, 0.78])


class ScalarBar(NamedTuple):
    """What a colour bar beside the picture shows."""

    vmin: float
    vmax: float
    cmap: str
    label: str


class Coloring(NamedTuple):
    """Colours of n items and, when they encode a scalar, its bar."""

    rgb: np.ndarray  # (n, 3) float64 in [0, 1]
    scalar_bar: ScalarBar | None = None


def label_colors(labels: np.ndarray) -> Coloring:
    """Palette colour per integer label; negative labels (unlabelled) are grey.

    Parameters
    ----------
    labels : (n,) integer array

    Returns
    -------
    Coloring with rgb (n, 3).
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or not (np.issubdtype(labels.dtype, np.integer) or labels.size == 0):
        raise InputError(f"labels must be a 1-D integer array, got shape {labels.shape} dtype {labels.dtype}")
    labels = labels.astype(np.int64)
    rgb = PALETTE[np.mod(labels, len(PALETTE))]
    rgb[labels < 0] = MISSING
    return Coloring(rgb)


def scalar_colors(values: np.ndarray, vmin: float | None = None, vmax: float | None = None,
                  cmap: str = "viridis", label: str = "") -> Coloring:
    """Colour map of a scalar per item (NaN -> grey), with its bar.

    Parameters
    ----------
    values : (n,) float array
    vmin, vmax : float, optional
        Range of the colour map (default: finite min / max of ``values``).
    cmap : str
        Matplotlib colour map name.
    label : str
        Caption of the scalar bar.
    """
    import matplotlib

    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1:
        raise InputError(f"values must be 1-D, got shape {values.shape}")
    finite = np.isfinite(values)
    lo = float(values[finite].min()) if vmin is None and finite.any() else float(vmin if vmin is not None else 0.0)
    hi = float(values[finite].max()) if vmax is None and finite.any() else float(vmax if vmax is not None else 1.0)
    if not hi > lo:
        hi = lo + 1.0
    t = np.clip((values - lo) / (hi - lo), 0.0, 1.0)
    rgb = np.asarray(matplotlib.colormaps[cmap](np.where(finite, t, 0.0)))[:, :3]
    rgb[~finite] = MISSING
    return Coloring(rgb, ScalarBar(lo, hi, cmap, label))


def xyz_colors(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Coloring:
    """Correspondence colouring: colour = position normalised to the box [lo, hi].

    Parameters
    ----------
    points : (n, 3) float array
    lo, hi : (3,) float arrays
        Corners of the common box (the same for every shape of a collection).
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (n, 3), got shape {points.shape}")
    lo = np.asarray(lo, dtype=np.float64)
    span = np.maximum(np.asarray(hi, dtype=np.float64) - lo, 1e-12)
    return Coloring(np.clip((points - lo) / span, 0.0, 1.0))


def transfer_colors(rgb: np.ndarray, nearest: np.ndarray, n_target: int,
                    weight: np.ndarray | None = None) -> tuple[Coloring, np.ndarray]:
    """Carry source colours to the target samples through a match.

    Each target sample j takes the (weighted) mean colour of the source samples i
    with ``nearest[i] == j``; target samples no source sample reaches are grey.

    Parameters
    ----------
    rgb : (n, 3) float array
        Colours of the source samples.
    nearest : (n,) integer array
        Index of the target sample matched to each source sample, in [0, n_target).
    n_target : int
        Number of target samples.
    weight : (n,) float array, optional
        Confidence per source sample (default: all 1).

    Returns
    -------
    (Coloring with rgb (n_target, 3), covered: (n_target,) bool)
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    nearest = np.asarray(nearest)
    if nearest.shape != (len(rgb),) or not np.issubdtype(nearest.dtype, np.integer):
        raise InputError(f"nearest must be ({len(rgb)},) integers, got shape {nearest.shape} dtype {nearest.dtype}")
    if len(nearest) and (nearest.min() < 0 or nearest.max() >= n_target):
        raise InputError(f"nearest indices must lie in [0, {n_target}), got [{nearest.min()}, {nearest.max()}]")
    w = np.ones(len(rgb)) if weight is None else np.clip(np.nan_to_num(np.asarray(weight, np.float64)), 0, None)
    w = w + 1e-12  # a sample reached only by zero-weight sources still takes their colour
    total = np.bincount(nearest, weights=w, minlength=n_target)
    out = np.stack([np.bincount(nearest, weights=w * rgb[:, c], minlength=n_target) for c in range(3)], axis=1)
    covered = total > 0
    out[covered] /= total[covered, None]
    out[~covered] = MISSING
    return Coloring(out), covered
