"""Area-uniform surface samples of a procedural shape, with their ground truth."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh

from genanalysis.errors import InputError
from genanalysis.procedural.correspondence import local_coordinates
from genanalysis.procedural.generate import ProceduralShape


class SurfaceSamples(NamedTuple):
    """Surface samples.

    Attributes
    ----------
    points : (n, 3) float64
    normals : (n, 3) float64
        Unit outward normals of the faces sampled.
    face_index : (n,) int64
    labels : (n,) int64
        Part label of each sample (0-based id into the family's part names).
    instance_keys_index : (n,) int64
        Index into ``shape.instances`` (``shape.instances[k].key`` is the stable key).
    local_coords : (n, 3) float64
        Part-local coordinates (the same values denote corresponding points on every
        shape that has the instance).
    """

    points: np.ndarray
    normals: np.ndarray
    face_index: np.ndarray
    labels: np.ndarray
    instance_keys_index: np.ndarray
    local_coords: np.ndarray


def sample_surface(shape: ProceduralShape, n: int, rng: np.random.Generator) -> SurfaceSamples:
    """Draw ``n`` points uniformly by area on the surface of ``shape``.

    Parameters
    ----------
    shape : ProceduralShape
    n : int
        Number of samples, >= 1.
    rng : numpy.random.Generator

    Returns
    -------
    SurfaceSamples
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise InputError(f"number of samples must be a positive integer, got {n!r}")
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    mesh = trimesh.Trimesh(shape.vertices, shape.faces, process=False)
    points, face_index = trimesh.sample.sample_surface(mesh, int(n), seed=rng)
    face_index = np.asarray(face_index, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    return SurfaceSamples(points=points, normals=np.asarray(mesh.face_normals[face_index], dtype=np.float64),
                          face_index=face_index, labels=shape.face_labels[face_index],
                          instance_keys_index=shape.face_instances[face_index],
                          local_coords=local_coordinates(shape, points, face_index))
