"""The shape record that every reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Shape:
    """One shape of a collection, in its input coordinates.

    Attributes
    ----------
    id : str
        Unique within its collection (file stem, or ``<synset>/<model_id>``-like ids
        with ``/`` replaced by ``_`` so they are valid file names).
    points : (n, 3) float64
        Mesh vertices, or the points of a point cloud.
    faces : (m, 3) int64 or None
        Triangles (None for a point cloud).
    normals : (n, 3) float64 or None
        Per-point (or per-vertex) unit normals when the source has them.
    labels : (m,) or (n,) int64 or None
        Part labels per face (meshes) or per point (point clouds), as in the source
        file (``label_base`` says whether 0- or 1-based); -1 marks unlabelled.
    label_names : dict[int, str]
        Part id -> name where the source names parts.
    category : str or None
    source : str
        Path of the file it was read from.
    format : str
        Reader name, e.g. ``"mesh"``, ``"shapenetpart"``, ``"psb"``, ``"bsrc"``.
    extra : dict
        Source-specific data (PSB's several segmentations, BSRC regions, keypoints,
        procedural ground truth ...).
    label_base : int or None
        Smallest label id the source's numbering uses (0 or 1); None without labels.
    """

    id: str
    points: np.ndarray
    faces: np.ndarray | None = None
    normals: np.ndarray | None = None
    labels: np.ndarray | None = None
    label_names: dict[int, str] = field(default_factory=dict)
    category: str | None = None
    source: str = ""
    format: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    label_base: int | None = None

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None

    def __repr__(self) -> str:
        kind = f"{len(self.faces)} faces" if self.is_mesh else "point cloud"
        return (f"Shape(id={self.id!r}, {len(self.points)} points, {kind}, "
                f"category={self.category!r}, format={self.format!r})")
