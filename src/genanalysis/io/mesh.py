"""Generic mesh and point-cloud files: OFF, STL (trimesh), PLY (plyfile) and OBJ.

Vertex and face order are kept exactly as in the file (trimesh with
``process=False``), so per-face or per-vertex label files written for the
original file stay aligned. OBJ is parsed here (``v`` and ``f`` lines only):
trimesh's OBJ loader splits vertices by texture coordinates, which renumbers them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io._parse import check_faces, check_points, read_text, require_file, to_int_labels
from genanalysis.io.shape import Shape

#: file suffixes :func:`read_mesh` reads.
MESH_SUFFIXES = (".obj", ".off", ".stl", ".ply")
#: scene formats :func:`read_triangles` also reads (flattened to one mesh by trimesh), e.g. ground truth.
SCENE_SUFFIXES = (".glb", ".gltf")


def read_mesh(path: str | Path, shape_id: str | None = None) -> Shape:
    """Read a triangle mesh (or a PLY point cloud) with vertex/face order kept.

    Parameters
    ----------
    path : ``.obj``, ``.off``, ``.stl`` or ``.ply`` file.
    shape_id : id of the record (default: the file stem).

    Returns
    -------
    Shape
        ``points`` (n, 3) float64 vertices; ``faces`` (m, 3) int64 or None for a
        PLY without faces; ``normals`` only where a PLY stores ``nx ny nz``;
        ``labels`` from a PLY ``label`` property (per face if the faces have one,
        else per vertex); ``extra["colors"]`` (n, 3) uint8 for coloured PLYs.
    """
    path = require_file(path, "mesh file")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"unknown mesh format {suffix or '(no suffix)'!r} (known: {' '.join(MESH_SUFFIXES)})", path)
    if path.stat().st_size == 0:
        raise InputError("empty mesh file", path)
    if suffix == ".ply":
        return _read_ply(path, shape_id or path.stem)
    if suffix == ".obj":
        return _read_obj(path, shape_id or path.stem)
    if suffix == ".off":
        fast = _read_off_simple(read_text(path, "mesh file"))
        if fast is not None:
            points = check_points(fast[0], path, "vertex coordinates")
            return Shape(id=shape_id or path.stem, points=points, faces=check_faces(fast[1], len(points), path),
                         source=str(path), format="mesh")
    return _read_trimesh(path, shape_id or path.stem)


def read_triangles(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and faces (m, 3) int64 of a triangle-mesh file (:func:`read_mesh`,
    or a :data:`SCENE_SUFFIXES` scene); InputError naming the file when it holds no faces."""
    path = require_file(path, "mesh file")
    shape = _read_trimesh(path, path.stem) if path.suffix.lower() in SCENE_SUFFIXES else read_mesh(path)
    if shape.faces is None or len(shape.faces) == 0:
        raise InputError("holds no triangles", path)
    return np.asarray(shape.points, np.float64), np.asarray(shape.faces, np.int64)


def _read_off_simple(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised parse of a plain triangle OFF (no comments, colours or polygons), else None (trimesh reads it)."""
    if "#" in text:
        return None
    tok = text.split()
    if len(tok) < 4 or tok[0] != "OFF":
        return None
    try:
        nv, nf = int(tok[1]), int(tok[2])
        body = tok[4:]
        if nv <= 0 or nf <= 0 or len(body) != 3 * nv + 4 * nf:
            return None
        verts = np.array(body[:3 * nv], dtype=np.float64).reshape(nv, 3)
        faces = np.array(body[3 * nv:], dtype=np.int64).reshape(nf, 4)
    except ValueError:
        return None
    if np.any(faces[:, 0] != 3):
        return None
    return verts, faces[:, 1:]


def _read_obj(path: Path, shape_id: str) -> Shape:
    """``v x y z`` and ``f a[/t[/n]] ...`` lines (1-based or negative indices; polygons fan-triangulated)."""
    text = read_text(path, "OBJ file")
    fast = _read_obj_simple(text)
    if fast is not None:
        points = check_points(fast[0], path, "vertex coordinates")
        return Shape(id=shape_id, points=points, faces=check_faces(fast[1], len(points), path),
                     source=str(path), format="mesh")
    verts: list[list[str]] = []
    tris: list[tuple[int, int, int]] = []
    owner: list[int] = []
    num_poly = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.startswith(("v ", "v\t", "f ", "f\t")):
            continue
        tok = line.split()
        if tok[0] == "v":
            if len(tok) < 4:
                raise InputError(f"line {lineno}: a vertex needs 3 coordinates", path)
            verts.append(tok[1:4])
            continue
        try:
            idx = [int(t.split("/")[0]) for t in tok[1:]]
        except ValueError:
            raise InputError(f"line {lineno}: bad face index", path) from None
        if len(idx) < 3 or 0 in idx:
            raise InputError(f"line {lineno}: a face needs 3 or more non-zero indices", path)
        idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
        for k in range(1, len(idx) - 1):
            tris.append((idx[0], idx[k], idx[k + 1]))
            owner.append(num_poly)
        num_poly += 1
    if not verts:
        raise InputError("no vertices (empty or unparsable OBJ file)", path)
    try:
        points = np.array(verts, dtype=np.float64)
    except ValueError:
        raise InputError("vertex coordinate is not a number", path) from None
    points = check_points(points, path, "vertex coordinates")
    if not tris:
        raise InputError("no faces", path)
    faces = check_faces(np.array(tris, dtype=np.int64), len(points), path)
    extra = {} if len(tris) == num_poly else {"polygon_of_face": np.array(owner, dtype=np.int64)}
    return Shape(id=shape_id, points=points, faces=faces, source=str(path), format="mesh", extra=extra)


def _read_trimesh(path: Path, shape_id: str) -> Shape:
    import trimesh

    try:
        mesh = trimesh.load(str(path), file_type=path.suffix[1:].lower(), process=False,
                            maintain_order=True, force="mesh")
    except Exception as err:  # trimesh raises many types on malformed files
        raise InputError(f"cannot parse {path.suffix[1:].upper()} file: {_short(err)}", path) from None
    vertices = getattr(mesh, "vertices", None)
    faces = getattr(mesh, "faces", None)
    if vertices is None or len(vertices) == 0:
        raise InputError("no vertices (empty or unparsable mesh file)", path)
    points = check_points(np.array(vertices, dtype=np.float64), path, "vertex coordinates")
    faces = check_faces(np.array(faces if faces is not None else np.zeros((0, 3)), dtype=np.int64), len(points), path)
    if len(faces) == 0:
        raise InputError("no faces", path)
    return Shape(id=shape_id, points=points, faces=faces, source=str(path), format="mesh")


def _read_obj_simple(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised parse of an OBJ with only ``v x y z`` and ``f a b c`` (positive) lines, else None."""
    lines = text.splitlines()
    vlines = [ln for ln in lines if ln.startswith(("v ", "v\t"))]
    flines = [ln for ln in lines if ln.startswith(("f ", "f\t"))]
    if not vlines or not flines:
        return None
    vtok = " ".join(vlines).split()
    ftok = " ".join(flines).split()
    if len(vtok) != 4 * len(vlines) or len(ftok) != 4 * len(flines) or "/" in " ".join(flines):
        return None
    try:
        verts = np.array(vtok, dtype=object).reshape(-1, 4)[:, 1:].astype(np.float64)
        faces = np.array(ftok, dtype=object).reshape(-1, 4)[:, 1:].astype(np.int64)
    except ValueError:
        return None
    if faces.min() < 1:
        return None                                    # negative or zero indices: the line-by-line parser
    return verts, faces - 1


def _read_ply(path: Path, shape_id: str) -> Shape:
    from plyfile import PlyData

    try:
        ply = PlyData.read(str(path))
    except Exception as err:  # plyfile raises PlyParseError, ValueError, struct errors ...
        raise InputError(f"cannot parse PLY file: {_short(err)}", path) from None
    names = [el.name for el in ply.elements]
    if "vertex" not in names:
        raise InputError("PLY file has no vertex element", path)
    vert = ply["vertex"].data
    props = vert.dtype.names or ()
    if not {"x", "y", "z"} <= set(props):
        raise InputError("PLY vertices lack x y z", path)
    points = check_points(np.stack([vert["x"], vert["y"], vert["z"]], axis=1), path, "vertex coordinates")
    normals = None
    if {"nx", "ny", "nz"} <= set(props):
        normals = check_points(np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1), path, "normals")
    extra: dict = {}
    if {"red", "green", "blue"} <= set(props):
        extra["colors"] = np.stack([vert["red"], vert["green"], vert["blue"]], axis=1).astype(np.uint8)
    labels = None
    label_on = None
    vlabel = _label_prop(props)
    if vlabel:
        labels, label_on = to_int_labels(vert[vlabel], path), "vertex"
    faces = None
    if "face" in names and len(ply["face"].data):
        fdata = ply["face"].data
        fprops = fdata.dtype.names or ()
        key = "vertex_indices" if "vertex_indices" in fprops else "vertex_index" if "vertex_index" in fprops else None
        if key is None:
            raise InputError("PLY faces lack vertex_indices", path)
        faces, face_of = _triangulate(fdata[key], path)
        faces = check_faces(faces, len(points), path)
        flabel = _label_prop(fprops)
        if flabel:
            labels, label_on = to_int_labels(np.asarray(fdata[flabel])[face_of], path), "face"
        if len(face_of) != len(fdata):
            extra["polygon_of_face"] = face_of
    if label_on:
        extra["label_on"] = label_on
    return Shape(id=shape_id, points=points, faces=faces, normals=normals, labels=labels,
                 source=str(path), format="mesh" if faces is not None else "pointcloud", extra=extra)


def _label_prop(props) -> str | None:
    for name in ("label", "labels", "segment", "part"):
        if name in props:
            return name
    return None


def _triangulate(polygons, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygon index lists; returns (m, 3) faces and their polygon ids."""
    lengths = np.array([len(p) for p in polygons])
    if np.all(lengths == 3):
        return np.stack(list(polygons)).astype(np.int64), np.arange(len(polygons))
    if np.any(lengths < 3):
        raise InputError("PLY face with fewer than 3 vertices", path)
    tris, owner = [], []
    for i, poly in enumerate(polygons):
        for k in range(1, len(poly) - 1):
            tris.append((poly[0], poly[k], poly[k + 1]))
            owner.append(i)
    return np.array(tris, dtype=np.int64), np.array(owner, dtype=np.int64)


def _short(err: Exception) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:160]
