"""Displacement operator M: constraint, KKT optimality, backends, the two-box check."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import torch

from genanalysis.aaap import AAAPSolver, aaap_operator, displacement_operator
from genanalysis.aaap.analytic import two_box_family
from genanalysis.aaap.surface import marching_cubes_points
from genanalysis.errors import InputError


def blob(x, z):
    """A smooth star-shaped family with q = 4."""
    r = x.norm(dim=-1)
    u = x / r[..., None]
    z = z.expand(*x.shape[:-1], 4)
    radius = 0.5 + 0.1 * (z[..., 0] * u[..., 0] + z[..., 1] * u[..., 1] ** 2 + z[..., 2] * u[..., 2] * u[..., 0]
                          + z[..., 3] * u[..., 1] * u[..., 2])
    return r - radius


@pytest.fixture(scope="module")
def blob_samples():
    z = torch.tensor([0.3, -0.2, 0.5, 0.1], dtype=torch.float64)
    return z, marching_cubes_points(blob, z, 150, resolution=24)


def test_constraint_holds(blob_samples):
    z, p = blob_samples
    op = aaap_operator(blob, z, p, k=8, mu_r=0.1, mu_s=0.1)
    assert op.M.shape == (150, 3, 4) and op.M.dtype == np.float64
    residual = np.einsum("ic,icq->iq", op.normals, op.M) + op.grad_z
    assert abs(residual).max() < 1e-10 * abs(op.grad_z).max()


def test_matches_dense_kkt(blob_samples):
    z, p = blob_samples
    op = aaap_operator(blob, z, p, k=8, mu_r=1.0, mu_s=1.0)
    s = op.solver
    n = len(p)
    C = sp.block_diag([row[None] for row in op.normals]).toarray()  # (n, 3n)
    K = np.block([[s.L_eta.toarray(), C.T], [C, np.zeros((n, n))]])
    rhs = np.concatenate([np.zeros((3 * n, 4)), -op.grad_z])
    d = np.linalg.solve(K, rhs)[: 3 * n].reshape(n, 3, 4)
    np.testing.assert_allclose(op.M, d, atol=1e-9 * abs(d).max())


def test_backends_agree_and_solver_is_reusable(blob_samples):
    z, p = blob_samples
    M1 = displacement_operator(blob, z, p, k=8, backend="cholespy")
    M2 = displacement_operator(blob, z, p, k=8, backend="splu")
    np.testing.assert_allclose(M1, M2, atol=1e-10 * abs(M1).max())
    op = aaap_operator(blob, z, p, k=8)
    v = np.array([0.1, -1.0, 0.3, 0.2])
    np.testing.assert_allclose(op.solver.solve(op.grad_z @ v), op.M @ v, atol=1e-12)
    assert op.solver.L.shape == (450, 450) and op.solver.B.shape == (1350, 450)
    assert op.solver.neighborhoods.index.shape == (150, 9)
    assert op.L is op.solver.L and op.B is op.solver.B and op.neighborhoods is op.solver.neighborhoods


def test_adjoint_matches_finite_differences(blob_samples):
    z, p = blob_samples
    op = aaap_operator(blob, z, p, k=8, mu_r=0.1, mu_s=0.1)
    rng = np.random.default_rng(0)
    c = rng.normal(size=(150, 2))
    G = rng.normal(size=(150, 3, 2))
    pts, nrm = op.solver.points, op.normals

    def loss(nrm_, c_):
        solver = AAAPSolver.from_matrices(pts, nrm_, op.solver.matrices)
        return (solver.solve(c_) * G).sum()

    d = op.solver.solve(c)
    gc, gn = op.solver.adjoint(d, G)
    dc, dn = rng.normal(size=c.shape), rng.normal(size=nrm.shape)
    h = 1e-6
    fd_c = (loss(nrm, c + h * dc) - loss(nrm, c - h * dc)) / (2 * h)
    fd_n = (loss(nrm + h * dn, c) - loss(nrm - h * dn, c)) / (2 * h)
    np.testing.assert_allclose((gc * dc).sum(), fd_c, rtol=1e-6)
    np.testing.assert_allclose((gn * dn).sum(), fd_n, rtol=1e-5)


def _two_box_error(p, z, fam, **kw):
    M = displacement_operator(fam.sdf, z, p, **kw)
    V = fam.velocity(p, z).numpy()
    return np.linalg.norm(M - V) / np.linalg.norm(V)


def test_two_box_family_reproduces_piecewise_affine_motion():
    fam = two_box_family()
    z = torch.tensor([0.1, 0.2, -0.1], dtype=torch.float64)
    p = marching_cubes_points(fam.sdf, z, 700, resolution=48)
    assert abs(fam.sdf(p, z)).max() < 1e-8
    # the exact velocity satisfies the linearised level-set constraint itself
    op = aaap_operator(fam.sdf, z, p, k=10, mu_r=0.01, mu_s=0.01)
    V = fam.velocity(p, z).numpy()
    assert abs(np.einsum("ic,icq->iq", op.normals, V) + op.grad_z).max() < 1e-8
    default = np.linalg.norm(op.M - V) / np.linalg.norm(V)  # the regulariser's default mu = 0.01
    acap = _two_box_error(p, z, fam, k=10, mu_r=0.01, mu_s=0.01, model="acap")
    paper = _two_box_error(p, z, fam, k=10, mu_r=1.0, mu_s=1.0)
    acap_paper = _two_box_error(p, z, fam, k=10, mu_r=1.0, mu_s=1.0, model="acap")
    assert default < 0.1
    assert paper < 0.3
    assert default < 0.5 * acap and paper < acap_paper


def test_bad_inputs():
    z = torch.zeros(4, dtype=torch.float64)
    p = torch.randn(20, 3, dtype=torch.float64)
    with pytest.raises(InputError, match="z"):
        displacement_operator(blob, z[None], p)
    with pytest.raises(InputError, match="points"):
        displacement_operator(blob, z, p[:, :2])
    with pytest.raises(InputError, match="zero"):
        displacement_operator(lambda x, zz: 0 * x.sum(-1) + zz.sum(-1), z, p)
    with pytest.raises(InputError, match="backend"):
        displacement_operator(blob, z, p, backend="magic")
