"""Exact ground-truth correspondence between shapes of one procedural family.

A surface point ``p`` on part instance ``K`` of shape A has part-local coordinates
``u = T_A,K^{-1}(p)`` (with A's taper removed, see :mod:`genanalysis.procedural.parts`);
its true match on shape B is ``T_B,K(u)``, or *absent* when B has no instance ``K``.
A key that is a box on A and a cylinder on B (square or round legs, table tops, lamp
bases) carries ``u`` over by the central projection of
:func:`~genanalysis.procedural.parts.convert_local`. Parts of different kinds that
do not correspond point by point have different keys (a dome shade
``lampshade_dome`` and a cone shade ``lampshade``, a ring handle ``handle`` and a
square handle's bars), and are absent on each other.

Caveat: the union hides some of a part's canonical surface inside other parts (a
leg's top inside the seat, a wing root inside the fuselage). A point visible on A may
map to a place that is hidden on B, i.e. inside B's volume rather than on its surface
(a seat corner of A lands inside B's back when B's back is wider). With
``project=True`` the mapped point is replaced by the nearest point of B's visible
faces of the same instance (absent when that instance has no visible face on B).
"""

from __future__ import annotations

from typing import NamedTuple

import igl
import numpy as np

from genanalysis.errors import InputError
from genanalysis.procedural.generate import ProceduralShape
from genanalysis.procedural.parts import convert_local, to_local, to_world


class Correspondence(NamedTuple):
    """True matches on the target shape.

    Attributes
    ----------
    points : (n, 3) float64
        True match of each source point; NaN rows where the part is absent on the target.
    present : (n,) bool
        Whether the source point's part instance exists on the target.
    """

    points: np.ndarray
    present: np.ndarray


def _check_points(shape: ProceduralShape, points, face_index) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    face_index = np.asarray(face_index)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise InputError("points must be finite")
    if face_index.shape != (len(points),) or not np.issubdtype(face_index.dtype, np.integer):
        raise InputError(f"face_index must be an integer array of shape ({len(points)},), got {face_index.shape} "
                         f"{face_index.dtype}")
    if len(face_index) and (face_index.min() < 0 or face_index.max() >= len(shape.faces)):
        raise InputError(f"face_index out of range for {shape.id} ({len(shape.faces)} faces)")
    return points, face_index.astype(np.int64)


def local_coordinates(shape: ProceduralShape, points: np.ndarray, face_index: np.ndarray) -> np.ndarray:
    """Part-local (untapered canonical) coordinates of surface points.

    Parameters
    ----------
    shape : ProceduralShape
    points : (n, 3) float
        Points on the surface of ``shape``.
    face_index : (n,) int
        Face of ``shape`` each point lies on (gives its part instance).

    Returns
    -------
    (n, 3) float64
    """
    points, face_index = _check_points(shape, points, face_index)
    inst = shape.face_instances[face_index]
    out = np.empty_like(points)
    for i in np.unique(inst):
        sel = inst == i
        part = shape.instances[i]
        out[sel] = to_local(part.matrix, part.taper, points[sel])
    return out


def true_correspondence(shape_a: ProceduralShape, points_a: np.ndarray, face_index_a: np.ndarray,
                        shape_b: ProceduralShape, project: bool = False) -> Correspondence:
    """True matches on ``shape_b`` of surface points of ``shape_a``.

    Parameters
    ----------
    shape_a, shape_b : ProceduralShape
        Shapes of the same family.
    points_a : (n, 3) float
        Points on the surface of ``shape_a``.
    face_index_a : (n,) int
        Face of ``shape_a`` that each point lies on.
    project : bool
        Snap each match onto ``shape_b``'s faces of the same part instance (see the
        module docstring); an instance with no visible face on B is then absent.

    Returns
    -------
    Correspondence
        ``points`` (n, 3) float64 with NaN rows where absent, ``present`` (n,) bool.
    """
    if shape_a.family != shape_b.family:
        raise InputError(f"cannot match a {shape_a.family} ({shape_a.id}) to a {shape_b.family} ({shape_b.id})")
    points_a, face_index_a = _check_points(shape_a, points_a, face_index_a)
    inst_a = shape_a.face_instances[face_index_a]
    out = np.full_like(points_a, np.nan)
    present = np.zeros(len(points_a), dtype=bool)
    for i in np.unique(inst_a):
        part_a = shape_a.instances[i]
        j = shape_b.instance_index(part_a.key)
        if j is None:
            continue
        part_b = shape_b.instances[j]
        if part_a.primitive != part_b.primitive and "half_torus" in (part_a.primitive, part_b.primitive):
            continue
        sel = np.flatnonzero(inst_a == i)
        local = convert_local(to_local(part_a.matrix, part_a.taper, points_a[sel]), part_a.primitive, part_b.primitive)
        mapped = to_world(part_b.matrix, part_b.taper, local)
        if project:
            faces_b = shape_b.faces[shape_b.face_instances == j]
            if len(faces_b) == 0:
                continue
            _, _, mapped = igl.point_mesh_squared_distance(mapped, shape_b.vertices, faces_b)
        out[sel] = mapped
        present[sel] = True
    return Correspondence(out, present)
