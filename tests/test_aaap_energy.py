"""AAAP energy matrices against brute-force per-sample least squares (float64)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from genanalysis.aaap.energy import (aaap_energy, aaap_matrices, affine_basis, affine_from_coefficients,
                                     num_coefficients, penalty_diagonal)
from genanalysis.aaap.neighbors import Neighborhoods, knn_neighborhoods
from genanalysis.errors import InputError


def _cross(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _brute_force(points, nbhd, d, mu_r, mu_s, model, penalty):
    """Per-sample least squares solved directly; returns (energy, y (n, 9))."""
    basis = affine_basis()[: num_coefficients(model)]
    R = penalty_diagonal(mu_r, mu_s, model)
    total = 0.0
    ys = np.zeros((len(points), 9))
    for i in range(len(points)):
        rows, rhs, rho = [], [], 0.0
        for s in range(1, nbhd.index.shape[1]):
            if not nbhd.mask[i, s]:
                continue
            j = nbhd.index[i, s]
            e = points[i] - points[j]
            rows.append(np.stack([b @ e for b in basis], 1))
            rhs.append(d[i] - d[j])
            rho += e @ e
        rho = 1.0 if penalty == "absolute" else rho
        rows.append(np.diag(np.sqrt(rho * R)))
        rhs.append(np.zeros(len(R)))
        A, b = np.concatenate(rows), np.concatenate(rhs)
        y, *_ = np.linalg.lstsq(A, b, rcond=None)
        total += ((A @ y - b) ** 2).sum()
        ys[i, : len(R)] = y
    return total, ys


def _naive_L(points, nbhd, mu_r, mu_s, model, penalty):
    """Dense L from a loop over samples (reference for the vectorised assembly)."""
    n = len(points)
    basis = affine_basis()[: num_coefficients(model)]
    R = np.diag(penalty_diagonal(mu_r, mu_s, model))
    L = np.zeros((3 * n, 3 * n))
    for i in range(n):
        p = len(basis)
        G = np.zeros((p, p))
        W = np.zeros((p, 3 * n))
        K = np.zeros((3 * n, 3 * n))
        rho = 0.0
        for s in range(1, nbhd.index.shape[1]):
            if not nbhd.mask[i, s]:
                continue
            j = nbhd.index[i, s]
            e = points[i] - points[j]
            E = np.stack([b @ e for b in basis], 1)
            D = np.zeros((3, 3 * n))
            D[:, 3 * i:3 * i + 3] += np.eye(3)
            D[:, 3 * j:3 * j + 3] -= np.eye(3)
            G += E.T @ E
            W += E.T @ D
            K += D.T @ D
            rho += e @ e
        G += (1.0 if penalty == "absolute" else rho) * R
        L += K - W.T @ np.linalg.pinv(G) @ W
    return L


@pytest.fixture
def cloud():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(40, 3))
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    return points, knn_neighborhoods(points, normals, k=6, max_angle=60.0)


def test_basis_is_orthonormal_and_traceless():
    b = affine_basis()
    gram = np.einsum("aij,bij->ab", b[4:], b[4:])
    np.testing.assert_allclose(gram, np.eye(5), atol=1e-14)
    np.testing.assert_allclose(np.trace(b[4:], axis1=1, axis2=2), 0, atol=1e-14)
    np.testing.assert_allclose(b[4:], np.swapaxes(b[4:], 1, 2))
    w, e = np.array([0.3, -1.0, 2.0]), np.array([1.0, 0.5, -0.2])
    np.testing.assert_allclose(np.einsum("b,bij->ij", w, b[1:4]) @ e, np.cross(w, e), atol=1e-14)


@pytest.mark.parametrize("model", ["aaap", "acap"])
@pytest.mark.parametrize("penalty", ["relative", "absolute"])
def test_energy_equals_brute_force_least_squares(cloud, model, penalty):
    points, nbhd = cloud
    assert not nbhd.mask.all()  # the normal filter dropped some neighbours
    mats = aaap_matrices(points, nbhd, mu_r=0.3, mu_s=0.7, model=model, penalty=penalty)
    rng = np.random.default_rng(0)
    for _ in range(3):
        d = rng.normal(size=points.shape)
        ref, y_ref = _brute_force(points, nbhd, d, 0.3, 0.7, model, penalty)
        np.testing.assert_allclose(aaap_energy(mats.L, d), ref, rtol=1e-7)
        np.testing.assert_allclose((mats.B @ d.ravel()).reshape(-1, 9), y_ref, atol=1e-6)


def test_vectorised_assembly_matches_naive_loop(cloud):
    points, nbhd = cloud
    mats = aaap_matrices(points, nbhd, mu_r=1.0, mu_s=0.1)
    L_ref = _naive_L(points, nbhd, 1.0, 0.1, "aaap", "relative")
    np.testing.assert_allclose(mats.L.toarray(), L_ref, atol=1e-7 * abs(L_ref).max())
    assert abs(mats.L - mats.L.T).max() < 1e-12
    assert np.linalg.eigvalsh(mats.L.toarray()).min() > -1e-9


def test_rigid_motion_has_zero_energy(cloud):
    points, nbhd = cloud
    mats = aaap_matrices(points, nbhd, mu_r=1.0, mu_s=1.0)
    w, t = np.array([0.2, -0.5, 0.9]), np.array([1.0, 2.0, -3.0])
    d = np.cross(w, points) + t
    assert aaap_energy(mats.L, d) < 1e-8 * (d ** 2).sum()
    y = (mats.B @ d.ravel()).reshape(-1, 9)
    np.testing.assert_allclose(y[:, 1:4], np.broadcast_to(w, (len(points), 3)), atol=1e-6)
    np.testing.assert_allclose(y[:, [0, 4, 5, 6, 7, 8]], 0, atol=1e-6)
    # a finite small rotation is rigid up to second order
    theta = 1e-3
    Rz = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    d = points @ (Rz - np.eye(3)).T
    assert aaap_energy(mats.L, d) < 1e-5 * (d ** 2).sum()


def _lattice():
    """5^3 grid; interior samples keep their 6 axis neighbours, boundary samples none."""
    h = 0.1
    g = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    points = g * h
    lookup = {tuple(v): i for i, v in enumerate(g)}
    index = np.tile(np.arange(len(g))[:, None], (1, 7))
    mask = np.zeros((len(g), 7), dtype=bool)
    mask[:, 0] = True
    interior = ((g > 0) & (g < 4)).all(1)
    steps = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    for i in np.flatnonzero(interior):
        index[i, 1:] = [lookup[tuple(g[i] + np.array(s))] for s in steps]
        mask[i, 1:] = True
    return points, Neighborhoods(index, mask), interior.sum(), 6 * h * h


@pytest.mark.parametrize("mu_r, mu_s", [(1.0, 1.0), (0.01, 0.01), (0.5, 2.0)])
def test_global_affine_costs_exactly_the_penalties(mu_r, mu_s):
    points, nbhd, n_interior, rho = _lattice()
    mats = aaap_matrices(points, nbhd, mu_r=mu_r, mu_s=mu_s)
    s, c, a = 0.3, np.array([0.1, -0.4, 0.2]), np.array([0.5, -0.2, 0.1, 0.3, -0.6])
    X = affine_from_coefficients(np.concatenate([[s], c, a]))
    d = points @ X.T + np.array([0.2, 0.0, -1.0])
    # octahedral neighbourhood: sum_j e e^T = (rho/3) I, so each coefficient decouples:
    # s' = s/(1+mu_r) costs rho mu_r s^2/(1+mu_r); a' = a/(1+3 mu_s) costs rho mu_s |a|^2/(1+3 mu_s)
    expected = n_interior * rho * (mu_r * s ** 2 / (1 + mu_r) + mu_s * (a @ a) / (1 + 3 * mu_s))
    np.testing.assert_allclose(aaap_energy(mats.L, d), expected, rtol=1e-7)
    # ACAP cannot follow the shear: it pays the full shear energy (rho/3)|a|^2 per sample
    acap = aaap_matrices(points, nbhd, mu_r=mu_r, mu_s=mu_s, model="acap")
    expected_acap = n_interior * rho * (mu_r * s ** 2 / (1 + mu_r) + (a @ a) / 3)
    np.testing.assert_allclose(aaap_energy(acap.L, d), expected_acap, rtol=1e-7)


def test_degenerate_neighbourhoods_stay_finite():
    t = np.linspace(0, 1, 12)
    line = np.stack([t, 2 * t, -t], 1)  # collinear
    dup = np.repeat(np.random.default_rng(1).normal(size=(6, 3)), 3, axis=0)  # triplicated
    points = np.concatenate([line, dup])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    normals[-1] = [0.0, 0.0, -1.0]  # loses all its neighbours to the normal filter
    nbhd = knn_neighborhoods(points, normals, k=5)
    assert nbhd.mask[-1, 1:].sum() == 0
    for model in ("aaap", "acap"):
        for penalty in ("relative", "absolute"):
            mats = aaap_matrices(points, nbhd, 1.0, 1.0, model, penalty)
            assert np.isfinite(mats.L.data).all() and np.isfinite(mats.B.data).all()
            d = np.random.default_rng(2).normal(size=points.shape)
            e = aaap_energy(mats.L, d)
            ref, _ = _brute_force(points, nbhd, d, 1.0, 1.0, model, penalty)
            assert np.isfinite(e) and e >= -1e-9
            np.testing.assert_allclose(e, ref, rtol=1e-6)


def test_bad_arguments():
    points = np.random.default_rng(0).normal(size=(10, 3))
    nbhd = knn_neighborhoods(points, None, k=3)
    with pytest.raises(InputError, match="model"):
        aaap_matrices(points, nbhd, model="arap")
    with pytest.raises(InputError, match="penalty"):
        aaap_matrices(points, nbhd, penalty="weird")
    with pytest.raises(InputError, match="points"):
        aaap_matrices(points[:5], nbhd)
    with pytest.raises(InputError, match="mu"):
        aaap_matrices(points, nbhd, mu_r=-1.0)
    assert isinstance(aaap_matrices(points, nbhd).L, sp.csr_matrix)
