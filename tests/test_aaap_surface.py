"""Surface sampling, Newton projection, FPS and neighbourhoods."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.surface import (farthest_point_sampling, marching_cubes_points, newton_project,
                                      sdf_gradients)
from genanalysis.errors import InputError


def ellipsoid(x, z):
    """Not a true SDF: |D(z) x|^2 - r^2 (zero set an ellipsoid, gradient not unit)."""
    scale = torch.stack([1 + z[..., 0], 1 + 0 * z[..., 0], 1 + z[..., 1]], -1)
    return ((x / scale) ** 2).sum(-1) - 0.5 ** 2


def test_sdf_gradients_match_analytic():
    z = torch.tensor([0.2, -0.1], dtype=torch.float64)
    x = torch.randn(7, 3, dtype=torch.float64)
    gr = sdf_gradients(ellipsoid, x, z)
    s = torch.tensor([1.2, 1.0, 0.9], dtype=torch.float64)
    torch.testing.assert_close(gr.grad_x, 2 * x / s ** 2)
    torch.testing.assert_close(gr.grad_z[:, 0], -2 * x[:, 0] ** 2 / s[0] ** 3)
    torch.testing.assert_close(gr.grad_z[:, 1], -2 * x[:, 2] ** 2 / s[2] ** 3)


def test_newton_projection_reaches_level_set():
    z = torch.tensor([0.3, -0.2], dtype=torch.float64)
    seeds = torch.randn(200, 3, dtype=torch.float64) * 0.3 + 0.01
    seeds = seeds / seeds.norm(dim=1, keepdim=True) * 0.6
    p = newton_project(ellipsoid, seeds, z, steps=6)
    assert ellipsoid(p, z).abs().max() < 1e-10
    assert p.dtype == torch.float64 and not p.requires_grad


def test_marching_cubes_points_on_sphere():
    z = torch.zeros(2, dtype=torch.float64)
    p = marching_cubes_points(ellipsoid, z, 300, resolution=32, newton_steps=3)
    assert p.shape == (300, 3)
    np.testing.assert_allclose(p.norm(dim=1).numpy(), 0.5, atol=1e-8)
    # roughly uniform: nearest-neighbour distances vary little
    dist = torch.cdist(p, p) + torch.eye(300, dtype=p.dtype) * 10
    nn = dist.min(1).values
    assert nn.min() > 0.3 * nn.mean()


def test_marching_cubes_points_empty_level_set():
    with pytest.raises(InputError, match="level set"):
        marching_cubes_points(lambda x, z: (x ** 2).sum(-1) + 1.0, torch.zeros(1), 10, resolution=8)


def _naive_fps(points, n, start):
    chosen = [start]
    for _ in range(n - 1):
        d = np.linalg.norm(points[:, None] - points[chosen][None], axis=-1).min(1)
        chosen.append(int(np.argmax(d)))
    return np.array(chosen)


def test_farthest_point_sampling_matches_naive():
    pts = np.random.default_rng(0).random((300, 3))
    np.testing.assert_array_equal(farthest_point_sampling(pts, 40, start=5), _naive_fps(pts, 40, 5))
    assert len(farthest_point_sampling(pts[:10], 40)) == 10


def test_neighborhoods_brute_force_and_duplicates():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    pts = np.concatenate([pts, pts[:5]])  # duplicated samples
    nb = knn_neighborhoods(pts, None, k=6)
    assert (nb.index[:, 0] == np.arange(len(pts))).all()
    assert nb.mask.all()
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    for i in range(len(pts)):
        assert len(set(nb.index[i])) == 7
        others = nb.index[i, 1:]
        # the neighbours are among the 7 nearest (self at distance 0 may tie a duplicate)
        assert dist[i, others].max() <= np.sort(dist[i])[6] + 1e-12


def test_normal_filter_separates_thin_plate():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 10), np.linspace(0, 1, 10), indexing="ij"), -1).reshape(-1, 2)
    top = np.c_[g, np.full(len(g), 0.01)]
    bottom = np.c_[g, np.full(len(g), -0.01)]
    pts = np.concatenate([top, bottom])
    normals = np.concatenate([np.tile([0, 0, 1.0], (100, 1)), np.tile([0, 0, -1.0], (100, 1))])
    nb = knn_neighborhoods(pts, normals, k=8)
    side = np.arange(200) >= 100
    crossing = side[nb.index] != side[:, None]
    assert crossing.any()  # the unfiltered kNN does reach across the plate
    assert not (crossing & nb.mask).any()


def test_neighborhood_bad_input():
    with pytest.raises(InputError, match="points"):
        knn_neighborhoods(np.zeros((4, 2)))
    with pytest.raises(InputError, match="NaN"):
        knn_neighborhoods(np.full((4, 3), np.nan))
    with pytest.raises(InputError, match="normals"):
        knn_neighborhoods(np.zeros((4, 3)), np.zeros((3, 3)))
