"""SDF sampling: normalisation, exact mesh SDF, sample layout, repair, point clouds, normals."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from genanalysis.config import DataConfig
from genanalysis.errors import InputError
from genanalysis.sdf import (
    denormalize,
    estimate_normals,
    mesh_signed_distance,
    normalization,
    normalize,
    pointcloud_signed_distance,
    repair_mesh,
    sample_counts,
    sample_sdf_mesh,
    sample_sdf_pointcloud,
)
from genanalysis.sdf.sampling import query_points

CFG = DataConfig(num_samples=5000, num_surface=800)


def box_sdf(x: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Analytic SDF of the box [-half, half]."""
    q = np.abs(x) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def brute_distance(query: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unsigned distance by a loop over every (point, triangle) pair, float64."""
    tri = vertices[faces]
    out = np.empty(len(query))
    for i, q in enumerate(query):
        closest = trimesh.triangles.closest_point(tri, np.repeat(q[None], len(tri), axis=0))
        out[i] = np.linalg.norm(closest - q, axis=1).min()
    return out


# ---------------------------------------------------------------- normalisation
def test_normalization_maps_bounding_sphere_to_margin_radius():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.5] + [10.0, -4.0, 2.0]
    norm = normalization(pts, margin=1.03)
    np.testing.assert_allclose(norm.center, 0.5 * (pts.min(0) + pts.max(0)))
    x = normalize(pts, norm)
    assert np.linalg.norm(x, axis=1).max() == pytest.approx(1 / 1.03, rel=1e-12)
    np.testing.assert_allclose(0.5 * (x.min(0) + x.max(0)), 0.0, atol=1e-12)
    np.testing.assert_allclose(denormalize(x, norm), pts, atol=1e-12)


def test_normalization_rejects_bad_points():
    with pytest.raises(InputError, match="non-finite"):
        normalization(np.array([[0.0, 0, 0], [np.nan, 1, 1]]))
    with pytest.raises(InputError, match="zero extent"):
        normalization(np.ones((4, 3)))
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        normalization(np.zeros((4, 2)))


# ---------------------------------------------------------------- sample layout
def test_sample_counts_follow_deepsdf_fractions():
    c = sample_counts(5000, 47 / 50)
    assert (c.near_wide, c.near_narrow, c.uniform) == (2350, 2350, 300)
    c = sample_counts(250_000, 47 / 50)
    assert c.near_wide + c.near_narrow == 235_000 and c.uniform == 15_000
    c = sample_counts(7, 0.5)
    assert sum(c) == 7 and c.near_narrow - c.near_wide in (0, 1)
    with pytest.raises(InputError):
        sample_counts(0, 0.5)


def test_query_points_noise_variances_and_uniform_part():
    rng = np.random.default_rng(0)
    n = 40_000
    c = sample_counts(n, 47 / 50)
    pts = query_points(np.zeros((c.near_narrow, 3)), n, 47 / 50, (0.005, 0.0005), rng)
    assert pts.shape == (n, 3)
    wide, narrow, uniform = np.split(pts, [c.near_wide, c.near_wide + c.near_narrow])
    assert wide.var() == pytest.approx(0.005, rel=0.03)
    assert narrow.var() == pytest.approx(0.0005, rel=0.03)
    assert uniform.min() >= -1 and uniform.max() <= 1
    assert uniform.var() == pytest.approx(1 / 3, rel=0.05)


# ---------------------------------------------------------------- exact mesh SDF
def test_box_mesh_sdf_is_exact():
    half = np.array([0.5, 0.3, 0.2])
    box = trimesh.creation.box(extents=2 * half)
    s = sample_sdf_mesh(box.vertices, box.faces, CFG, np.random.default_rng(0))
    assert s.points.dtype == s.sdf.dtype == s.surface_points.dtype == s.surface_normals.dtype == np.float32
    assert s.points.shape == (5000, 3) and s.sdf.shape == (5000,)
    assert s.surface_points.shape == s.surface_normals.shape == (800, 3)
    np.testing.assert_allclose(s.sdf, box_sdf(s.points.astype(np.float64), half), atol=1e-6)
    inside = np.all(np.abs(s.points) < half, axis=1)
    assert inside.sum() > 100 and (s.sdf[inside] < 0).all() and (s.sdf[~inside] >= 0).all()
    # surface points on the box, normals its outward face normals
    assert np.abs(box_sdf(s.surface_points.astype(np.float64), half)).max() < 1e-6
    axis = np.argmax(np.abs(s.surface_points) / half, axis=1)
    expected = np.zeros((800, 3))
    expected[np.arange(800), axis] = np.sign(s.surface_points[np.arange(800), axis])
    np.testing.assert_allclose(s.surface_normals, expected, atol=1e-6)


def test_inverted_box_gives_same_sdf_and_outward_normals():
    half = np.array([0.5, 0.3, 0.2])
    box = trimesh.creation.box(extents=2 * half)
    s = sample_sdf_mesh(box.vertices, box.faces[:, ::-1], CFG, np.random.default_rng(3))
    np.testing.assert_allclose(s.sdf, box_sdf(s.points.astype(np.float64), half), atol=1e-6)
    assert (np.einsum("ij,ij->i", s.surface_normals, s.surface_points) > 0).all()


def test_sphere_mesh_sdf_against_analytic_and_brute_force():
    r = 0.8
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=r)
    v, f = sphere.vertices, sphere.faces
    tri = v[f]
    # tessellation tolerance: how far a face plane comes inside the sphere
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    tol = r - np.abs(np.einsum("ij,ij->i", normals, tri[:, 0])).min()
    assert 0 < tol < 0.01
    s = sample_sdf_mesh(v, f, CFG, np.random.default_rng(0))
    exact = np.linalg.norm(s.points.astype(np.float64), axis=1) - r
    assert np.abs(s.sdf - exact).max() <= tol + 1e-6
    clear = np.abs(exact) > tol
    assert (np.sign(s.sdf[clear]) == np.sign(exact[clear])).all()
    # magnitude equals a float64 brute-force point-triangle distance
    q = s.points[::25].astype(np.float64)
    np.testing.assert_allclose(np.abs(mesh_signed_distance(q, v, f)), brute_distance(q, v, f), atol=1e-9)


def test_mesh_input_validation():
    box = trimesh.creation.box()
    bad = box.vertices.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        sample_sdf_mesh(bad, box.faces, CFG, np.random.default_rng(0))
    with pytest.raises(InputError, match="face indices"):
        sample_sdf_mesh(box.vertices, box.faces + 1, CFG, np.random.default_rng(0))
    with pytest.raises(InputError, match="zero area"):
        sample_sdf_mesh(box.vertices, np.array([[0, 0, 1]]), CFG, np.random.default_rng(0))


# ---------------------------------------------------------------- repair
def _capped_sphere(zmax: float):
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
    keep = s.vertices[s.faces][:, :, 2].max(axis=1) < zmax * 0.8
    return s.vertices, s.faces[keep]


def test_watertight_mesh_passes_unchanged():
    box = trimesh.creation.box()
    r = repair_mesh(box.vertices, box.faces)
    assert r.watertight and r.actions == [] and r.ambiguous_fraction == 0.0
    np.testing.assert_array_equal(r.faces, box.faces)


def test_open_mesh_refused_when_repair_off():
    v, f = _capped_sphere(0.99)
    with pytest.raises(InputError, match=r"not watertight \(\d+ boundary edges\) and repair is off"):
        repair_mesh(v, f, repair=False)


def test_small_hole_filled():
    s = trimesh.creation.icosphere(subdivisions=2, radius=0.8)
    r = repair_mesh(s.vertices, s.faces[1:])
    assert r.watertight and any("filled holes" in a for a in r.actions)
    assert trimesh.Trimesh(r.vertices, r.faces).volume == pytest.approx(s.volume)


def test_open_mesh_with_decisive_winding_number_has_right_signs():
    v, f = _capped_sphere(0.99)
    r = repair_mesh(v, f, rng=np.random.default_rng(0))
    assert not r.watertight and r.ambiguous_fraction < 0.01
    assert any("left open" in a for a in r.actions)
    s = sample_sdf_mesh(r.vertices, r.faces, CFG, np.random.default_rng(1))
    exact = np.linalg.norm(s.points.astype(np.float64), axis=1) - 0.8
    clear = (np.abs(exact) > 0.01) & (s.points[:, 2] < 0.6)
    assert (np.sign(s.sdf[clear]) == np.sign(exact[clear])).all()


def test_open_mesh_with_ambiguous_winding_number_refused():
    v, f = _capped_sphere(0.5)
    with pytest.raises(InputError, match="ambiguous at .* of probe points"):
        repair_mesh(v, f)


def test_overlapping_components_are_united():
    a = trimesh.creation.box(extents=(0.8, 0.8, 0.8))
    b = trimesh.creation.box(extents=(0.8, 0.8, 0.8))
    b.apply_translation((0.4, 0.4, 0.0))
    both = trimesh.util.concatenate([a, b])
    r = repair_mesh(both.vertices, both.faces)
    assert r.watertight and r.actions == ["united 2 closed components"]
    s = sample_sdf_mesh(r.vertices, r.faces, CFG, np.random.default_rng(0))
    x = s.points.astype(np.float64)
    exact = np.minimum(box_sdf(x, np.full(3, 0.4)), box_sdf(x - [0.4, 0.4, 0.0], np.full(3, 0.4)))
    # the union's SDF is min() outside; inside it is exact only up to the boxes' corners
    outside = exact > 0
    np.testing.assert_allclose(s.sdf[outside], exact[outside], atol=1e-5)
    assert (s.sdf[~outside] <= 1e-6).all()
    assert not repair_mesh(both.vertices, both.faces, repair=False).actions


# ---------------------------------------------------------------- point clouds
def _sphere_cloud(n: int, r: float, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return r * p / np.linalg.norm(p, axis=1, keepdims=True)


def test_pointcloud_sdf_plane_is_exact():
    g = np.linspace(-1, 1, 41)
    pts = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    q = np.random.default_rng(0).uniform(-0.5, 0.5, (300, 3))
    d = pointcloud_signed_distance(q, pts, normals, k=8)
    assert (np.sign(d) == np.sign(q[:, 2])).all()
    brute = np.sqrt(((q[:, None] - pts[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(np.abs(d), brute, atol=1e-12)


def test_pointcloud_sdf_sphere_signs_and_magnitudes():
    r = 0.8
    pts = _sphere_cloud(4000, r)
    s = sample_sdf_pointcloud(pts, pts * 3.0, CFG, np.random.default_rng(0))
    assert s.points.shape == (5000, 3) and s.sdf.dtype == np.float32
    assert s.surface_points.shape == (800, 3)
    np.testing.assert_allclose(np.linalg.norm(s.surface_normals, axis=1), 1.0, atol=1e-6)
    exact = np.linalg.norm(s.points.astype(np.float64), axis=1) - r
    clear = np.abs(exact) > 0.05
    assert (np.sign(s.sdf[clear]) == np.sign(exact[clear])).all()
    assert (np.sign(s.sdf) == np.sign(exact)).mean() > 0.95
    # distance to the nearest sample is never below the distance to the sphere
    assert (np.abs(s.sdf) >= np.abs(exact) - 1e-6).all()
    brute = np.sqrt(((s.points[::50, None].astype(np.float64) - pts[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(np.abs(s.sdf[::50]), brute, atol=1e-6)


def test_pointcloud_validation():
    pts = _sphere_cloud(50, 1.0)
    with pytest.raises(InputError, match="zero length"):
        sample_sdf_pointcloud(pts, np.zeros_like(pts), CFG, np.random.default_rng(0))
    with pytest.raises(InputError, match="shape of points"):
        sample_sdf_pointcloud(pts, pts[:10], CFG, np.random.default_rng(0))
    with pytest.raises(InputError, match="non-finite"):
        sample_sdf_pointcloud(pts, np.full_like(pts, np.nan), CFG, np.random.default_rng(0))


def test_estimated_normals_are_outward():
    pts = _sphere_cloud(2000, 0.7) * [1.0, 0.6, 0.4]
    n = estimate_normals(pts, k=10)
    grad = pts / np.array([1.0, 0.6, 0.4]) ** 2  # ellipsoid gradient, outward
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", n, grad) > 0.9).mean() > 0.98
    assert (np.einsum("ij,ij->i", n, grad) > 0).all()
    # two separate spheres: each oriented outward on its own
    two = np.concatenate([_sphere_cloud(800, 0.3) - 0.5, _sphere_cloud(800, 0.3, seed=1) + 0.5])
    n = estimate_normals(two, k=10)
    centre = np.where(np.arange(1600)[:, None] < 800, -0.5, 0.5)
    assert (np.einsum("ij,ij->i", n, two - centre) > 0).all()


def test_estimated_normals_of_a_thin_plate_face_apart():
    # a plate 0.08 thick, ~6 sampling spacings: the two sides must get opposite normals
    plate = trimesh.creation.box(extents=(1.6, 0.08, 0.6))
    pts, face = trimesh.sample.sample_surface(plate, 4000, seed=0)
    n = estimate_normals(pts, k=10)
    agree = np.einsum("ij,ij->i", n, plate.face_normals[face]) > 0
    assert agree.mean() > 0.99
    top, bottom = pts[:, 1] > 0.039, pts[:, 1] < -0.039
    assert (n[top, 1] > 0).mean() > 0.99 and (n[bottom, 1] < 0).mean() > 0.99


def test_large_clouds_are_oriented_on_a_subset():
    pts = _sphere_cloud(3000, 0.8, seed=2)
    n = estimate_normals(pts, k=10, max_points=1000)
    assert (np.einsum("ij,ij->i", n, pts) > 0).all()


def test_normals_input_validation():
    with pytest.raises(InputError, match="n >= 4"):
        estimate_normals(np.zeros((3, 3)))
    with pytest.raises(InputError, match="non-finite"):
        estimate_normals(np.full((10, 3), np.nan))
