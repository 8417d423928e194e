"""Stage III matching on the analytic two-box family, whose true correspondence is known."""

import numpy as np
import pytest
import torch

from genanalysis.aaap.analytic import two_box_family
from genanalysis.aaap.energy import aaap_matrices
from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.surface import marching_cubes_points, newton_project, sdf_gradients
from genanalysis.errors import InputError
from genanalysis.matching.propagate import (confidence, inside_fraction, local_distortion, match_shapes,
                                            project_jointly)


@pytest.fixture(scope="module")
def family():
    return two_box_family()


@pytest.fixture(scope="module")
def source(family):
    z0 = torch.zeros(3, dtype=torch.float64)
    pts = marching_cubes_points(family.sdf, z0, 400, resolution=48)
    return z0, np.asarray(pts, dtype=np.float64)


def _true_target(family, points, z0, z1):
    """x' = c + A(z1) A(z0)^-1 (x - c) on the box each point belongs to."""
    x = torch.as_tensor(points)
    u1, u2 = family._local(x, z0)
    h = family.halves
    first = (torch.abs(u1) - h[0]).max(-1).values <= (torch.abs(u2) - h[1]).max(-1).values
    A1, A2 = family.maps(z1)
    c = family.centers
    x1 = c[0] + u1 @ A1.T
    x2 = c[1] + u2 @ A2.T
    return torch.where(first[:, None], x1, x2).numpy()


def test_distortion_of_rigid_motions_is_zero():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(60, 3))
    nb = knn_neighborhoods(p, None, 8)
    mats = aaap_matrices(p, nb, 0.01, 0.01)
    assert np.abs(local_distortion(p, p + np.array([0.3, -0.1, 0.2]), mats)).max() < 1e-9
    w = np.array([0.02, -0.05, 0.03])
    assert np.abs(local_distortion(p, p + np.cross(w, p), mats)).max() < 1e-8
    # a bend (non-affine) is distorted
    bent = p + 0.2 * np.stack([np.zeros(60), p[:, 0] ** 2, np.zeros(60)], 1)
    assert local_distortion(p, bent, mats).mean() > 1e-3


def test_confidence():
    w = confidence(np.array([0.0, 1.0, 2.0, 3.0]))
    assert w[0] == 1.0 and np.all(np.diff(w) < 0)
    np.testing.assert_allclose(w[1], np.exp(-1 / (2 * 1.5 ** 2)))
    assert np.all(confidence(np.zeros(5)) == 1)


@pytest.mark.parametrize("iterations, refresh", [(8, True), (3, False)])
def test_match_lands_on_target_and_follows_true_motion(family, source, iterations, refresh):
    z0, p0 = source
    z1 = torch.tensor([0.3, 0.25, 0.2], dtype=torch.float64)
    res = match_shapes(family.sdf, z0, z1, p0, num_steps=3, k=10, tol=1e-6, max_projection_iterations=iterations,
                       refresh_energy=refresh)
    g = sdf_gradients(family.sdf, torch.as_tensor(res.points), z1, with_grad_z=False).values
    assert res.max_residual < 1e-6 and float(g.abs().max()) < 1e-6
    assert len(res.path) == 5 and res.weight.shape == (len(p0),)
    assert np.all((res.weight > 0) & (res.weight <= 1))
    truth = _true_target(family, p0, z0, z1)
    err = np.linalg.norm(res.points - truth, axis=1)
    naive = np.linalg.norm(p0 - truth, axis=1)
    # the true motion moves points by up to ~0.2; matched points stay within a few % of the diagonal
    assert err.mean() < 0.1 * naive.mean()
    assert err.mean() < 0.01


def test_fallback_moves_only_the_points_off_the_level_set(family, source):
    z0, p0 = source
    on = newton_project(family.sdf, torch.as_tensor(p0), z0, steps=20).numpy()
    normals = sdf_gradients(family.sdf, torch.as_tensor(on), z0, with_grad_z=False).grad_x.numpy()
    off = np.arange(len(on)) % 3 == 0
    start = on + 0.01 * off[:, None] * normals / np.linalg.norm(normals, axis=1, keepdims=True)
    mats = aaap_matrices(start, knn_neighborhoods(start, normals, 10), 0.01, 0.01)
    tol = 1e-6
    assert np.abs(sdf_gradients(family.sdf, torch.as_tensor(on), z0, with_grad_z=False).values.numpy()).max() < tol
    proj = project_jointly(family.sdf, z0, start, mats, tol=tol, max_iterations=0)  # no joint step: fallback alone
    np.testing.assert_array_equal(proj.points[~off], start[~off])
    assert proj.max_residual < tol and np.abs(proj.points[off] - start[off]).max() > 1e-3
    np.testing.assert_allclose(proj.residuals, np.abs(sdf_gradients(family.sdf, torch.as_tensor(proj.points), z0,
                                                                    with_grad_z=False).values.numpy()), atol=1e-12)


def test_inside_fraction_ends_moves_on_the_cube():
    p = np.array([[0.0, 0, 0], [0.5, 0, 0], [0.0, 0, 0], [2.0, 0, 0], [0.0, -0.9, 0.0]])
    d = np.array([[0.1, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [0.1, 0, 0], [3.0, -0.2, 0.0]])
    t = inside_fraction(p, d, 1.0)
    np.testing.assert_allclose(t, [1.0, 0.5, 1.0, 0.0, 1.0 / 3.0])
    assert np.abs(p[:3] + t[:3, None] * d[:3]).max() <= 1.0 + 1e-12 and np.abs(p[4] + t[4] * d[4]).max() <= 1.0


def test_joint_projection_keeps_points_in_the_trained_cube():
    """Where the level set is nearly flat in x (g = tanh(5 (x - 0.5)) far from x = 0.5), the
    linearised correction is hundreds of units long; the projection must keep points in [-1, 1]^3."""
    def sdf(x, z):
        return torch.tanh(5.0 * (x[:, 0] - 0.5)) + 0.0 * z.sum()

    rng = np.random.default_rng(0)
    start = np.column_stack([rng.uniform(-0.9, -0.7, 60), rng.uniform(-0.5, 0.5, (60, 2))])
    z = torch.zeros(2, dtype=torch.float64)
    mats = aaap_matrices(start, knn_neighborhoods(start, None, 8), 0.01, 0.01)
    free = project_jointly(sdf, z, start, mats, tol=1e-6, max_iterations=1, fallback_steps=0, bound=None)
    assert np.abs(free.points).max() > 10.0  # the failure the bound prevents
    kept = project_jointly(sdf, z, start, mats, tol=1e-6, max_iterations=3, fallback_steps=0)
    assert np.isfinite(kept.points).all() and np.abs(kept.points).max() <= 1.0 + 1e-9


def test_bad_codes(family, source):
    z0, p0 = source
    with pytest.raises(InputError):
        match_shapes(family.sdf, z0, torch.zeros(4, dtype=torch.float64), p0)
    with pytest.raises(InputError):
        match_shapes(family.sdf, z0, z0, p0[:, :2])


def test_round_trip_fallback_replaces_exactly_the_points_that_do_not_come_back():
    from genanalysis.matching.consistency import round_trip_fallback

    A = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    B = A + 0.01  # frame-nn of A[i] is B[i]
    forward = {"source_points": A, "nearest": np.array([0, 1, 2, 3]), "target_points": A + 5.0,
               "weight": np.array([0.9, 0.8, 0.7, 0.6])}
    backward = {"nearest": np.array([0, 1, 3, 2])}  # 2 -> 2 -> 3 and 3 -> 3 -> 2 miss by sqrt(2)
    out = round_trip_fallback(A, B, forward, backward, tol=1.0)
    np.testing.assert_array_equal(out["replaced"], [False, False, True, True])
    np.testing.assert_array_equal(out["target_points"][:2], A[:2] + 5.0)
    np.testing.assert_array_equal(out["target_points"][2:], B[2:])
    np.testing.assert_array_equal(out["nearest"], [0, 1, 2, 3])
    np.testing.assert_array_equal(out["weight"], forward["weight"])
    assert not round_trip_fallback(A, B, forward, backward, tol=1.5)["replaced"].any()  # sqrt(2) < 1.5
    with pytest.raises(InputError, match="does not fit"):
        round_trip_fallback(A, B[:3], forward, backward, tol=1.0)


def test_lost_points_take_frame_nn_with_weight_zero():
    from genanalysis.matching.stage import landed_points

    target = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    source = np.array([[0.1, 0, 0], [0.9, 1, 0], [0.0, 0.9, 0]])
    projected = np.array([[1.0, 0.05, 0], [9.0, 9.0, 9.0], [0.0, 1.0, 0]])  # the second ended far off
    points, nearest, weight = landed_points(projected, np.array([0.8, 0.9, 0.7]), np.array([True, True, False]),
                                            source, target)
    np.testing.assert_allclose(points[0], projected[0])  # a landed point stays where it landed
    assert nearest[0] == 1 and weight[0] == 0.8
    np.testing.assert_allclose(points[1], target[3])  # far from every target sample: frame-nn's point
    np.testing.assert_allclose(points[2], target[2])  # did not reach the level set: frame-nn's point
    assert nearest.tolist()[1:] == [3, 2] and weight.tolist()[1:] == [0.0, 0.0]
