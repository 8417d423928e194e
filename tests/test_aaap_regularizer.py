"""Robust regulariser: gradcheck of the constrained solve and of r(theta) through a tiny network."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from genanalysis.aaap.energy import aaap_matrices
from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.operator import aaap_operator
from genanalysis.aaap.regularizer import (constrained_displacements, make_training_regularizer,
                                          regularizer_value, robust_residual, unit_ball)
from genanalysis.config import preset
from genanalysis.errors import InputError


def _sphere_points(n, seed=0):
    """Points on an ellipsoid with distinct axes (no tangential rigid motion, so the
    constrained system is well conditioned; on a sphere rotations slide for free)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g, dtype=torch.float64)
    return x / x.norm(dim=1, keepdim=True) * AXES


AXES = torch.tensor([0.5, 0.35, 0.25], dtype=torch.float64)


def _tiny_mlp(theta, x, z, width=6):
    """g(x, z) = w2 . softplus(W1 [x, z] + b1) + b2 + |x| - 0.5 with theta the flat weights."""
    q = z.shape[-1]
    W1 = theta[: width * (3 + q)].reshape(width, 3 + q)
    b1 = theta[width * (3 + q): width * (4 + q)]
    w2 = theta[width * (4 + q): width * (5 + q)]
    inp = torch.cat([x, z.expand(*x.shape[:-1], q)], -1)
    h = torch.nn.functional.softplus(inp @ W1.T + b1, beta=3.0)
    return 0.2 * h @ w2 + (x / AXES.to(x)).norm(dim=-1) - 1.0


def test_constrained_solve_gradcheck():
    p = _sphere_points(20)
    normals = p / AXES ** 2 + 0.1 * torch.randn(20, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    pn = p.numpy()
    mats = aaap_matrices(pn, knn_neighborhoods(pn, normals.numpy(), k=8), 0.1, 0.1)
    c = torch.randn(20, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    normals.requires_grad_(True)
    c.requires_grad_(True)
    fn = lambda nrm, cc: constrained_displacements(nrm, cc, pn, mats)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (normals, c), eps=1e-6, atol=1e-6, rtol=1e-5)


def test_forward_matches_displacement_operator():
    p = _sphere_points(40)
    theta = 0.5 * torch.randn(6 * 7 + 6 + 6, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    z = torch.tensor([0.3, -0.4], dtype=torch.float64)
    sdf = lambda x, zz: _tiny_mlp(theta, x, zz)  # noqa: E731
    op = aaap_operator(sdf, z, p, k=6, mu_r=0.01, mu_s=0.01)
    v = torch.tensor([[0.5, 0.2], [-0.1, 0.7]], dtype=torch.float64)
    normals = torch.as_tensor(op.normals)
    d = constrained_displacements(normals, torch.as_tensor(op.grad_z) @ v.T, p.numpy(), op.solver.matrices)
    np.testing.assert_allclose(d.numpy(), op.M @ v.numpy().T, atol=1e-12)
    # the residual of the AAAP fit is small but not zero for a non-affine field
    value = robust_residual(p.numpy(), op.solver.matrices, d)
    assert torch.isfinite(value) and value > 0


def _brute_residual(points, mats, d, alpha):
    """Loop reference of sum_i sum_j |A_i e_ij - (d_i - d_j)|^alpha, averaged over fields."""
    from genanalysis.aaap.energy import affine_from_coefficients

    n, _, r = d.shape
    total = 0.0
    for f in range(r):
        y = (mats.B @ d[:, :, f].reshape(-1)).reshape(n, 9)
        for i in range(n):
            A = affine_from_coefficients(y[i])
            for s in range(1, mats.neighborhoods.index.shape[1]):
                if mats.neighborhoods.mask[i, s]:
                    j = mats.neighborhoods.index[i, s]
                    total += np.linalg.norm(A @ (points[i] - points[j]) - (d[i, :, f] - d[j, :, f])) ** alpha
    return total / r


@pytest.mark.parametrize("alpha", [1.0, 2.0])
def test_robust_residual_matches_loop(alpha):
    p = _sphere_points(30).numpy()
    mats = aaap_matrices(p, knn_neighborhoods(p, p, k=6), 0.1, 0.1)
    d = np.random.default_rng(0).normal(size=(30, 3, 2))
    value = robust_residual(p, mats, torch.as_tensor(d), alpha=alpha)
    np.testing.assert_allclose(float(value), _brute_residual(p, mats, d, alpha), rtol=1e-9)
    # alpha = 2 with the optimal y* is exactly the AAAP energy without the penalty terms
    if alpha == 2.0:
        zero_pen = aaap_matrices(p, mats.neighborhoods, 0.0, 0.0)
        e = sum(d[:, :, f].ravel() @ zero_pen.L @ d[:, :, f].ravel() for f in range(2)) / 2
        np.testing.assert_allclose(float(robust_residual(p, zero_pen, torch.as_tensor(d), 2.0)), e, rtol=1e-6)


def test_normalized_residual_is_scale_free():
    p = _sphere_points(30).numpy()
    mats = aaap_matrices(p, knn_neighborhoods(p, p, k=6), 0.1, 0.1)
    d = torch.as_tensor(np.random.default_rng(1).normal(size=(30, 3, 2)))
    plain = robust_residual(p, mats, d)
    torch.testing.assert_close(robust_residual(p, mats, 5 * d), 5 * plain)
    ratio = robust_residual(p, mats, d, normalize="displacement")
    torch.testing.assert_close(robust_residual(p, mats, 5 * d, normalize="displacement"), ratio)
    # each field's ratio is its residual sum over its relative-motion sum
    one = robust_residual(p, mats, d[:, :, :1])
    rel = sum(np.linalg.norm(d[i, :, 0] - d[j, :, 0]) for i in range(30)
              for j, ok in zip(mats.neighborhoods.index[i, 1:], mats.neighborhoods.mask[i, 1:]) if ok)
    torch.testing.assert_close(robust_residual(p, mats, d[:, :, :1], normalize="displacement"), one / rel)
    assert 0 < float(ratio) < 1
    with pytest.raises(InputError, match="normalize"):
        robust_residual(p, mats, d, normalize="max")


def test_regularizer_gradcheck_through_network():
    p = _sphere_points(20, seed=4)
    z = torch.tensor([0.2, -0.3], dtype=torch.float64)
    v = unit_ball(2, 2, torch.Generator().manual_seed(0))
    theta = 0.5 * torch.randn(6 * 7 + 6 + 6, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    theta.requires_grad_(True)

    def r(th):
        return torch.stack([regularizer_value(lambda x, zz: _tiny_mlp(th, x, zz), z, p, v, k=8, mu_r=0.1, mu_s=0.1,
                                              normalize=norm) for norm in ("none", "displacement")])

    assert torch.autograd.gradcheck(r, (theta,), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_unit_ball_directions():
    v = unit_ball(4000, 3, torch.Generator().manual_seed(0))
    norms = v.norm(dim=1)
    assert norms.max() <= 1.0
    # uniform in the ball: P(|v| < 1/2) = 1/8
    assert abs((norms < 0.5).double().mean() - 0.125) < 0.02


def test_regularizer_value_bad_input():
    z = torch.zeros(2, dtype=torch.float64)
    with pytest.raises(InputError, match="directions"):
        regularizer_value(lambda x, zz: x.norm(dim=-1) - 0.5, z, _sphere_points(20), torch.zeros(2, 3))


@pytest.mark.parametrize("source", ["empirical", "interpolation"])
def test_training_regularizer_on_decoder(source):
    from genanalysis.model.decoder import Decoder

    cfg = preset("tiny")
    cfg.regularizer.latent_source = source
    cfg.regularizer.num_points = 80
    torch.manual_seed(0)
    decoder = Decoder.from_config(cfg.model)
    S = 3
    surface = torch.stack([_sphere_points(400, seed=s).float() for s in range(S)])
    latents = 0.01 * torch.randn(S, cfg.model.latent_size)
    reg = make_training_regularizer(cfg, surface)
    value = reg(decoder, latents, torch.Generator().manual_seed(0))
    assert value.ndim == 0 and torch.isfinite(value) and value > 0
    value.backward()
    named = dict(decoder.named_parameters())
    # the output bias shifts g by a constant and cannot change n_i or f_i
    assert named["out.bias"].grad is None or float(named["out.bias"].grad.abs().max()) == 0.0
    grads = [prm.grad for name, prm in named.items() if name != "out.bias"]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert all(float(g.abs().sum()) > 0 for g in grads)
    # the same generator state gives the same value
    again = reg(decoder, latents, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again.detach(), value.detach())
    with pytest.raises(InputError, match="latents"):
        reg(decoder, latents[:2], torch.Generator())


def test_training_regularizer_skips_codes_off_the_shapes():
    from genanalysis.model.decoder import Decoder

    cfg = preset("tiny")
    cfg.regularizer.latent_source = "normal"
    torch.manual_seed(0)
    decoder = Decoder.from_config(cfg.model)
    surface = _sphere_points(300).float()[None].repeat(2, 1, 1)
    latents = 0.01 * torch.randn(2, cfg.model.latent_size)
    # an untrained decoder at z ~ N(0, I) has no surface near the seeds: r is 0, not an error
    value = make_training_regularizer(cfg, surface)(decoder, latents, torch.Generator().manual_seed(0))
    assert float(value) == 0.0
    with pytest.raises(InputError, match="surface"):
        make_training_regularizer(cfg, surface[0])
