"""Array argument checks shared by transfer and the evaluation protocols (raise ``InputError``, one line each)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from genanalysis.errors import InputError


def as_labels(values, name: str) -> np.ndarray:
    """Return ``values`` as a 1-D int64 array; float input must hold whole numbers.

    Parameters
    ----------
    values : array_like, (n,)
        Integer labels (ShapeNetPart's normal layout stores them as floats, e.g. ``47.0``).
    name : str
        Argument name used in the error message.
    """
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise InputError(f"{name} must be a 1-D array of labels, got shape {arr.shape}")
    if arr.dtype.kind in "iub":
        return arr.astype(np.int64, copy=False)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise InputError(f"{name} holds non-integer labels")
        return arr.astype(np.int64)
    raise InputError(f"{name} must hold integer labels, got dtype {arr.dtype}")


def as_points(values, name: str, allow_nan: bool = False) -> np.ndarray:
    """Return ``values`` as an (n, 3) float64 array, finite unless ``allow_nan``."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must be an (n, 3) array of points, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if allow_nan:
        bad &= ~np.isnan(arr)
    if np.any(bad):
        raise InputError(f"{name} holds non-finite coordinates")
    return arr


def as_weights(values, n: int, name: str) -> np.ndarray:
    """Return ``values`` as an (n,) float64 array of finite, non-negative weights."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{name} must be finite and non-negative")
    return arr


def same_length(a: Sequence, b: Sequence, name_a: str, name_b: str) -> None:
    """Raise unless the two per-shape lists have the same (non-zero) length."""
    if len(a) != len(b):
        raise InputError(f"{name_a} has {len(a)} shapes but {name_b} has {len(b)}")
    if len(a) == 0:
        raise InputError(f"{name_a} is empty: nothing to evaluate")


def label_pairs(pred: Sequence, gt: Sequence, name_pred: str, name_gt: str,
                item: str = "shape") -> list[tuple[np.ndarray, np.ndarray]]:
    """Validated (predicted, true) label arrays of each shape: same count of shapes, integer
    labels, the same (non-zero) number of elements per shape."""
    same_length(pred, gt, name_pred, name_gt)
    out = []
    for s, (p, g) in enumerate(zip(pred, gt)):
        p, g = as_labels(p, f"{name_pred}[{s}]"), as_labels(g, f"{name_gt}[{s}]")
        if p.shape != g.shape:
            raise InputError(f"{item} {s}: {name_pred} has {p.size} labels but {name_gt} has {g.size}")
        if p.size == 0:
            raise InputError(f"{item} {s}: no labelled elements")
        out.append((p, g))
    return out


def part_list(parts, name: str = "parts") -> np.ndarray:
    """Return ``parts`` as a non-empty 1-D int64 array of distinct labels."""
    arr = as_labels(parts, name)
    if arr.size == 0:
        raise InputError(f"{name} is empty")
    if np.unique(arr).size != arr.size:
        raise InputError(f"{name} lists a label twice: {arr.tolist()}")
    return arr


def index_in(labels: np.ndarray, parts: np.ndarray, name: str) -> np.ndarray:
    """Position of each label in ``parts``; raise naming the first label not in it."""
    order = np.argsort(parts, kind="stable")
    sorted_parts = parts[order]
    pos = np.clip(np.searchsorted(sorted_parts, labels), 0, len(parts) - 1)
    found = sorted_parts[pos] == labels
    if not np.all(found):
        bad = labels[~found][0]
        raise InputError(f"{name} has label {int(bad)}, not one of the parts {parts.tolist()}")
    return order[pos]
