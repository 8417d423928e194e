"""Make a mesh fit for exact signed distance, or say why it is not (DESIGN §4.1).

Repair: merge duplicate vertices, drop degenerate and duplicate faces, fill
holes, make the winding consistent and outward (trimesh), and unite overlapping
closed components (manifold3d), whose inner faces would otherwise count as
surface inside the solid. A mesh that is still
open after that is accepted only when its generalised winding number is
decisive, i.e. close to 0 or 1 at almost every probe point in [-1, 1]^3 (then the
winding-number sign of :func:`genanalysis.sdf.mesh.mesh_signed_distance` is
well defined although the mesh has gaps); otherwise it is refused.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh

from genanalysis.errors import InputError
from genanalysis.sdf.mesh import check_mesh


class RepairedMesh(NamedTuple):
    """Result of :func:`repair_mesh`.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    watertight : bool
        Every edge is shared by exactly two consistently wound faces.
    actions : list of str
        What was changed, e.g. ``["merged 12 vertices", "filled holes"]``.
    ambiguous_fraction : float
        For a mesh left open: fraction of probe points whose winding number is more
        than 1/4 away from 0 and 1 (0.0 for a watertight mesh).
    """

    vertices: np.ndarray
    faces: np.ndarray
    watertight: bool
    actions: list[str]
    ambiguous_fraction: float


def boundary_edge_count(faces: np.ndarray) -> int:
    """Edges used by exactly one face."""
    edges = np.sort(np.asarray(faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int((counts == 1).sum())


def winding_ambiguity(vertices: np.ndarray, faces: np.ndarray, probes: np.ndarray) -> float:
    """Fraction of ``probes`` (q, 3) where the winding number's |w| lies in (1/4, 3/4)."""
    import igl

    w = np.abs(igl.fast_winding_number(vertices, faces, np.ascontiguousarray(probes, dtype=np.float64)))
    return float(((w > 0.25) & (w < 0.75)).mean())


def repair_mesh(vertices: np.ndarray, faces: np.ndarray, repair: bool = True,
                max_ambiguous: float = 0.01, num_probes: int = 20_000,
                rng: np.random.Generator | None = None) -> RepairedMesh:
    """Repair a mesh for signed distance, or raise :class:`InputError` saying why not.

    Parameters
    ----------
    vertices : (n, 3) float array
        Normalised vertices (the winding-number probes are drawn in [-1, 1]^3).
    faces : (m, 3) int array
    repair : bool
        False: refuse any mesh that is not watertight and consistently wound as given
        (and leave overlapping closed components as they are).
    max_ambiguous : float
        Largest accepted :func:`winding_ambiguity` of a mesh left open by the repair.
    num_probes : int
        Probe points (uniform in [-1, 1]^3) for that test.
    rng : numpy.random.Generator, optional
        For the probes (default: seeded with 0).

    Returns
    -------
    RepairedMesh
    """
    vertices, faces = check_mesh(vertices, faces)
    mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    if mesh.is_watertight and mesh.is_winding_consistent:
        if not repair:
            return RepairedMesh(vertices, faces, True, [], 0.0)
        return _unite_overlapping(mesh)
    if not repair:
        problem = ("is not watertight" if not mesh.is_watertight else "has inconsistent face winding")
        raise InputError(f"mesh {problem} ({boundary_edge_count(faces)} boundary edges) "
                         "and repair is off (data.repair = false): refused")
    actions: list[str] = []
    mesh.remove_unreferenced_vertices()
    n_vertices, n_faces = len(mesh.vertices), len(mesh.faces)
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.vertices) < n_vertices:
        actions.append(f"merged {n_vertices - len(mesh.vertices)} duplicate vertices")
    if len(mesh.faces) < n_faces:
        actions.append(f"removed {n_faces - len(mesh.faces)} degenerate or duplicate faces")
    if len(mesh.faces) == 0:
        raise InputError("no face left after removing degenerate faces")
    if not mesh.is_watertight:
        before = len(mesh.faces)
        mesh.fill_holes()
        if len(mesh.faces) > before:
            actions.append(f"filled holes with {len(mesh.faces) - before} faces")
    trimesh.repair.fix_normals(mesh)
    out_v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    out_f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if mesh.is_watertight and mesh.is_winding_consistent:
        united = _unite_overlapping(mesh)
        return united._replace(actions=actions + united.actions)
    rng = np.random.default_rng(0) if rng is None else rng
    ambiguous = winding_ambiguity(out_v, out_f, rng.uniform(-1.0, 1.0, (num_probes, 3)))
    if ambiguous > max_ambiguous:
        raise InputError(f"mesh is not watertight after repair ({boundary_edge_count(out_f)} boundary edges) "
                         f"and its winding number is ambiguous at {100 * ambiguous:.1f}% of probe points "
                         f"(limit {100 * max_ambiguous:.1f}%): inside/outside unreliable, refused")
    actions.append(f"left open ({boundary_edge_count(out_f)} boundary edges), "
                   f"winding-number sign ambiguous at {100 * ambiguous:.2f}% of probes")
    return RepairedMesh(out_v, out_f, False, actions, ambiguous)


def _unite_overlapping(mesh: trimesh.Trimesh) -> RepairedMesh:
    """Boolean union (manifold3d) of a closed mesh's overlapping closed components.

    Faces of one component inside another would otherwise give wrong (too small)
    distances inside the solid. Components are left as they are when there is only
    one, when one has negative volume (a cavity), or when the union fails.
    """
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if mesh.body_count <= 1:
        return RepairedMesh(vertices, faces, True, [], 0.0)
    parts = mesh.split(only_watertight=False)
    if any(part.volume <= 0 for part in parts):
        return RepairedMesh(vertices, faces, True, [], 0.0)
    import manifold3d

    solids = [manifold3d.Manifold(manifold3d.Mesh(np.asarray(p.vertices, dtype=np.float32),
                                                  np.asarray(p.faces, dtype=np.uint32))) for p in parts]
    if any(s.status() != manifold3d.Error.NoError for s in solids):
        return RepairedMesh(vertices, faces, True, [], 0.0)
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh()
    u_vertices = np.ascontiguousarray(union.vert_properties[:, :3], dtype=np.float64)
    u_faces = np.ascontiguousarray(union.tri_verts, dtype=np.int64)
    if len(u_faces) == 0:
        return RepairedMesh(vertices, faces, True, [], 0.0)
    if len(u_faces) == len(faces) and np.isclose(trimesh.Trimesh(u_vertices, u_faces, process=False).volume,
                                                 mesh.volume, rtol=1e-6):
        return RepairedMesh(vertices, faces, True, [], 0.0)
    return RepairedMesh(u_vertices, u_faces, True, [f"united {len(parts)} closed components"], 0.0)
