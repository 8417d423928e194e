"""Stage III: match two shapes by walking through intermediate generated shapes (DESIGN §7).

Source samples P^0 on g(., z) = 0 are carried to g(., z') = 0 through the codes
z^k = z + k/(K+1) (z' - z): each step moves them with the displacement operator
(first order), then projects them jointly back onto the next level set with the
least AAAP-energy correction, and records how far each neighbourhood is from an
affine motion (the distortion). The accumulated distortion gives each matched
point its confidence w = exp(-e^2 / 2 sigma^2), sigma = median e.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from genanalysis.aaap.energy import AAAPMatrices, Model, Penalty, affine_from_coefficients, aaap_matrices
from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.operator import AAAPSolver, aaap_operator
from genanalysis.aaap.surface import SDF, newton_project, sdf_gradients
from genanalysis.errors import InputError


class Projection(NamedTuple):
    points: np.ndarray
    """(n, 3) float64 projected points."""
    max_residual: float
    """max_i |g(p_i, z)| after the last iteration."""
    iterations: int
    residuals: np.ndarray
    """(n,) |g(p_i, z)| after the last iteration."""


class MatchResult(NamedTuple):
    points: np.ndarray
    """(n, 3) float64: the source samples carried onto the target surface."""
    weight: np.ndarray
    """(n,) float64 in (0, 1]: confidence of each match."""
    distortion: np.ndarray
    """(n,) float64: accumulated distortion e_i (units of the normalised frame)."""
    max_residual: float
    """max_i |g(p_i, z')| of the final points."""
    residuals: np.ndarray
    """(n,) |g(p_i, z')| of the final points."""
    path: list[np.ndarray]
    """The K + 2 point sets P^0 .. P^{K+1} (source samples first, final points last)."""


def local_distortion(points: np.ndarray, moved: np.ndarray, matrices: AAAPMatrices) -> np.ndarray:
    """Mean deviation of each neighbourhood's motion from its best (penalised) affine map.

    e_i = mean_{j in N_i} |A_i (p_i - p_j) - (d_i - d_j)| with d = moved - points and
    A_i from y* = B d (the AAAP local fit at ``points``).

    Parameters
    ----------
    points, moved : (n, 3) float arrays, before and after the step.
    matrices : AAAP matrices of ``points``.

    Returns
    -------
    (n,) float64.
    """
    d = np.asarray(moved, np.float64) - np.asarray(points, np.float64)
    n = len(points)
    A = affine_from_coefficients((matrices.B @ d.reshape(-1)).reshape(n, 9))  # (n, 3, 3)
    index = matrices.neighborhoods.index[:, 1:]
    valid = matrices.neighborhoods.mask[:, 1:]
    edges = points[:, None, :] - points[index]
    res = np.einsum("icd,ikd->ikc", A, edges) - (d[:, None, :] - d[index])
    norms = np.linalg.norm(res, axis=-1) * valid
    return norms.sum(1) / np.maximum(valid.sum(1), 1)


def project_jointly(sdf: SDF, z: torch.Tensor, points: np.ndarray, matrices: AAAPMatrices,
                    tol: float = 1e-4, max_iterations: int = 8, fallback_steps: int = 10,
                    fallback_max_step: float = 0.05, bound: float | None = 1.0) -> Projection:
    """Gauss-Newton projection of ``points`` onto g(., z) = 0 with least-AAAP-energy corrections.

    Each iteration solves min delta^T L delta s.t. g(p_i) + grad g(p_i) . delta_i = 0,
    L being the AAAP energy of the point set (fixed, ``matrices``), so neighbourhoods
    move together instead of each point sliding on its own.

    Parameters
    ----------
    sdf : callable (x (n, 3), z (n, q)) -> (n,).
    z : (q,) code of the target level set.
    points : (n, 3) points near it.
    matrices : AAAP matrices of ``points`` (reused for every iteration).
    tol : stop when max |g| < tol.
    fallback_steps : per-point Newton steps (each at most ``fallback_max_step`` long) applied
        when the joint iterations end above ``tol``; 0 disables them.
    bound : half-width of the cube [-bound, bound]^3 the decoder was trained on (None: no limit).
        A correction that would take a point out of it is shortened to end on its face. Where the
        level set is nearly flat in x the linearised correction is huge; outside the cube g grows
        without bound, and a point sent there drags its neighbourhood along at every later step.
    """
    p = np.asarray(points, np.float64).copy()
    it = 0
    for it in range(1, max_iterations + 1):
        grads = sdf_gradients(sdf, torch.as_tensor(p, dtype=z.dtype, device=z.device), z, with_grad_z=False)
        g = grads.values.cpu().double().numpy()
        if np.abs(g).max() < tol:
            return Projection(p, float(np.abs(g).max()), it - 1, np.abs(g))
        solver = AAAPSolver.from_matrices(p, grads.grad_x.cpu().double().numpy(), matrices)
        delta = solver.solve(g)
        if bound is not None:
            delta *= inside_fraction(p, delta, bound)[:, None]
        p = p + delta
    x = torch.as_tensor(p, dtype=z.dtype, device=z.device)
    residuals = sdf_gradients(sdf, x, z, with_grad_z=False).values.abs().cpu().double().numpy()
    off = residuals >= tol
    if fallback_steps and off.any():
        # Points whose neighbourhood has nowhere to go on the next shape (a part that
        # vanishes) are pulled onto the surface one by one; their distortion records the jump.
        moved = newton_project(sdf, x[torch.as_tensor(off, device=x.device)], z, steps=fallback_steps,
                               max_step=fallback_max_step)
        p[off] = moved.cpu().double().numpy()
        residuals[off] = sdf_gradients(sdf, moved, z, with_grad_z=False).values.abs().cpu().double().numpy()
    return Projection(p, float(residuals.max()), it, residuals)


def inside_fraction(points: np.ndarray, delta: np.ndarray, bound: float) -> np.ndarray:
    """Largest t in [0, 1] per point with points + t delta inside [-bound, bound]^3 (0 for a point
    already outside that would move farther out along an axis it is outside on).

    points, delta : (n, 3) float. Returns (n,) float64.
    """
    room = bound - np.sign(delta) * points                       # distance to the face ahead, per axis
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(delta) > 0, room / np.abs(delta), np.inf)
    return np.clip(t.min(axis=1), 0.0, 1.0)


def match_shapes(sdf: SDF, z_source: torch.Tensor, z_target: torch.Tensor, source_points: np.ndarray,
                 num_steps: int = 5, k: int = 10, mu_r: float = 0.01, mu_s: float = 0.01,
                 model: Model = "aaap", penalty: Penalty = "relative", tol: float = 1e-4,
                 max_projection_iterations: int = 8, refresh_energy: bool = True) -> MatchResult:
    """Carry samples of the source shape onto the target shape (DESIGN §7).

    Parameters
    ----------
    sdf : callable (x (n, 3), z (n, q)) -> (n,), e.g. the trained decoder.
    z_source, z_target : (q,) codes of the two shapes.
    source_points : (n, 3) samples on g(., z_source) = 0.
    num_steps : K, the number of intermediate shapes.
    k, mu_r, mu_s, model, penalty : AAAP settings (see :func:`genanalysis.aaap.aaap_matrices`).
    tol : projection tolerance on |g|.
    max_projection_iterations : Gauss-Newton iterations of each joint projection (then the
        points still off the level set take per-point Newton steps).
    refresh_energy : True: the projection's AAAP energy is that of the predicted points (their
        own neighbourhoods); False: that of the step's starting points, already assembled for the
        displacement operator (the two differ by one step's motion).
    """
    z0 = torch.as_tensor(z_source)
    z1 = torch.as_tensor(z_target).to(z0)
    if z0.shape != z1.shape or z0.ndim != 1:
        raise InputError(f"codes must both have shape (q,), got {tuple(z0.shape)} and {tuple(z1.shape)}", "codes")
    if num_steps < 0:
        raise InputError(f"num_steps must be >= 0, got {num_steps}", "num_steps")
    p = np.asarray(source_points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InputError(f"source points must be a finite (n, 3) array, got shape {p.shape}", "source_points")
    codes = [z0 + (t / (num_steps + 1)) * (z1 - z0) for t in range(num_steps + 2)]
    path = [p]
    distortion = np.zeros(len(p))
    residuals = np.zeros(len(p))
    for zk, znext in zip(codes[:-1], codes[1:]):
        op = aaap_operator(sdf, zk, p, k, mu_r, mu_s, model, penalty)
        v = (znext - zk).detach().cpu().double().numpy()
        predicted = p + op.M @ v
        if refresh_energy:
            normals = sdf_gradients(sdf, torch.as_tensor(predicted, dtype=z0.dtype, device=z0.device), znext,
                                    with_grad_z=False).grad_x
            nbhd = knn_neighborhoods(predicted, normals.cpu().double().numpy(), k)
            matrices = aaap_matrices(predicted, nbhd, mu_r, mu_s, model, penalty)
        else:
            matrices = op.solver.matrices
        proj = project_jointly(sdf, znext, predicted, matrices, tol, max_projection_iterations)
        distortion += local_distortion(p, proj.points, op.solver.matrices)
        residuals = proj.residuals
        p = proj.points
        path.append(p)
    return MatchResult(p, confidence(distortion), distortion, float(residuals.max()), residuals, path)


def confidence(distortion: np.ndarray) -> np.ndarray:
    """w_i = exp(-e_i^2 / (2 sigma^2)), sigma = median e (all ones when every e is 0)."""
    e = np.asarray(distortion, np.float64)
    sigma = float(np.median(e))
    if sigma <= 0:
        return np.ones_like(e)
    return np.exp(-(e ** 2) / (2 * sigma ** 2))
