"""Auto-decoder loss terms (DESIGN §4.3): the SDF data term and the latent prior."""

from __future__ import annotations

import torch
from torch import Tensor

from genanalysis.errors import ConfigError


def init_latents(num_shapes: int, latent_size: int, std: float, generator: torch.Generator,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> Tensor:
    """Auto-decoder codes drawn from N(0, std^2), shape (num_shapes, latent_size).

    Drawn on the CPU with ``generator`` (so the draw does not depend on the device),
    then moved to ``device``.
    """
    z = torch.randn(num_shapes, latent_size, generator=generator, dtype=dtype) * std
    return z.to(device)


def data_loss(pred: Tensor, target: Tensor, kind: str = "l2", clamp: float = 0.1) -> Tensor:
    """Mean SDF error over all entries.

    Parameters
    ----------
    pred, target : (...) tensors of the same shape
        Predicted and ground-truth signed distances.
    kind : "l2" or "clamped_l1"
        ``mean |pred - target|^2``, or DeepSDF's ``mean |clamp(pred) - clamp(target)|``
        with both clamped to [-clamp, clamp].

    Returns
    -------
    0-d tensor.
    """
    if kind == "l2":
        return (pred - target).square().mean()
    if kind == "clamped_l1":
        return (pred.clamp(-clamp, clamp) - target.clamp(-clamp, clamp)).abs().mean()
    raise ConfigError(f"unknown data loss {kind!r} (choose from l2, clamped_l1)")


def kl_batch_gaussian(z: Tensor, eps: float = 1e-8) -> Tensor:
    """KL( N(mu, diag(var)) || N(0, I) ) of the diagonal Gaussian fitted to the codes.

    mu and var are the per-dimension mean and (biased) variance of the rows of ``z``:
    ``0.5 * sum_d (var_d + mu_d^2 - 1 - log var_d)``. It pulls the empirical code
    distribution towards N(0, I) as a whole (not each code towards 0). With a single
    code the variance is 0 and the term is dominated by ``-log eps``; use
    :func:`code_prior` for one code.

    Parameters
    ----------
    z : (B, q) tensor, B >= 1.

    Returns
    -------
    0-d tensor (nats).
    """
    mu = z.mean(dim=0)
    var = z.var(dim=0, unbiased=False) + eps
    return 0.5 * (var + mu.square() - 1.0 - var.log()).sum()


def code_prior(z: Tensor) -> Tensor:
    """DeepSDF's per-code prior: mean over codes of ||z||^2 / 2 (the N(0, I) negative log-density).

    Parameters
    ----------
    z : (B, q) or (q,) tensor.

    Returns
    -------
    0-d tensor.
    """
    return 0.5 * z.reshape(-1, z.shape[-1]).square().sum(dim=-1).mean()


def latent_prior(z: Tensor, kind: str = "kl") -> Tensor:
    """The latent term: ``"kl"`` (:func:`kl_batch_gaussian`) or ``"code"`` (:func:`code_prior`).

    ``"kl"`` on a batch of one code (no variance to fit) uses :func:`code_prior`.
    """
    if kind == "kl":
        return kl_batch_gaussian(z) if z.reshape(-1, z.shape[-1]).shape[0] > 1 else code_prior(z)
    if kind == "code":
        return code_prior(z)
    raise ConfigError(f"unknown latent prior {kind!r} (choose from kl, code)")
