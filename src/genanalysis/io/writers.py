"""Writers: PLY with per-vertex or per-face labels and colours, NPZ arrays (both atomic)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from genanalysis.io.shape import Shape
from genanalysis.workspace import atomic_path

#: The part palette of every PLY and picture (matplotlib's tab10, then tab20's light tones);
#: label ``l >= 0`` gets ``PALETTE[l % len(PALETTE)]`` (``genanalysis.viz.colors`` uses it too).
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
    (196, 156, 148), (247, 182, 210), (199, 199, 199), (219, 219, 141), (158, 218, 229),
)
#: Colour of negative labels (unlabelled).
UNLABELLED = (40, 40, 40)


def label_colors(labels: np.ndarray) -> np.ndarray:
    """(n,) int labels -> (n, 3) uint8 RGB from :data:`PALETTE` (:data:`UNLABELLED` for labels < 0)."""
    labels = np.asarray(labels, dtype=np.int64)
    pal = np.array(PALETTE, dtype=np.uint8)
    out = pal[np.mod(labels, len(pal))]
    out[labels < 0] = UNLABELLED
    return out


def write_ply(path: str | Path, points: np.ndarray, faces: np.ndarray | None = None, *,
              normals: np.ndarray | None = None, labels: np.ndarray | None = None,
              label_on: Literal["vertex", "face"] = "vertex", colors: np.ndarray | None = None,
              binary: bool = True) -> None:
    """Write a mesh or point cloud as PLY, atomically.

    Parameters
    ----------
    path : output ``.ply`` file (parent folders are created).
    points : (n, 3) float, written as double.
    faces : (m, 3) int or None.
    normals : (n, 3) float or None (``nx ny nz``).
    labels : (n,) or (m,) int or None, stored as an int ``label`` property of
        the vertices or faces (``label_on``), and coloured with :func:`label_colors`
        unless ``colors`` is given.
    colors : (n,) or (m,) x 3 uint8 explicit colours of the ``label_on`` element.
    binary : binary little-endian (default) or ASCII.
    """
    from plyfile import PlyData, PlyElement


    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (n, 3), got {points.shape}")
    n = len(points)
    if faces is not None:
        faces = np.asarray(faces, dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or (faces.size and (faces.min() < 0 or faces.max() >= n)):
            raise ValueError("faces must be (m, 3) indices into points")
    if label_on not in ("vertex", "face"):
        raise ValueError(f"label_on must be 'vertex' or 'face', not {label_on!r}")
    if label_on == "face" and faces is None:
        raise ValueError("label_on='face' needs faces")
    count = n if label_on == "vertex" else len(faces)
    if labels is not None:
        labels = np.asarray(labels, dtype=np.int64)
        if labels.shape != (count,):
            raise ValueError(f"labels must have shape ({count},) for label_on={label_on!r}, got {labels.shape}")
        if colors is None:
            colors = label_colors(labels)
    if colors is not None:
        colors = np.asarray(colors, dtype=np.uint8)
        if colors.shape != (count, 3):
            raise ValueError(f"colors must have shape ({count}, 3), got {colors.shape}")

    vdesc = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != (n, 3):
            raise ValueError(f"normals must be ({n}, 3), got {normals.shape}")
        vdesc += [("nx", "f8"), ("ny", "f8"), ("nz", "f8")]
    on_vertex = label_on == "vertex"
    if colors is not None and on_vertex:
        vdesc += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if labels is not None and on_vertex:
        vdesc += [("label", "i4")]
    vert = np.empty(n, dtype=vdesc)
    vert["x"], vert["y"], vert["z"] = points.T
    if normals is not None:
        vert["nx"], vert["ny"], vert["nz"] = normals.T
    if colors is not None and on_vertex:
        vert["red"], vert["green"], vert["blue"] = colors.T
    if labels is not None and on_vertex:
        vert["label"] = labels
    elements = [PlyElement.describe(vert, "vertex")]
    if faces is not None:
        fdesc = [("vertex_indices", "i4", (3,))]
        if colors is not None and not on_vertex:
            fdesc += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        if labels is not None and not on_vertex:
            fdesc += [("label", "i4")]
        fdata = np.empty(len(faces), dtype=fdesc)
        fdata["vertex_indices"] = faces
        if colors is not None and not on_vertex:
            fdata["red"], fdata["green"], fdata["blue"] = colors.T
        if labels is not None and not on_vertex:
            fdata["label"] = labels
        elements.append(PlyElement.describe(fdata, "face", len_types={"vertex_indices": "u1"},
                                            val_types={"vertex_indices": "i4"}))
    with atomic_path(path) as tmp:
        PlyData(elements, text=not binary).write(str(tmp))


def write_shape_ply(path: str | Path, shape: Shape, labels: np.ndarray | None = None, binary: bool = True) -> None:
    """Write a :class:`Shape` (or its points with other ``labels``) as PLY.

    Labels of a mesh go on the faces when there is one per face, else on the vertices.
    """
    labels = shape.labels if labels is None else np.asarray(labels)
    label_on = "vertex"
    if shape.faces is not None and labels is not None and len(labels) == len(shape.faces) \
            and shape.extra.get("label_on") != "vertex":
        label_on = "face"
    write_ply(path, shape.points, shape.faces, normals=shape.normals, labels=labels, label_on=label_on,
              binary=binary)
