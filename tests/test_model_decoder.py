"""Decoder g(x, z) and the loss terms (DESIGN §4.2, §4.3)."""

from __future__ import annotations

import math

import pytest
import torch

from genanalysis.config import ModelConfig, preset
from genanalysis.errors import ConfigError
from genanalysis.model.decoder import Decoder
from genanalysis.model.losses import code_prior, data_loss, kl_batch_gaussian, latent_prior


def _ball_points(n, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, generator=g, dtype=dtype) * 2 - 1
    return x[x.norm(dim=1) < 1]


@pytest.mark.parametrize("width,depth,q,tol", [(32, 3, 16, 0.1), (192, 5, 64, 0.04)])
def test_geometric_init_is_a_sphere_sdf(width, depth, q, tol):
    torch.manual_seed(0)
    g = Decoder(q, width, depth, init_radius=0.5)
    x = _ball_points(4000)
    with torch.no_grad():
        err = (g(x, torch.zeros(q)) - (x.norm(dim=1) - 0.5)).abs()
        assert err.mean() < tol
        assert g(torch.zeros(1, 3), torch.zeros(q)).item() < -0.2  # inside at the centre
        d = torch.nn.functional.normalize(torch.randn(200, 3), dim=1)
        assert (g(d * 0.95, torch.zeros(q)) > 0).all()  # outside near the sphere of radius 0.95


def test_architecture_skip_layer_and_weight_norm():
    g = Decoder(16, 64, 6, skip_layer=None)
    assert g.skip_layer == 3
    assert g.layers[2].out_features == 64 - 19  # the layer before the skip outputs width - dim_in
    assert g.layers[3].in_features == 64
    assert hasattr(g.layers[0], "parametrizations")  # weight norm
    assert isinstance(g.activation, torch.nn.Softplus) and g.activation.beta == 100
    g2 = Decoder.from_config(ModelConfig(width=40, depth=4, latent_size=8, skip_layer=1, weight_norm=False))
    assert g2.layers[0].out_features == 40 - 11 and not hasattr(g2.layers[0], "parametrizations")


def test_skip_concatenation_divided_by_sqrt2():
    torch.manual_seed(0)
    g = Decoder(4, 32, 3, skip_layer=1, weight_norm=False)
    x, z = torch.randn(5, 3), torch.randn(4)
    inp = torch.cat([x, z.expand(5, 4)], 1)
    h = g.activation(g.layers[0](inp))
    h = g.activation(g.layers[1](torch.cat([h, inp], 1) / math.sqrt(2)))
    h = g.activation(g.layers[2](h))
    assert torch.allclose(g(x, z), g.out(h).squeeze(-1), atol=1e-6)


def test_broadcasting_and_dtype():
    g = Decoder(8, 32, 3).double()
    x = torch.randn(2, 7, 3, dtype=torch.float64)
    z = torch.randn(2, 1, 8, dtype=torch.float64)
    out = g(x, z)
    assert out.shape == (2, 7) and out.dtype == torch.float64
    assert torch.allclose(out[1], g(x[1], z[1, 0]))
    with pytest.raises(ValueError):
        g(torch.randn(4, 2, dtype=torch.float64), z[0, 0])
    with pytest.raises(ValueError):
        g(x, torch.randn(5, dtype=torch.float64))


def test_bad_architecture_is_a_config_error():
    with pytest.raises(ConfigError, match="skip_layer"):
        Decoder(16, 64, 3, skip_layer=3)
    with pytest.raises(ConfigError, match="width"):
        Decoder(64, 32, 3)


def test_twice_differentiable_in_x_and_z():
    torch.manual_seed(0)
    g = Decoder(6, 32, 3).double()
    x = torch.randn(10, 3, dtype=torch.float64, requires_grad=True)
    z = torch.randn(6, dtype=torch.float64, requires_grad=True)
    # gradcheck of grad_x and grad_z (i.e. double backward) in float64
    def grads(x, z):
        out = g(x, z).sum()
        gx, gz = torch.autograd.grad(out, (x, z), create_graph=True)
        return gx, gz
    assert torch.autograd.gradcheck(lambda x, z: g(x, z), (x, z))
    assert torch.autograd.gradgradcheck(lambda x, z: g(x, z), (x, z))
    gx, gz = grads(x, z)
    # a loss on the gradients reaches the parameters (what the AAAP regulariser needs)
    (gx.square().sum() + gz.square().sum()).backward()
    for name, p in g.named_parameters():
        if name == "out.bias":  # the gradients do not depend on the output bias
            assert p.grad is None
        else:
            assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_grad_x_of_init_is_unit_radial():
    torch.manual_seed(0)
    g = Decoder(16, 192, 5)
    x = _ball_points(2000, seed=3)
    x = x[x.norm(dim=1) > 0.3].requires_grad_(True)
    (gx,) = torch.autograd.grad(g(x, torch.zeros(16)).sum(), x)
    cos = torch.nn.functional.cosine_similarity(gx, x, dim=1)
    assert cos.mean() > 0.9


def test_data_losses():
    pred = torch.tensor([0.0, 0.3, -0.05])
    target = torch.tensor([0.1, 0.0, -0.2])
    assert torch.isclose(data_loss(pred, target, "l2"), torch.tensor((0.01 + 0.09 + 0.0225) / 3))
    # clamped to [-0.1, 0.1]: |0-0.1|, |0.1-0|, |-0.05+0.1|
    assert torch.isclose(data_loss(pred, target, "clamped_l1", 0.1), torch.tensor((0.1 + 0.1 + 0.05) / 3))
    with pytest.raises(ConfigError):
        data_loss(pred, target, "huber")


def test_kl_of_fitted_gaussian_matches_closed_form_float64():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(50, 4, generator=g, dtype=torch.float64) * 0.3 + 0.2
    mu, var = z.mean(0), z.var(0, unbiased=False)
    ref = sum(0.5 * (var[d] + mu[d] ** 2 - 1 - math.log(var[d])) for d in range(4))
    assert torch.isclose(kl_batch_gaussian(z, eps=0.0), torch.as_tensor(ref, dtype=torch.float64))
    # zero exactly for codes whose moments are those of N(0, I)
    w = torch.tensor([[1.0], [-1.0]], dtype=torch.float64)
    assert abs(kl_batch_gaussian(w, eps=0.0).item()) < 1e-12
    assert torch.isclose(code_prior(torch.ones(3, 4)), torch.tensor(2.0))
    assert torch.isclose(latent_prior(torch.ones(3, 4), "code"), torch.tensor(2.0))
    one = torch.full((1, 4), 0.5)
    assert torch.isclose(latent_prior(one, "kl"), code_prior(one))  # no variance in one code
    with pytest.raises(ConfigError):
        latent_prior(z, "vamp")


def test_tiny_preset_decoder_is_small():
    cfg = preset("tiny")
    g = Decoder.from_config(cfg.model)
    assert sum(p.numel() for p in g.parameters()) < 5000
