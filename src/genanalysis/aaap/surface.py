"""Surface samples of the zero level set of an SDF callable (DESIGN §5.1).

An SDF callable is ``sdf(x, z) -> g`` with ``x`` a float tensor (n, 3), ``z`` a
latent tensor (q,) or (n, q) (broadcast over the points, as the decoder does) and
``g`` (n,). Marching cubes + area sampling + farthest-point subsampling give
samples from scratch; Newton projection moves seed points (e.g. the samples of a
nearby shape) onto the level set, which is much cheaper.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
import torch
import trimesh
from skimage.measure import marching_cubes

from genanalysis.errors import InputError

SDF = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


class SDFGradients(NamedTuple):
    """Values and first derivatives of an SDF at n points."""

    values: torch.Tensor
    """(n,) g(p_i, z)."""
    grad_x: torch.Tensor
    """(n, 3) n_i = dg/dx (unnormalised normals)."""
    grad_z: torch.Tensor
    """(n, q) f_i = dg/dz."""


def sdf_gradients(sdf: SDF, points: torch.Tensor, z: torch.Tensor, create_graph: bool = False,
                  with_grad_z: bool = True) -> SDFGradients:
    """g, dg/dx and dg/dz at ``points`` by autograd, in one backward pass.

    Parameters
    ----------
    sdf : callable (x (n, 3), z (n, q)) -> (n,)
    points : (n, 3) float tensor; treated as constants.
    z : (q,) float tensor; treated as a constant (expanded to (n, q) so that each
        point gets its own derivative row).
    create_graph : keep the graph so the derivatives are differentiable w.r.t. the
        parameters of ``sdf`` (double backward).
    with_grad_z : False skips dg/dz (``grad_z`` is then an empty (n, 0) tensor).
    """
    n = points.shape[0]
    x = points.detach().clone().requires_grad_(True)
    zz = z.detach().reshape(1, -1).expand(n, -1).clone().requires_grad_(with_grad_z)
    with torch.enable_grad():
        g = sdf(x, zz).reshape(-1)
        inputs = (x, zz) if with_grad_z else (x,)
        grads = torch.autograd.grad(g.sum(), inputs, create_graph=create_graph)
    gz = grads[1] if with_grad_z else x.new_zeros((n, 0))
    if not create_graph:
        return SDFGradients(g.detach(), grads[0].detach(), gz.detach())
    return SDFGradients(g, grads[0], gz)


def newton_project(sdf: SDF, points: torch.Tensor, z: torch.Tensor, steps: int = 3,
                   max_step: float | None = None) -> torch.Tensor:
    """Move points onto g(., z) = 0 by Newton steps p <- p - g grad g / |grad g|^2.

    Parameters
    ----------
    points : (n, 3) seeds, same dtype/device as ``z``.
    z : (q,) latent code.
    steps : Newton iterations.
    max_step : optional cap on the length of one step (in the units of ``points``).

    Returns
    -------
    (n, 3) detached tensor of projected points.
    """
    p = points.detach().clone()
    for _ in range(steps):
        gr = sdf_gradients(sdf, p, z, with_grad_z=False)
        sq = (gr.grad_x ** 2).sum(-1).clamp_min(1e-12)
        step = (gr.values / sq)[:, None] * gr.grad_x
        if max_step is not None:
            length = step.norm(dim=-1, keepdim=True).clamp_min(1e-30)
            step = step * (max_step / length).clamp(max=1.0)
        p = p - step
    return p


def farthest_point_sampling(points: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """Indices of ``n`` farthest-point samples of ``points`` (m, 3), beginning at ``start``.

    Returns (n,) int64 (all indices, in FPS order, when n >= m).
    """
    points = np.asarray(points, dtype=np.float64)
    m = len(points)
    n = min(int(n), m)
    chosen = np.empty(n, dtype=np.int64)
    dist = np.full(m, np.inf)
    current = int(start)
    for t in range(n):
        chosen[t] = current
        dist = np.minimum(dist, ((points - points[current]) ** 2).sum(-1))
        current = int(np.argmax(dist))
    return chosen


def _evaluate_grid(sdf: SDF, z: torch.Tensor, resolution: int, bound: float, chunk: int) -> np.ndarray:
    axis = torch.linspace(-bound, bound, resolution, dtype=z.dtype, device=z.device)
    grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    values = []
    with torch.no_grad():
        for start in range(0, len(grid), chunk):
            x = grid[start:start + chunk]
            values.append(sdf(x, z.reshape(1, -1).expand(len(x), -1)).reshape(-1))
    return torch.cat(values).reshape(resolution, resolution, resolution).cpu().numpy().astype(np.float64)


def grid_mesh(values: np.ndarray, bound: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The zero level set of SDF values on the regular grid over [-bound, bound]^3 (marching cubes).

    Returns
    -------
    (vertices (V, 3) float64, faces (F, 3) int64), triangles facing increasing values (outwards).
    """
    spacing = 2.0 * bound / (values.shape[0] - 1)
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(spacing,) * 3)
    return verts.astype(np.float64) - bound, faces.astype(np.int64)


def marching_cubes_points(sdf: SDF, z: torch.Tensor, n: int, resolution: int = 64, bound: float = 1.0,
                          oversample: int = 10, newton_steps: int = 2, seed: int = 0,
                          chunk: int = 65_536) -> torch.Tensor:
    """n roughly uniform samples of g(., z) = 0: marching cubes, area sampling, FPS, Newton.

    Parameters
    ----------
    sdf, z : the SDF callable and its (q,) latent code.
    n : number of samples.
    resolution : grid points per axis on the cube [-bound, bound]^3.
    oversample : area samples drawn per output sample before farthest-point subsampling.
    newton_steps : Newton projection steps applied to the subsampled points.

    Returns
    -------
    (n, 3) tensor, dtype/device of ``z``.
    """
    values = _evaluate_grid(sdf, z, resolution, bound, chunk)
    if not (values.min() < 0.0 < values.max()):
        raise InputError("the zero level set does not cross the sampling grid", "sdf")
    spacing = 2.0 * bound / (resolution - 1)
    verts, faces = grid_mesh(values, bound)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    dense, _ = trimesh.sample.sample_surface(mesh, max(n * oversample, n), seed=seed)
    idx = farthest_point_sampling(dense, n)
    p = torch.as_tensor(dense[idx], dtype=z.dtype, device=z.device)
    if newton_steps:
        p = newton_project(sdf, p, z, steps=newton_steps, max_step=2 * spacing)
    return p
