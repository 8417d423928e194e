"""Shape COSEG (Wang et al. 2012): original per-face labels, and MeshCNN's per-edge copy.

Original: ``<set>/shapes/<id>.off`` + ``<set>/gt/<id>.seg`` (one 1-based label
per face, in face order).

MeshCNN (Hanocka et al. 2019): ``coseg_<set>/{train,test}/<id>.obj`` +
``seg/<id>.eseg`` (one 1-based label per EDGE) + ``sseg/<id>.seseg`` (soft
labels, one row per edge). The edge order is the one of MeshCNN's
``models/layers/mesh_prepare.py``: faces with zero area, and faces that repeat
a directed edge (``(a, b)`` already met in the same direction), are dropped
(``remove_non_manifolds``); then ``build_gemm`` walks the remaining faces in
file order and numbers each undirected edge the first time it is met, the edges
of face ``(a, b, c)`` taken as ``(a, b), (b, c), (c, a)``. :func:`meshcnn_edges`
reproduces that; on all 146 MeshCNN meshes in the test data no face is dropped
and the edge count equals the ``.eseg`` line count.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io._parse import check_count, read_int_column, read_table
from genanalysis.io.mesh import read_mesh
from genanalysis.io.shape import Shape


class MeshEdges(NamedTuple):
    """Undirected edges of a triangle mesh in MeshCNN's order."""

    edges: np.ndarray
    """(E, 2) int64 vertex ids, smaller first."""
    face_edges: np.ndarray
    """(m, 3) int64 edge ids of each face's edges (a,b), (b,c), (c,a); -1 for dropped faces."""
    kept: np.ndarray
    """(m,) bool, False for faces MeshCNN drops (zero area, repeated directed edge)."""


def meshcnn_edges(vertices: np.ndarray, faces: np.ndarray) -> MeshEdges:
    """MeshCNN's edge numbering of a triangle mesh (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    MeshEdges
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    kept = _meshcnn_kept_faces(vertices, faces)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 3, 2)
    undirected = np.sort(directed, axis=2)
    flat = undirected[kept].reshape(-1, 2)
    n = max(len(vertices), int(faces.max(initial=-1)) + 1)
    _, first, inverse = np.unique(flat[:, 0] * n + flat[:, 1], return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")          # edge ids by first occurrence
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    face_edges = np.full((len(faces), 3), -1, dtype=np.int64)
    face_edges[kept] = rank[inverse.reshape(-1)].reshape(-1, 3)
    return MeshEdges(flat[first[order]].astype(np.int64), face_edges, kept)


def _meshcnn_kept_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """MeshCNN's ``remove_non_manifolds`` face mask."""
    cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 1]])
    nonzero = np.linalg.norm(cross, axis=1) > 0
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    n = max(len(vertices), int(faces.max(initial=-1)) + 1)
    if nonzero.all() and len(np.unique(directed[:, 0] * n + directed[:, 1])) == len(directed):
        return nonzero                                 # nothing to drop: skip the sequential walk
    kept = np.zeros(len(faces), dtype=bool)
    seen: set[tuple[int, int]] = set()
    for i, (a, b, c) in enumerate(faces.tolist()):
        if not nonzero[i]:
            continue
        face_dir = ((a, b), (b, c), (c, a))
        if any(e in seen for e in face_dir):
            continue
        seen.update(face_dir)
        kept[i] = True
    return kept


def edge_to_face_labels(face_edges: np.ndarray, edge_labels: np.ndarray, fill: int = -1) -> np.ndarray:
    """Per-face labels from per-edge labels: the majority of the face's 3 edges.

    When all three differ the first edge's ((a, b)) label is taken. Faces
    without edges (``face_edges`` row of -1) get ``fill``.

    Parameters
    ----------
    face_edges : (m, 3) int edge ids (-1 = none), e.g. ``MeshEdges.face_edges``.
    edge_labels : (E,) int

    Returns
    -------
    (m,) int64
    """
    face_edges = np.asarray(face_edges, dtype=np.int64)
    edge_labels = np.asarray(edge_labels, dtype=np.int64)
    valid = face_edges >= 0
    lab = np.where(valid, edge_labels[np.where(valid, face_edges, 0)], fill)
    a, b, c = lab[:, 0], lab[:, 1], lab[:, 2]
    out = np.where((b == c) & (b != a), b, a)          # b == c outvotes a; otherwise a wins or ties
    return np.where(valid.any(axis=1), out, fill).astype(np.int64)


def face_to_edge_labels(face_edges: np.ndarray, face_labels: np.ndarray, num_edges: int,
                        fill: int = -1) -> np.ndarray:
    """Per-edge labels from per-face labels: the label of the first face (in face order) using the edge.

    Parameters
    ----------
    face_edges : (m, 3) int edge ids (-1 = none)
    face_labels : (m,) int
    num_edges : E

    Returns
    -------
    (E,) int64, ``fill`` for edges no face uses.
    """
    face_edges = np.asarray(face_edges, dtype=np.int64)
    face_labels = np.asarray(face_labels, dtype=np.int64)
    out = np.full(num_edges, fill, dtype=np.int64)
    flat = face_edges.reshape(-1)
    lab = np.repeat(face_labels, 3)
    ok = flat >= 0
    used, first = np.unique(flat[ok], return_index=True)   # first occurrence in face order
    out[used] = lab[ok][first]
    return out


def read_coseg(off_path: str | Path, seg_path: str | Path | None = None, category: str | None = None,
               shape_id: str | None = None) -> Shape:
    """One mesh of the original COSEG format.

    ``seg_path`` defaults to ``../gt/<id>.seg``; ``category`` to the set folder name.

    Returns
    -------
    Shape
        ``labels`` (m,) int64 per face, 1-based as in the file.
    """
    off_path = Path(off_path)
    if seg_path is None:
        seg_path = off_path.parent.parent / "gt" / f"{off_path.stem}.seg"
    shape = read_mesh(off_path, shape_id or off_path.stem)
    labels = check_count(read_int_column(seg_path), len(shape.faces), seg_path, "faces")
    if labels.min() < 0:
        raise InputError("negative label", seg_path)
    shape.labels, shape.label_base, shape.format = labels, 1, "coseg"
    shape.category = category or off_path.parent.parent.name
    shape.extra["label_file"] = str(seg_path)
    return shape


def read_meshcnn(obj_path: str | Path, eseg_path: str | Path | None = None,
                 seseg_path: str | Path | None = None, category: str | None = None,
                 shape_id: str | None = None) -> Shape:
    """One mesh of MeshCNN's COSEG copy, with per-edge labels.

    ``eseg_path`` defaults to ``../../seg/<id>.eseg``, ``seseg_path`` to
    ``../../sseg/<id>.seseg`` (read when present).

    Returns
    -------
    Shape
        ``labels`` (m,) int64 per face, from the edges by :func:`edge_to_face_labels`
        (1-based); ``extra["edges"]`` (E, 2), ``extra["face_edges"]`` (m, 3),
        ``extra["edge_labels"]`` (E,) as in the ``.eseg``, ``extra["soft_edge_labels"]``
        (E, k) float64 from the ``.seseg`` (or absent), ``extra["split"]`` the
        ``train``/``test`` folder.
    """
    obj_path = Path(obj_path)
    set_dir = obj_path.parent.parent
    if eseg_path is None:
        eseg_path = set_dir / "seg" / f"{obj_path.stem}.eseg"
    if seseg_path is None and (set_dir / "sseg" / f"{obj_path.stem}.seseg").is_file():
        seseg_path = set_dir / "sseg" / f"{obj_path.stem}.seseg"
    shape = read_mesh(obj_path, shape_id or obj_path.stem)
    edges = meshcnn_edges(shape.points, shape.faces)
    edge_labels = check_count(read_int_column(eseg_path, "edge label file"), len(edges.edges), eseg_path, "edges")
    shape.extra.update(edges=edges.edges, face_edges=edges.face_edges, edge_labels=edge_labels,
                       split=obj_path.parent.name, label_file=str(eseg_path))
    if seseg_path is not None:
        soft = read_table(seseg_path, None, "soft label file")
        shape.extra["soft_edge_labels"] = check_count(soft, len(edges.edges), seseg_path, "edges")
    shape.labels = edge_to_face_labels(edges.face_edges, edge_labels)
    shape.label_base, shape.format = 1, "coseg-meshcnn"
    shape.category = category or set_dir.name
    return shape
