"""No-TanAnal cue: shortest paths with dihedral-angle edge costs."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from genanalysis.analysis import normal_angle_distance
from genanalysis.errors import ConfigError, InputError


def grid(n):
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    return np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]


def knn(P, k):
    return cKDTree(P).query(P, k + 1)[1][:, 1:]


def test_flat_grid_is_manhattan_distance():
    n = 6
    P = grid(n)
    N = np.tile([0.0, 0.0, 1.0], (n * n, 1))
    nb = np.array([[j for j in range(n * n) if abs(np.abs(P[j] - P[i]).sum() - 1) < 1e-9] + [-1] * (4 - sum(abs(np.abs(P[j] - P[i]).sum() - 1) < 1e-9 for j in range(n * n))) for i in range(n * n)])
    D = normal_angle_distance(P, N, nb, angle_weight=0.0)
    manhattan = np.abs(P[:, None, :2] - P[None, :, :2]).sum(-1)
    np.testing.assert_allclose(D, manhattan, rtol=1e-6)  # mean edge length is 1
    assert D.dtype == np.float32


def step_profile():
    """Floor (z = 0, x < 0), riser (x = 0), top (z = 1, x > 0): the solid z < 0 or (x > 0, z < 1).

    The floor-riser crease is concave, the riser-top crease convex.
    """
    t = np.linspace(0, 1, 8)[1:-1]
    y = np.linspace(0, 1, 6)
    T, Y = (a.ravel() for a in np.meshgrid(t, y, indexing="ij"))
    floor = np.c_[-T, Y, 0 * T]
    riser = np.c_[0 * T, Y, T]
    top = np.c_[T, Y, 1 + 0 * T]
    P = np.vstack([floor, riser, top])
    N = np.vstack([np.tile([0, 0, 1.0], (T.size, 1)), np.tile([-1.0, 0, 0], (T.size, 1)), np.tile([0, 0, 1.0], (T.size, 1))])
    part = np.repeat([0, 1, 2], T.size)
    return P, N, part


def test_concave_crease_costs_more_than_convex():
    P, N, part = step_profile()
    D = normal_angle_distance(P, N, knn(P, 8), angle_weight=0.5, convex_factor=0.2)
    assert np.allclose(D, D.T) and np.all(np.diag(D) == 0)
    concave = D[np.ix_(part == 0, part == 1)].mean()
    convex = D[np.ix_(part == 2, part == 1)].mean()
    assert concave > 1.2 * convex
    # equal factors: the two creases cost the same (the profile is symmetric)
    D1 = normal_angle_distance(P, N, knn(P, 8), angle_weight=0.5, convex_factor=1.0)
    np.testing.assert_allclose(D1[np.ix_(part == 0, part == 1)].mean(), D1[np.ix_(part == 2, part == 1)].mean(), rtol=1e-3)  # kNN ties


def test_disconnected_components_get_a_finite_large_distance():
    P = np.vstack([grid(3), grid(3) + 100.0])
    N = np.tile([0.0, 0.0, 1.0], (18, 1))
    D = normal_angle_distance(P, N, knn(P, 3))
    assert np.all(np.isfinite(D))
    assert D[:9, 9:].min() > D[:9, :9].max()


def test_bad_inputs():
    P = grid(3)
    N = np.tile([0.0, 0.0, 1.0], (9, 1))
    nb = knn(P, 3)
    with pytest.raises(InputError, match="normals"):
        normal_angle_distance(P, N[:5], nb)
    N0 = N.copy()
    N0[4] = 0.0
    with pytest.raises(InputError, match="normal of sample 4 is zero"):
        normal_angle_distance(P, N0, nb)
    with pytest.raises(InputError, match="index"):
        normal_angle_distance(P, N, nb + 9)
    with pytest.raises(InputError, match="no edges"):
        normal_angle_distance(P, N, -np.ones((9, 2), dtype=int))
    with pytest.raises(ConfigError, match="angle_weight"):
        normal_angle_distance(P, N, nb, angle_weight=2.0)
