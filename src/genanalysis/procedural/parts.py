"""Parametric parts: canonical unit primitives, their affine placement and taper.

Every part is a canonical primitive inside the unit cube ``[-0.5, 0.5]^3`` placed in
the world by an affine map ``p = A v + t`` (a 4x4 matrix). Primitives may be
*tapered* along their local y axis: the canonical tapered primitive is
``{(s(y) x, y, s(y) z) : (x, y, z) in untapered}`` with ``s(y) = 1 + (taper - 1)(y + 0.5)``
(1 at the bottom face y = -0.5, ``taper`` at the top face y = +0.5).

*Part-local coordinates* ``u`` of a world point are the untapered canonical
coordinates: ``u = untaper(A^{-1}(p - t))``. The same ``u`` on two shapes denotes
corresponding points of the part, whatever the two placements and tapers are; this is
the ground-truth correspondence of the procedural families. Where one part key is a
box on one shape and a cylinder on another (a square or round leg or table top), the
local coordinates are carried over by :func:`convert_local`.

Primitives (local frame):

``box``        the unit cube (a square frustum when tapered);
``cylinder``   axis along y, radius 0.5, height 1 (a cone frustum when tapered);
``sphere``     radius 0.5 (an ellipsoid after a non-uniform affine map);
``half_torus`` the half ring ``x >= 0`` of a torus in the xy plane, major radius
               0.44, tube radius 0.06 (axis z); its two flat caps lie in x = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import igl
import manifold3d
import numpy as np

PRIMITIVES = ("box", "cylinder", "sphere", "half_torus")
TAPERABLE = ("box", "cylinder")
TORUS_MAJOR = 0.44
TORUS_MINOR = 0.06


@dataclass(frozen=True)
class PartSpec:
    """One part of an assembly before the boolean union.

    Attributes
    ----------
    key : str
        Stable instance key; the same key is the corresponding part on every shape of
        a family (e.g. ``"leg_front_left"``).
    label : str
        Part name of the family's part list (e.g. ``"leg"``).
    primitive : str
        One of :data:`PRIMITIVES`.
    matrix : (4, 4) float64
        Affine map from the canonical frame to the world.
    taper : float
        Top/bottom scale along local y (1 = untapered); only for box and cylinder.
    op : {"add", "sub", "post"}
        ``add`` parts are united, then ``sub`` parts are subtracted (cavities, whose
        faces become the inner surface), then ``post`` parts are united.
    """

    key: str
    label: str
    primitive: str
    matrix: np.ndarray
    taper: float = 1.0
    op: Literal["add", "sub", "post"] = "add"


def taper_scale(y: np.ndarray, taper: float) -> np.ndarray:
    """Scale ``s(y) = 1 + (taper - 1)(y + 0.5)`` of the x, z coordinates; y (n,) float64."""
    return 1.0 + (taper - 1.0) * (np.asarray(y, dtype=np.float64) + 0.5)


def apply_taper(u: np.ndarray, taper: float) -> np.ndarray:
    """Untapered canonical coordinates (n, 3) -> tapered canonical coordinates (n, 3)."""
    u = np.asarray(u, dtype=np.float64)
    s = taper_scale(u[:, 1], taper)
    return np.stack([u[:, 0] * s, u[:, 1], u[:, 2] * s], axis=1)


def remove_taper(v: np.ndarray, taper: float) -> np.ndarray:
    """Tapered canonical coordinates (n, 3) -> untapered canonical coordinates (n, 3)."""
    v = np.asarray(v, dtype=np.float64)
    s = taper_scale(v[:, 1], taper)
    return np.stack([v[:, 0] / s, v[:, 1], v[:, 2] / s], axis=1)


def to_world(matrix: np.ndarray, taper: float, u: np.ndarray) -> np.ndarray:
    """Part-local coordinates ``u`` (n, 3) -> world points (n, 3) float64."""
    v = apply_taper(np.atleast_2d(u), taper)
    return v @ matrix[:3, :3].T + matrix[:3, 3]


def to_local(matrix: np.ndarray, taper: float, p: np.ndarray) -> np.ndarray:
    """World points ``p`` (n, 3) -> part-local (untapered canonical) coordinates (n, 3)."""
    inv = np.linalg.inv(matrix)
    v = np.atleast_2d(p) @ inv[:3, :3].T + inv[:3, 3]
    return remove_taper(v, taper)


def radial_extent(primitive: str, directions: np.ndarray) -> np.ndarray:
    """Distance from the centre to the untapered canonical surface along ``directions``.

    Parameters
    ----------
    primitive : {"box", "cylinder", "sphere"}
        A convex primitive (the half torus has no such extent).
    directions : (n, 3) float64
        Unit vectors.

    Returns
    -------
    (n,) float64
    """
    d = np.abs(np.asarray(directions, dtype=np.float64))
    with np.errstate(divide="ignore"):
        if primitive == "box":
            return 0.5 / d.max(axis=1)
        if primitive == "cylinder":
            return np.minimum(0.5 / d[:, 1], 0.5 / np.hypot(d[:, 0], d[:, 2]))
    if primitive == "sphere":
        return np.full(len(d), 0.5)
    raise ValueError(f"primitive {primitive!r} has no radial extent")


def convert_local(u: np.ndarray, source: str, target: str) -> np.ndarray:
    """Map part-local coordinates of a ``source`` primitive to a ``target`` primitive.

    Identity for equal primitives; otherwise the central projection from the part
    centre onto the target's surface, a bijection between the two convex surfaces (a
    box's corner goes to the cylinder's rim in the same direction, a face centre to a
    face centre).

    Parameters
    ----------
    u : (n, 3) float64
        Untapered canonical coordinates on the ``source`` surface.

    Returns
    -------
    (n, 3) float64
    """
    u = np.asarray(u, dtype=np.float64)
    if source == target:
        return u
    norm = np.linalg.norm(u, axis=1)
    safe = np.where(norm > 0, norm, 1.0)
    d = u / safe[:, None]
    d[norm == 0] = (0.0, 1.0, 0.0)
    # onto the target's exact surface: a polygonal source point lies slightly inside
    # its ideal surface, which a ratio of extents would carry over along long axes
    return d * radial_extent(target, d)[:, None]


def affine(center, axes) -> np.ndarray:
    """4x4 matrix with columns ``axes`` (three world vectors: images of the local x, y, z
    unit vectors, i.e. already scaled by the part's size) and translation ``center``."""
    m = np.eye(4)
    m[:3, :3] = np.column_stack([np.asarray(a, dtype=np.float64) for a in axes])
    m[:3, 3] = np.asarray(center, dtype=np.float64)
    return m


def box_frame(center, size) -> np.ndarray:
    """Axis-aligned placement: local unit cube -> box of ``size`` (3,) centred at ``center``."""
    sx, sy, sz = (float(s) for s in size)
    return affine(center, [(sx, 0, 0), (0, sy, 0), (0, 0, sz)])


def segment_frame(a, b, width_x: float, width_z: float, up_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Placement whose local y axis runs from point ``a`` (bottom, y = -0.5) to ``b`` (top).

    ``width_x`` and ``width_z`` are the part's extents across the segment (a cylinder's
    diameters); the local x axis is made orthogonal to the segment using ``up_hint``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = b - a
    length = float(np.linalg.norm(d))
    y = d / length
    hint = np.asarray(up_hint, dtype=np.float64)
    if abs(float(hint @ y)) > 0.95:
        hint = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, hint)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return affine((a + b) / 2, [x * width_x, y * length, z * width_z])


def canonical_manifold(primitive: str, taper: float, segments: int) -> manifold3d.Manifold:
    """The canonical (tapered) primitive as a manifold3d Manifold, in the local frame."""
    if primitive not in PRIMITIVES:
        raise ValueError(f"unknown primitive {primitive!r}")
    if taper != 1.0 and primitive not in TAPERABLE:
        raise ValueError(f"primitive {primitive!r} cannot be tapered")
    if not taper > 0:
        raise ValueError(f"taper must be > 0, got {taper}")
    if primitive == "box":
        t = 0.5 * taper
        pts = np.array([[sx * 0.5, -0.5, sz * 0.5] for sx in (-1, 1) for sz in (-1, 1)]
                       + [[sx * t, 0.5, sz * t] for sx in (-1, 1) for sz in (-1, 1)])
        return manifold3d.Manifold.hull_points(pts)
    if primitive == "cylinder":
        cyl = manifold3d.Manifold.cylinder(1.0, 0.5, 0.5 * taper, segments, True)
        # manifold3d's cylinder runs along z; rotate so that it runs along y (z -> y).
        return cyl.transform(np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0]]))
    if primitive == "sphere":
        # poles on the local y axis, like the cylinder's axis
        sphere = manifold3d.Manifold.sphere(0.5, segments)
        return sphere.transform(np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0]]))
    section = manifold3d.CrossSection.circle(TORUS_MINOR, max(8, segments // 2)).translate([TORUS_MAJOR, 0.0])
    # revolve's segment count is for the swept half turn; it sweeps the half y >= 0.
    ring = manifold3d.Manifold.revolve(section, max(8, segments * 2 // 3), 180.0)
    return ring.transform(np.array([[0.0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0]]))  # -> half x >= 0


@lru_cache(maxsize=64)
def _canonical_mesh(primitive: str, segments: int) -> tuple[np.ndarray, np.ndarray]:
    mesh = canonical_manifold(primitive, 1.0, segments).to_mesh64()
    return (np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy(),
            np.asarray(mesh.tri_verts, dtype=np.int64).copy())


def snap_to_primitive(primitive: str, segments: int, u: np.ndarray) -> np.ndarray:
    """Part-local points ``u`` (n, 3) -> the nearest points (n, 3) of the *tessellated*
    untapered canonical primitive with ``segments`` circular segments.

    A point given on the ideal primitive (a keypoint at 30 degrees round a torus) lies
    off the polygonal surface by up to the chord's sagitta, an amount that depends on
    where the mesh library puts its vertices; snapped, it lies on the faces that the
    assembled mesh is made of (exactly for untapered parts, and on the edges and
    vertices of tapered ones), and the same ``u`` still means the same point on every
    shape of a family.
    """
    vertices, faces = _canonical_mesh(primitive, int(segments))
    _, _, closest = igl.point_mesh_squared_distance(np.atleast_2d(np.asarray(u, dtype=np.float64)), vertices, faces)
    return np.asarray(closest, dtype=np.float64).reshape(-1, 3)
