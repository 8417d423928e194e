"""Boolean assembly of parts into one watertight mesh with a part instance per face."""

from __future__ import annotations

from typing import NamedTuple, Sequence

import manifold3d
import numpy as np

from genanalysis.procedural.parts import PartSpec, canonical_manifold


class Assembly(NamedTuple):
    """The united mesh.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Outward-oriented triangles of a closed 2-manifold.
    face_part : (m,) int64
        Index into the ``parts`` sequence of the part each face comes from.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray


def assemble(parts: Sequence[PartSpec], segments: int = 24) -> Assembly:
    """Unite the ``add`` parts, subtract the ``sub`` parts, unite the ``post`` parts.

    Each part is built as its own manifold3d *original* (``as_original``), so the
    result's runs (``run_original_id``, ``run_index``) tell which part every output
    triangle comes from, including the faces a subtracted part leaves as a cavity.

    Parameters
    ----------
    parts : sequence of PartSpec
    segments : int
        Circular segments of cylinders, spheres and tori.

    Returns
    -------
    Assembly
    """
    groups: dict[str, list[manifold3d.Manifold]] = {"add": [], "sub": [], "post": []}
    id_to_part: dict[int, int] = {}
    for i, part in enumerate(parts):
        base = canonical_manifold(part.primitive, part.taper, segments).as_original()
        id_to_part[base.original_id()] = i
        groups[part.op].append(base.transform(np.ascontiguousarray(part.matrix[:3, :4])))
    if not groups["add"]:
        raise ValueError("an assembly needs at least one 'add' part")
    result = manifold3d.Manifold.batch_boolean(groups["add"], manifold3d.OpType.Add)
    if groups["sub"]:
        result = manifold3d.Manifold.batch_boolean([result, *groups["sub"]], manifold3d.OpType.Subtract)
    if groups["post"]:
        result = manifold3d.Manifold.batch_boolean([result, *groups["post"]], manifold3d.OpType.Add)
    if result.status() != manifold3d.Error.NoError or result.is_empty():
        raise ValueError(f"boolean union failed: {result.status()}")
    mesh = result.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy()
    faces = np.asarray(mesh.tri_verts, dtype=np.int64).copy()
    run_index = np.asarray(mesh.run_index, dtype=np.int64) // 3  # triangle offsets
    run_part = np.array([id_to_part[int(o)] for o in mesh.run_original_id], dtype=np.int64)
    face_part = np.repeat(run_part, np.diff(run_index))
    if len(face_part) != len(faces):
        raise ValueError("manifold3d runs do not cover every triangle")
    return Assembly(vertices, faces, face_part)
