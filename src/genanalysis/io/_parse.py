"""Checked parsing of the small text and array files the readers share.

Every function raises :class:`~genanalysis.errors.InputError` naming the file and
the problem; none returns partly parsed data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genanalysis.errors import InputError


def require_file(path: str | Path, what: str = "file") -> Path:
    """``path`` as a Path; InputError if it is not an existing file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} not found", path)
    if not path.is_file():
        raise InputError(f"{what} is not a file", path)
    return path


def read_text(path: str | Path, what: str = "file") -> str:
    """Whole file as text (UTF-8, undecodable bytes rejected)."""
    path = require_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what} is not a text file", path) from None
    except OSError as err:
        raise InputError(f"cannot read {what}: {err.strerror or err}", path) from None
    if not text.strip():
        raise InputError(f"empty {what}", path)
    return text


def read_table(path: str | Path, ncols: int | None = None, what: str = "file",
               min_cols: int | None = None) -> np.ndarray:
    """Whitespace-separated numbers, one row per non-empty line.

    Parameters
    ----------
    path : file to read.
    ncols : exact number of columns expected (None: the first line's count).
    min_cols : with ``ncols=None``, the fewest columns accepted.

    Returns
    -------
    (rows, ncols) float64
    """
    text = read_text(path, what)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    first = len(lines[0].split())
    cols = first if ncols is None else ncols
    if min_cols is not None and cols < min_cols:
        raise InputError(f"expected at least {min_cols} numbers per line, line 1 has {first}", path)
    tokens = text.split()
    if len(tokens) != cols * len(lines):
        for i, ln in enumerate(lines):
            if len(ln.split()) != cols:
                raise InputError(f"expected {cols} numbers per line, line {i + 1} has {len(ln.split())}", path)
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise InputError(f"not a number: {bad[:40]!r}", path) from None
    return values.reshape(len(lines), cols)


def read_int_column(path: str | Path, what: str = "label file") -> np.ndarray:
    """One integer per line (``2`` or ``2.0`` accepted), as (n,) int64."""
    values = read_table(path, 1, what)[:, 0]
    return to_int_labels(values, path)


def to_int_labels(values: np.ndarray, path: str | Path) -> np.ndarray:
    """Float labels -> int64; InputError if any is not a finite integer."""
    values = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise InputError("labels contain NaN or infinite values", path)
    ints = np.rint(values)
    if np.any(np.abs(values - ints) > 1e-6):
        raise InputError("labels are not integers", path)
    return ints.astype(np.int64)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def check_points(points: np.ndarray, path: str | Path, what: str = "coordinates") -> np.ndarray:
    """(n, 3) finite float64 with n > 0, else InputError."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{what} have shape {points.shape}, expected (n, 3)", path)
    if len(points) == 0:
        raise InputError("no points / vertices", path)
    if not np.all(np.isfinite(points)):
        bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise InputError(f"NaN or infinite {what} (first at row {bad})", path)
    return points


def check_faces(faces: np.ndarray, num_vertices: int, path: str | Path) -> np.ndarray:
    """(m, 3) int64 triangles indexing ``num_vertices`` vertices, else InputError."""
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"faces have shape {faces.shape}, expected (m, 3) triangles", path)
    if faces.size and not np.issubdtype(faces.dtype, np.integer):
        if np.any(faces != np.rint(faces)):
            raise InputError("face indices are not integers", path)
    faces = faces.astype(np.int64)
    if faces.size and (faces.min() < 0 or faces.max() >= num_vertices):
        raise InputError(f"face index out of range 0..{num_vertices - 1}", path)
    return faces


def check_count(labels: np.ndarray, expected: int, label_path: str | Path, what: str) -> np.ndarray:
    """InputError unless ``len(labels) == expected`` (what: 'faces', 'points', 'edges')."""
    if len(labels) != expected:
        raise InputError(f"{len(labels)} labels for {expected} {what}", label_path)
    return labels
