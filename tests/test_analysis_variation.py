"""Stage II variation fields: H = MᵀLM eigenpairs against analytic and brute-force values."""

import numpy as np
import pytest
import scipy.sparse

from genanalysis.analysis import variation_fields
from genanalysis.errors import ConfigError, InputError


def path_laplacian_3d(n):
    """Graph Laplacian of the path 0-1-...-(n-1), kron I3 (ordering 3 i + c)."""
    e = np.ones(n - 1)
    Lg = scipy.sparse.diags([np.r_[1.0, 2 * np.ones(n - 2), 1.0], -e, -e], [0, 1, -1])
    return scipy.sparse.kron(Lg, scipy.sparse.eye(3)).tocsr()


def test_translation_fields_have_analytic_energies():
    # columns: x-translation of all samples (energy 0), of the first half (one cut
    # edge: energy 1), and y-translation of the first quarter scaled by 2 (energy 4)
    n = 8
    M = np.zeros((n, 3, 3))
    M[:, 0, 0] = 1.0
    M[: n // 2, 0, 1] = 1.0
    M[: n // 4, 1, 2] = 2.0
    L = path_laplacian_3d(n)
    H = np.array([[0, 0, 0], [0, 1, 0], [0, 0, 4.0]])
    res = variation_fields(M, L, num_fields=3)
    np.testing.assert_allclose(res.eigenvalues, np.linalg.eigvalsh(H), atol=1e-12)
    # first field: the rigid translation of everything
    u0 = res.fields[0]
    assert np.allclose(np.abs(u0[:, 0]), 1.0) and np.allclose(u0[:, 1:], 0.0)


def test_matches_brute_force_energy_matrix():
    rng = np.random.default_rng(0)
    n, q = 12, 5
    M = rng.normal(size=(n, 3, q))
    L = path_laplacian_3d(n) + 0.1 * scipy.sparse.eye(3 * n)
    Ld = L.toarray()
    H = np.empty((q, q))
    for a in range(q):
        for b in range(q):
            H[a, b] = M[:, :, a].ravel() @ Ld @ M[:, :, b].ravel()
    lam_ref = np.linalg.eigvalsh(H)[:3]
    for Lin in (L, Ld):
        res = variation_fields(M, Lin, num_fields=3)
        np.testing.assert_allclose(res.eigenvalues, lam_ref, rtol=1e-10)
        V = res.coefficients
        np.testing.assert_allclose(H @ V, V * res.eigenvalues, atol=1e-9)
        np.testing.assert_allclose(res.fields, np.einsum("icq,ql->lic", M, V), atol=1e-12)
        assert res.fields.shape == (3, n, 3) and res.coefficients.shape == (q, 3)


def test_generalized_problem_normalises_displacement():
    rng = np.random.default_rng(1)
    n, q = 10, 4
    M = rng.normal(size=(n, 3, q)) * np.array([1.0, 10.0, 0.1, 3.0])
    L = path_laplacian_3d(n)
    res = variation_fields(M, L, num_fields=4, generalized=True, ridge=0.0)
    Mf = M.reshape(3 * n, q)
    H, B = Mf.T @ (L @ Mf), Mf.T @ Mf
    V = res.coefficients
    np.testing.assert_allclose(H @ V, B @ V * res.eigenvalues, atol=1e-8 * np.abs(H).max())
    np.testing.assert_allclose(np.linalg.norm(res.fields.reshape(4, -1), axis=1), 1.0, rtol=1e-8)
    # the Rayleigh quotient normalised by |d|^2 is what is minimised
    rq = [(Mf @ v) @ (L @ (Mf @ v)) / np.sum((Mf @ v) ** 2) for v in V.T]
    np.testing.assert_allclose(res.eigenvalues, rq, rtol=1e-8)


def test_generalized_ridge_handles_rank_deficient_operator():
    rng = np.random.default_rng(2)
    n = 6
    M = rng.normal(size=(n, 3, 3))
    M[..., 2] = M[..., 0]  # duplicated column: Mᵀ M singular
    res = variation_fields(M, path_laplacian_3d(n), num_fields=2, generalized=True)
    assert np.all(np.isfinite(res.eigenvalues)) and np.all(np.isfinite(res.fields))


def test_bad_inputs():
    L = path_laplacian_3d(4)
    with pytest.raises(InputError, match="shape"):
        variation_fields(np.zeros((4, 2, 3)), L)
    with pytest.raises(InputError, match="L must have shape"):
        variation_fields(np.zeros((5, 3, 3)), L)
    with pytest.raises(ConfigError, match="num_fields"):
        variation_fields(np.ones((4, 3, 3)), L, num_fields=4)
    M = np.ones((4, 3, 3))
    M[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        variation_fields(M, L, num_fields=2)
