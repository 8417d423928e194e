"""Exact signed distance to a triangle mesh and SDF samples of a mesh (DESIGN §4.1).

Distance from libigl's compiled AABB-tree query, sign from the fast generalised
winding number (|w| > 1/2 is inside, so either orientation gives the same sign).
"""

from __future__ import annotations

import numpy as np
import trimesh

from genanalysis.config import DataConfig
from genanalysis.errors import InputError
from genanalysis.sdf.sampling import SdfSamples, near_surface_count, query_points


def check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate a triangle mesh; return C-contiguous float64 vertices and int64 faces.

    Raises :class:`InputError` for a wrong shape, non-finite vertices, face indices
    out of range, or no face of positive area.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
        raise InputError(f"vertices must be an (n >= 3, 3) array, got shape {vertices.shape}")
    if not np.isfinite(vertices).all():
        raise InputError("vertices have non-finite (NaN or inf) coordinates")
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(f"faces must be a non-empty (m, 3) array of triangles, got shape {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise InputError(f"faces must hold integers, got {faces.dtype}")
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"face indices must lie in [0, {len(vertices)}), got [{faces.min()}, {faces.max()}]")
    tri = vertices[faces]
    if not (np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 0).any():
        raise InputError("every face has zero area")
    return vertices, faces


def surface_samples(vertices: np.ndarray, faces: np.ndarray, count: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform points on a mesh and the normals of their faces.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    points : (count, 3) float64
    normals : (count, 3) float64
        Unit normals of the faces the points lie on (the faces' winding decides the side).
    """
    mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    points, face_index = trimesh.sample.sample_surface(mesh, int(count), seed=rng)
    return np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[face_index], dtype=np.float64)


def mesh_signed_distance(query: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact distance to the mesh, negative where the generalised winding number |w| > 1/2.

    The distance comes from libigl's AABB query (``point_mesh_squared_distance``)
    and only the sign from the fast winding number: libigl 2.6's own
    ``signed_distance`` with the fast-winding-number sign type returns
    ``(1 - 2 w) * d``, which is off by up to the winding number's approximation
    error (about 1e-3 relative, measured on a box).

    Parameters
    ----------
    query : (q, 3) float array
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    (q,) float64
    """
    import igl

    query = np.ascontiguousarray(query, dtype=np.float64)
    sq_dist, _, _ = igl.point_mesh_squared_distance(query, vertices, faces)
    winding = igl.fast_winding_number(vertices, faces, query)
    dist = np.sqrt(np.maximum(np.asarray(sq_dist, dtype=np.float64), 0.0))
    return np.where(np.abs(winding) > 0.5, -dist, dist)


def outward_orientation(vertices: np.ndarray, faces: np.ndarray) -> float:
    """+1 if the faces wind outward (positive signed volume), -1 if inward."""
    tri = vertices[faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    return 1.0 if volume >= 0 else -1.0


def sample_sdf_mesh(vertices: np.ndarray, faces: np.ndarray, cfg: DataConfig,
                    rng: np.random.Generator) -> SdfSamples:
    """SDF samples of a mesh in the normalised frame (DeepSDF's scheme, DESIGN §4.1).

    Parameters
    ----------
    vertices : (n, 3) float array
        Vertices, already normalised (see :func:`genanalysis.sdf.normalize.normalization`).
    faces : (m, 3) int array
        Triangles of a closed mesh (see :func:`genanalysis.sdf.repair.repair_mesh`);
        the sign is the generalised winding number's, so small gaps are tolerated.
    cfg : DataConfig
        ``num_samples``, ``near_fraction``, ``noise_variances``, ``num_surface``.
    rng : numpy.random.Generator

    Returns
    -------
    SdfSamples
        float32 arrays; ``surface_normals`` point outward.
    """
    vertices, faces = check_mesh(vertices, faces)
    if cfg.num_surface <= 0:
        raise InputError(f"num_surface must be positive, got {cfg.num_surface}")
    near = near_surface_count(cfg.num_samples, cfg.near_fraction)
    surface, normals = surface_samples(vertices, faces, cfg.num_surface, rng)
    normals = normals * outward_orientation(vertices, faces)
    anchors, _ = surface_samples(vertices, faces, near, rng)
    points = query_points(anchors, cfg.num_samples, cfg.near_fraction, cfg.noise_variances, rng)
    sdf = mesh_signed_distance(points, vertices, faces)
    return SdfSamples(points.astype(np.float32), sdf.astype(np.float32),
                      surface.astype(np.float32), normals.astype(np.float32))
