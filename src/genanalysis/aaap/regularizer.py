"""Robust AAAP regulariser r(theta, z) and its training plug-in (DESIGN §5.4).

    r(theta, z) = E_{v in unit ball} sum_i sum_{j in N_i} |A_i (p_i - p_j) - (d_i - d_j)|^alpha

with d = M v, y* = B d (A_i from y*). The samples p_i are constants; the gradient
reaches the network weights through n_i = dg/dx and f_i = dg/dz (double backward)
and through the constrained solve, whose backward (:class:`ConstrainedSolve`)
reuses the forward's sparse factorisation.
"""

from __future__ import annotations

from typing import Callable, Literal

import numpy as np
import torch

from genanalysis.aaap.energy import AAAPMatrices, Model, Penalty, aaap_matrices, affine_basis
from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.operator import AAAPSolver
from genanalysis.aaap.surface import SDF, farthest_point_sampling, newton_project, sdf_gradients
from genanalysis.config import Config, RegularizerConfig
from genanalysis.errors import InputError

Normalize = Literal["none", "displacement"]


class ConstrainedSolve(torch.autograd.Function):
    """d = argmin d^T (L + eta I) d s.t. n_i^T d_i = -c_i, differentiable in (normals, c).

    forward(normals (n, 3), c (n, r), points (n, 3) ndarray, matrices) -> d (n, 3, r).
    The energy matrices (functions of the constant samples) get no gradient.
    """

    @staticmethod
    def forward(ctx, normals, c, points, matrices):
        solver = AAAPSolver.from_matrices(points, normals.detach().cpu().double().numpy(), matrices)
        d = solver.solve(c.detach().cpu().double().numpy().reshape(len(points), -1))
        ctx.solver, ctx.d = solver, d
        return torch.as_tensor(d, dtype=c.dtype, device=c.device)

    @staticmethod
    def backward(ctx, grad):
        gc, gn = ctx.solver.adjoint(ctx.d, grad.detach().cpu().double().numpy())
        return (torch.as_tensor(gn, dtype=grad.dtype, device=grad.device),
                torch.as_tensor(gc, dtype=grad.dtype, device=grad.device), None, None)


def constrained_displacements(normals: torch.Tensor, c: torch.Tensor, points: np.ndarray,
                              matrices: AAAPMatrices) -> torch.Tensor:
    """(n, 3, r) least-energy fields with n_i^T d_i = -c_i; see :class:`ConstrainedSolve`."""
    return ConstrainedSolve.apply(normals, c, points, matrices)


def _sparse_torch(mat, like: torch.Tensor) -> torch.Tensor:
    coo = mat.tocoo()
    idx = torch.as_tensor(np.stack([coo.row, coo.col]), dtype=torch.long, device=like.device)
    return torch.sparse_coo_tensor(idx, torch.as_tensor(coo.data, dtype=like.dtype, device=like.device),
                                   coo.shape, check_invariants=False, is_coalesced=True)


def robust_residual(points: np.ndarray, matrices: AAAPMatrices, d: torch.Tensor, alpha: float = 1.0,
                    eps: float = 1e-12, normalize: Normalize = "none") -> torch.Tensor:
    """sum_i sum_{j in N_i} (|A_i (p_i - p_j) - (d_i - d_j)|^2 + eps^2)^(alpha/2), mean over the r fields.

    Parameters
    ----------
    points : (n, 3) samples; matrices : their energy matrices (B gives y* = B d).
    d : (n, 3, r) tensor of displacement fields.
    normalize : "none" (the paper's sum) or "displacement": each field's sum is divided
        by sum_ij |d_i - d_j|^alpha, the non-affine fraction of the relative motion,
        which is invariant to the scale of d (no pull towards codes that change nothing).

    Returns
    -------
    0-d tensor (dtype/device of d).
    """
    n, _, r = d.shape
    nbhd = matrices.neighborhoods
    y = torch.sparse.mm(_sparse_torch(matrices.B, d), d.reshape(3 * n, r)).reshape(n, 9, r)
    basis = torch.as_tensor(affine_basis(), dtype=d.dtype, device=d.device)
    A = torch.einsum("nbr,bcd->nrcd", y, basis)  # (n, r, 3, 3)
    index = torch.as_tensor(nbhd.index[:, 1:], device=d.device)
    valid = torch.as_tensor(nbhd.mask[:, 1:], device=d.device)
    pts = torch.as_tensor(points, dtype=d.dtype, device=d.device)
    edges = pts[:, None, :] - pts[index]  # (n, k, 3)
    dd = d.permute(0, 2, 1)  # (n, r, 3)
    res = torch.einsum("nrcd,nkd->nkrc", A, edges) - (dd[:, None] - dd[index])  # (n, k, r, 3)
    sq = (res ** 2).sum(-1)[valid]  # (valid, r)
    terms = ((sq + eps ** 2) ** (alpha / 2)).sum(0)  # (r,)
    if normalize == "displacement":
        rel = ((dd[:, None] - dd[index]) ** 2).sum(-1)[valid]
        terms = terms / ((rel + eps ** 2) ** (alpha / 2)).sum(0)
    elif normalize != "none":
        raise InputError(f"normalize must be 'none' or 'displacement', got {normalize!r}", "normalize")
    return terms.sum() / r


def unit_ball(count: int, q: int, generator: torch.Generator | None = None,
              dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """(count, q) directions drawn uniformly in the unit ball of R^q (CPU)."""
    g = torch.randn(count, q, generator=generator, dtype=dtype)
    u = torch.rand(count, 1, generator=generator, dtype=dtype)
    return g / g.norm(dim=1, keepdim=True).clamp_min(1e-30) * u ** (1.0 / q)


def regularizer_value(sdf: SDF, z: torch.Tensor, points: torch.Tensor, directions: torch.Tensor, k: int = 10,
                      mu_r: float = 0.01, mu_s: float = 0.01, model: Model = "aaap",
                      penalty: Penalty = "relative", alpha: float = 1.0, max_angle: float = 60.0,
                      normalize: Normalize = "none") -> torch.Tensor:
    """r(theta, z) estimated with the given directions, differentiable w.r.t. the parameters of ``sdf``.

    Parameters
    ----------
    sdf : callable (x (n, 3), z (n, q)) -> (n,), e.g. the decoder.
    z : (q,) latent code (a constant).
    points : (n, 3) samples on g(., z) = 0 (constants).
    directions : (r, q) directions v (e.g. :func:`unit_ball`).

    Returns
    -------
    0-d tensor: mean over the directions of sum_ij r_ij^alpha.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {tuple(points.shape)}", "points")
    if directions.ndim != 2 or directions.shape[1] != z.shape[-1]:
        raise InputError(f"directions must have shape (r, {z.shape[-1]}), got {tuple(directions.shape)}",
                         "directions")
    grads = sdf_gradients(sdf, points, z, create_graph=True)
    p = points.detach().cpu().double().numpy()
    normals = grads.grad_x.detach().cpu().double().numpy()
    nbhd = knn_neighborhoods(p, normals, k, max_angle)
    matrices = aaap_matrices(p, nbhd, mu_r, mu_s, model, penalty)
    c = grads.grad_z @ directions.to(grads.grad_z).T  # (n, r)
    d = constrained_displacements(grads.grad_x, c, p, matrices)
    return robust_residual(p, matrices, d, alpha, normalize=normalize)


def _sample_latent(latents: torch.Tensor, source: str, generator: torch.Generator) -> torch.Tensor:
    q = latents.shape[1]
    if source == "normal":
        return torch.randn(q, generator=generator).to(latents)
    if source == "empirical":
        std = latents.std(0) if len(latents) > 1 else torch.zeros_like(latents[0])
        return latents.mean(0) + std * torch.randn(q, generator=generator).to(latents)
    pair = torch.randint(len(latents), (2,), generator=generator)
    t = torch.rand((), generator=generator).to(latents)
    return (1 - t) * latents[pair[0]] + t * latents[pair[1]]


def regularizer_from_seeds(sdf: SDF, z: torch.Tensor, seeds: torch.Tensor, rc: RegularizerConfig,
                           generator: torch.Generator) -> torch.Tensor | None:
    """r(theta, z) from seed points of a nearby surface (DESIGN §5.1, §5.4).

    ``rc.num_points`` seeds are drawn from ``seeds`` (P, 3) (random or FPS), Newton
    projected onto g(., z) = 0, those left with |g| > ``rc.projection_tol`` dropped,
    and r is estimated with ``rc.num_directions`` directions in the unit ball.
    Returns None when fewer than k + 2 samples reach the level set.
    """
    if rc.subsample == "fps":
        start = int(torch.randint(len(seeds), (), generator=generator))
        pick = torch.as_tensor(farthest_point_sampling(seeds.detach().cpu().numpy(), rc.num_points, start))
    else:
        pick = torch.randperm(len(seeds), generator=generator)[: rc.num_points]
    x = seeds[pick.to(seeds.device)].to(z)
    x = newton_project(sdf, x, z, steps=rc.newton_steps, max_step=rc.newton_max_step)
    with torch.no_grad():
        keep = (sdf(x, z).abs() < rc.projection_tol) & torch.isfinite(x).all(1)
    x = x[keep]
    if len(x) < rc.k + 2:
        return None
    v = unit_ball(rc.num_directions, z.shape[-1], generator).to(z)
    return regularizer_value(sdf, z, x, v, rc.k, rc.mu_r, rc.mu_s, rc.model, rc.penalty, rc.alpha, rc.max_angle,
                             rc.normalize)


def make_training_regularizer(cfg: Config, surface_points: torch.Tensor
                              ) -> Callable[[torch.nn.Module, torch.Tensor, torch.Generator], torch.Tensor]:
    """The unweighted training term r for ``train_stage`` (DESIGN §4.3, §5.4).

    Parameters
    ----------
    cfg : the full config; ``cfg.regularizer`` is used.
    surface_points : (S, P, 3) surface samples of the S training shapes (same order as the latents).

    Returns
    -------
    ``regularizer(decoder, latents (S, q), generator) -> 0-d tensor``: for each of
    ``num_latents`` codes z (``latent_source``: N(0, I), the codes' Gaussian, or on a
    segment between two training codes), r is estimated from the surface samples of
    the training shape with the nearest code (:func:`regularizer_from_seeds`); the
    mean over the codes is returned. Codes whose seeds do not reach the level set
    contribute 0.
    """
    rc = cfg.regularizer
    surface = torch.as_tensor(surface_points).detach()
    if surface.ndim != 3 or surface.shape[-1] != 3:
        raise InputError(f"surface points must have shape (S, P, 3), got {tuple(surface.shape)}", "surface_points")

    def regularizer(decoder: torch.nn.Module, latents: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        if len(latents) != len(surface):
            raise InputError(f"{len(latents)} latents for {len(surface)} surface point sets", "latents")
        latents = latents.detach()
        total = torch.zeros((), dtype=latents.dtype, device=latents.device)
        for _ in range(rc.num_latents):
            z = _sample_latent(latents, rc.latent_source, generator)
            nearest = int(torch.argmin(((latents - z) ** 2).sum(1)))
            value = regularizer_from_seeds(decoder, z, surface[nearest], rc, generator)
            if value is not None:
                total = total + value
        return total / rc.num_latents

    return regularizer
