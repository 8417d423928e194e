"""Colourings of point sets: part labels, scalars, correspondence (xyz) colours.

Every function returns a :class:`Coloring`: RGB in [0, 1] per item, plus the
scalar bar to draw beside the picture when the colours encode a number.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io.writers import PALETTE as PLY_PALETTE

#: Fixed part palette, in [0, 1]: label k has colour ``PALETTE[k % len(PALETTE)]`` in every
#: picture, report and PLY (the palette of ``genanalysis.io.writers``).
PALETTE = np.asarray(PLY_PALETTE, dtype=np.float64) / 255.0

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
    """Colours of n items and, when they encode a scalar, its bar; when they encode
    categories, the legend (name, rgb) of each."""

    rgb: np.ndarray  # (n, 3) float64 in [0, 1]
    scalar_bar: ScalarBar | None = None
    legend: tuple[tuple[str, tuple[float, float, float]], ...] = ()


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
    legend = tuple((f"part {k}" if k >= 0 else "unlabelled",
                    tuple(float(c) for c in (PALETTE[k % len(PALETTE)] if k >= 0 else MISSING)))
                   for k in np.unique(labels).tolist())
    return Coloring(rgb, legend=legend)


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


def carry_colors(rgb: np.ndarray, carried: np.ndarray, target: np.ndarray,
                 max_distance: float | None = None) -> tuple[Coloring, np.ndarray]:
    """Carry source colours to the target's own samples through a match.

    Source sample i was carried to ``carried[i]`` on the target; each target sample
    takes the colour of the carried point nearest to it, or grey when that point is
    farther than ``max_distance`` (the part of the target no source sample reached).

    Parameters
    ----------
    rgb : (n, 3) float array
        Colours of the source samples.
    carried : (n, 3) float array
        Where the match puts each source sample on the target.
    target : (m, 3) float array
        The target's samples.
    max_distance : float, optional
        Default: 3 times the median distance between a target sample and its
        nearest other target sample.

    Returns
    -------
    (Coloring with rgb (m, 3), covered: (m,) bool)
    """
    from scipy.spatial import cKDTree

    rgb = np.asarray(rgb, dtype=np.float64)
    carried = np.asarray(carried, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if carried.ndim != 2 or carried.shape != (len(rgb), 3):
        raise InputError(f"carried points must be ({len(rgb)}, 3), got shape {carried.shape}")
    if target.ndim != 2 or target.shape[1] != 3:
        raise InputError(f"target points must be (m, 3), got shape {target.shape}")
    out = np.tile(MISSING, (len(target), 1))
    if len(carried) == 0 or len(target) == 0:
        return Coloring(out), np.zeros(len(target), dtype=bool)
    if max_distance is None:
        if len(target) > 1:
            spacing, _ = cKDTree(target).query(target, k=2)
            max_distance = 3.0 * float(np.median(spacing[:, 1]))
        else:
            max_distance = np.inf
    d, i = cKDTree(carried).query(target)
    covered = d <= max_distance
    out[covered] = rgb[i[covered]]
    return Coloring(out), covered
