"""Affine-fit distance: exact affine fields, two-part separation, naive float64 loop, chunking."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from genanalysis import testing
from genanalysis.analysis import affine_fit_distance, field_weights, local_affine_fits
from genanalysis.analysis.distance import symmetric_traceless_projector
from genanalysis.errors import ConfigError, InputError


def box_surface(lo, hi, n, rng):
    return testing.box_surface(lo, hi, n, rng)[0]


two_boxes = testing.slab_and_plate


def skew(c):
    return np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])


def knn(P, k=10):
    return cKDTree(P).query(P, k + 1)[1][:, 1:]


def naive_distance(P, U, lam, nb, mu, ridge):
    """Per (i, l) least squares on explicit 12-unknown design rows, float64 loops."""
    n, l = P.shape[0], U.shape[0]
    w = field_weights(lam)
    D2 = np.zeros((n, n))
    for i in range(n):
        Ni = [i] + [j for j in nb[i] if j >= 0 and j != i]
        c = P[Ni].mean(axis=0)
        rho = sum(np.sum((P[j] - c) ** 2) for j in Ni)
        rows = []
        for j in Ni:
            K = np.zeros((3, 12))
            for a in range(3):
                K[a, 3 * a: 3 * a + 3] = P[j]
                K[a, 9 + a] = 1.0
            rows.append(K)
        E = np.vstack(rows)
        pen = np.zeros((18, 12))
        for a in range(3):  # rows giving the entries of sym(A) - tr(A)/3 I
            for b in range(3):
                r = pen[3 * a + b]
                r[3 * a + b] += 0.5
                r[3 * b + a] += 0.5
                if a == b:
                    r[[0, 4, 8]] -= 1.0 / 3.0
        pen[:9] *= np.sqrt(mu * rho)
        pen[9:, :9] = np.sqrt(ridge * rho) * np.eye(9)
        Ebig = np.vstack([E, pen])
        for li in range(l):
            rhs = np.concatenate([np.concatenate([U[li, j] for j in Ni]), np.zeros(18)])
            x = np.linalg.lstsq(Ebig, rhs, rcond=None)[0]
            A, b = x[:9].reshape(3, 3), x[9:]
            for j in range(n):
                D2[i, j] += w[li] * np.sum((A @ P[j] + b - U[li, j]) ** 2)
    D = np.sqrt(D2)
    D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D


def test_exactly_affine_field_gives_zero_distance():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(80, 3))  # volumetric: every neighbourhood spans 3D
    U = np.stack([P @ rng.normal(size=(3, 3)).T + rng.normal(size=3) for _ in range(3)])
    D = affine_fit_distance(P, U, np.array([1.0, 2.0, 5.0]), knn(P), sym_penalty=0.0)
    assert D.dtype == np.float32 and D.shape == (80, 80)
    assert np.abs(D).max() < 1e-5 * np.abs(U).max()


def test_similarity_field_on_planar_faces_needs_the_rigid_completion():
    # on flat faces the fit cannot see A n; the penalty on sym0(A) restores it
    rng = np.random.default_rng(1)
    P = box_surface([0, 0, 0], [2, 2, 2], 600, rng)  # most neighbourhoods are flat
    A = 0.4 * np.eye(3) + skew([0.3, -1.0, 0.5])
    U = (P @ A.T + [0.1, 0.2, 0.3])[None]
    scale = np.abs(U).max()
    D_pen = affine_fit_distance(P, U, np.ones(1), knn(P))
    D_plain = affine_fit_distance(P, U, np.ones(1), knn(P), sym_penalty=0.0)
    assert D_pen.max() < 1e-4 * scale
    assert np.median(D_plain) > 1e-2 * scale


def test_two_parts_with_independent_affine_fields_separate():
    rng = np.random.default_rng(2)
    P, lab = two_boxes(400, rng)
    l = 5
    U = np.zeros((l, len(P), 3))
    for li in range(l):
        for k in range(2):
            A = 0.3 * rng.normal() * np.eye(3) + skew(rng.normal(size=3)) + 0.1 * rng.normal(size=(3, 3))
            U[li, lab == k] = P[lab == k] @ A.T + rng.normal(size=3)
    D = affine_fit_distance(P, U, np.linspace(1.0, 3.0, l), knn(P))
    same = lab[:, None] == lab[None, :]
    ratio = np.median(D[~same]) / np.median(D[same])
    assert ratio > 10.0, ratio


@pytest.mark.parametrize("mu", [0.0, 0.05])
def test_matches_naive_loop(mu):
    rng = np.random.default_rng(3)
    P = np.vstack([box_surface([0, 0, 0], [1, 0.5, 0.3], 20, rng), rng.normal(size=(10, 3))])
    U = rng.normal(size=(3, len(P), 3))
    lam = np.array([0.5, 1.0, 4.0])
    nb = knn(P, 6)
    nb[::4, -2:] = -1  # ragged neighbourhoods
    nb[1, 0] = 1  # a row naming the sample itself
    ref = naive_distance(P, U, lam, nb, mu, 1e-8)
    D = affine_fit_distance(P, U, lam, nb, sym_penalty=mu, ridge=1e-8)
    np.testing.assert_allclose(D, ref, rtol=2e-5, atol=1e-5 * ref.max())


def test_chunking_invariance_and_symmetry():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(60, 3))
    U = rng.normal(size=(4, 60, 3))
    lam = np.array([1.0, 2.0, 3.0, 4.0])
    one = affine_fit_distance(P, U, lam, knn(P), max_bytes=1)
    big = affine_fit_distance(P, U, lam, knn(P), max_bytes=2**30)
    np.testing.assert_array_equal(one, big)
    assert np.array_equal(big, big.T) and np.all(np.diag(big) == 0) and np.all(big >= 0)
    mx = affine_fit_distance(P, U, lam, knn(P), symmetrize="max")
    assert np.array_equal(mx, mx.T) and np.all(mx >= big - 1e-6)


def test_local_fit_recovers_affine_map_and_handles_degenerate_neighbourhoods():
    rng = np.random.default_rng(5)
    P = rng.normal(size=(40, 3))
    A0, b0 = rng.normal(size=(3, 3)), rng.normal(size=3)
    A, b = local_affine_fits(P, (P @ A0.T + b0)[None], knn(P, 8), sym_penalty=0.0)
    np.testing.assert_allclose(A[0], np.broadcast_to(A0, (40, 3, 3)), atol=1e-6)
    np.testing.assert_allclose(b[0], np.broadcast_to(b0, (40, 3)), atol=1e-6)
    # collinear and single-point neighbourhoods stay finite
    line = np.c_[np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)]
    D = affine_fit_distance(line, rng.normal(size=(2, 10, 3)), np.ones(2), knn(line, 3))
    assert np.all(np.isfinite(D))
    lone = -np.ones((10, 2), dtype=int)
    D = affine_fit_distance(line, rng.normal(size=(2, 10, 3)), np.ones(2), lone)
    assert np.all(np.isfinite(D))


def test_projector_is_the_symmetric_traceless_norm():
    rng = np.random.default_rng(6)
    A = rng.normal(size=(3, 3))
    S = 0.5 * (A + A.T) - np.trace(A) / 3 * np.eye(3)
    Pm = symmetric_traceless_projector()
    np.testing.assert_allclose(A.ravel() @ Pm @ A.ravel(), np.sum(S**2))
    np.testing.assert_allclose(Pm @ Pm, Pm, atol=1e-12)
    assert np.isclose(np.trace(Pm), 5.0)


def test_field_weights():
    np.testing.assert_allclose(field_weights(np.array([1.0, 2.0, 4.0])), [1.0, 0.5, 0.25])
    w = field_weights(np.array([-1e-15, 0.0, 1.0]))  # rigid motions: lambda ~ 0
    assert np.all(np.isfinite(w)) and w.max() == 1.0 and w[2] == pytest.approx(1e-6)
    np.testing.assert_array_equal(field_weights(np.zeros(3)), np.ones(3))


def test_bad_inputs():
    P = np.zeros((5, 3))
    U = np.zeros((2, 5, 3))
    nb = np.zeros((5, 2), dtype=int)
    with pytest.raises(InputError, match="points"):
        affine_fit_distance(np.zeros((5, 2)), U, np.ones(2), nb)
    with pytest.raises(InputError, match="fields"):
        affine_fit_distance(P, np.zeros((2, 4, 3)), np.ones(2), nb)
    with pytest.raises(InputError, match="eigenvalues"):
        affine_fit_distance(P, U, np.ones(3), nb)
    with pytest.raises(InputError, match="neighbors"):
        affine_fit_distance(P, U, np.ones(2), nb.astype(float))
    with pytest.raises(InputError, match="index 5"):
        affine_fit_distance(P, U, np.ones(2), nb + 5)
    with pytest.raises(InputError, match="non-finite"):
        affine_fit_distance(P, np.full((2, 5, 3), np.nan), np.ones(2), nb)
    with pytest.raises(ConfigError, match="symmetrize"):
        affine_fit_distance(P, U, np.ones(2), nb, symmetrize="min")
    with pytest.raises(InputError, match="empty"):
        affine_fit_distance(P, U, np.ones(2), -np.ones((5, 2), dtype=int), include_self=False)
