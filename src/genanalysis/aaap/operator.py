"""Displacement operator M: how surface samples move when the latent code moves (DESIGN §5.3).

Moving z by eps v moves p_i by eps d_i with n_i^T d_i + f_i^T v = 0 (n_i = dg/dx,
f_i = dg/dz); among those fields d is the one of least AAAP energy d^T (L + eta I) d.
The constraint is eliminated per sample: d_i = -n_i c_i / |n_i|^2 + T_i t_i with
c = F v and T_i a 3 x 2 tangent basis, so t solves the SPD 2n x 2n system
T^T (L + eta I) T t = -T^T (L + eta I) d0, factorised once (sparse Cholesky) for
all right-hand sides and for the adjoint solves of the regulariser's backward.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from genanalysis.aaap.energy import AAAPMatrices, Model, Penalty, aaap_matrices
from genanalysis.aaap.neighbors import Neighborhoods, knn_neighborhoods
from genanalysis.aaap.surface import SDF, sdf_gradients
from genanalysis.errors import InputError

Backend = Literal["cholespy", "splu"]

ETA = 1e-8
"""Ridge eta = ETA * tr(L) / 3n added to L before the constrained minimisation."""


def tangent_basis(normals: np.ndarray) -> np.ndarray:
    """(n, 3, 2) orthonormal bases of the planes orthogonal to ``normals`` (n, 3)."""
    unit = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.zeros_like(unit)
    use_x = np.abs(unit[:, 0]) < 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 1] = 1.0
    t1 = helper - (helper * unit).sum(1, keepdims=True) * unit
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(unit, t1)
    return np.stack([t1, t2], axis=-1)


def _block_diagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """(n, a, b) dense blocks -> (n a, n b) sparse block-diagonal matrix."""
    n, a, b = blocks.shape
    rows = np.broadcast_to((a * np.arange(n)[:, None, None] + np.arange(a)[None, :, None]), blocks.shape)
    cols = np.broadcast_to((b * np.arange(n)[:, None, None] + np.arange(b)[None, None, :]), blocks.shape)
    return sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(n * a, n * b))


class _Factor:
    """Sparse SPD factorisation with a multi-right-hand-side solve."""

    def __init__(self, S: sp.spmatrix, backend: Backend):
        self.backend = backend
        self.size = S.shape[0]
        if backend == "cholespy":
            from cholespy import CholeskySolverD, MatrixType

            coo = S.tocoo()
            self._solver = CholeskySolverD(self.size, coo.row.astype(np.int32), coo.col.astype(np.int32),
                                           coo.data.astype(np.float64), MatrixType.COO)
        elif backend == "splu":
            self._solver = spla.splu(S.tocsc(), permc_spec="MMD_AT_PLUS_A")
        else:
            raise InputError(f"backend must be 'cholespy' or 'splu', got {backend!r}", "backend")

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        rhs = np.ascontiguousarray(rhs, dtype=np.float64)
        if self.backend == "splu":
            return self._solver.solve(rhs)
        out = np.zeros_like(rhs)
        self._solver.solve(rhs, out)
        return out


class AAAPSolver:
    """Factorised constrained AAAP system at fixed samples and normals.

    ``solve(c)`` returns the least-energy field d with n_i^T d_i = -c_i (c = F v);
    ``adjoint(d, grad)`` gives the gradients of a loss w.r.t. c and the normals.

    Parameters
    ----------
    points : (n, 3) float array of surface samples.
    normals : (n, 3) float array, n_i = dg/dx (not necessarily unit; nonzero).
    k, mu_r, mu_s, model, penalty : energy settings (see :func:`aaap_matrices`).
    max_angle : normal filter of the neighbourhoods, degrees.
    neighborhoods : precomputed neighbourhoods (then ``k``/``max_angle`` are unused).
    backend : "cholespy" (CHOLMOD, default) or "splu" (SciPy SuperLU).
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray, k: int = 10, mu_r: float = 1.0,
                 mu_s: float = 1.0, model: Model = "aaap", penalty: Penalty = "relative",
                 max_angle: float = 60.0, neighborhoods: Neighborhoods | None = None,
                 backend: Backend = "cholespy"):
        points = np.asarray(points, dtype=np.float64)
        normals = _check_normals(normals, points)
        if neighborhoods is None:
            neighborhoods = knn_neighborhoods(points, normals, k, max_angle)
        matrices = aaap_matrices(points, neighborhoods, mu_r, mu_s, model, penalty)
        self._setup(points, normals, matrices, backend)

    @classmethod
    def from_matrices(cls, points: np.ndarray, normals: np.ndarray, matrices: AAAPMatrices,
                      backend: Backend = "cholespy") -> "AAAPSolver":
        """A solver from already assembled energy matrices (skips the assembly)."""
        self = cls.__new__(cls)
        points = np.asarray(points, dtype=np.float64)
        self._setup(points, _check_normals(normals, points), matrices, backend)
        return self

    def _setup(self, points, normals, matrices: AAAPMatrices, backend: Backend) -> None:
        n = len(points)
        self.points = points
        self.normals = normals
        self.matrices = matrices
        L = matrices.L
        self.eta = ETA * max(L.diagonal().sum() / (3 * n), 1e-300)
        self.L_eta = (L + self.eta * sp.identity(3 * n, format="csr")).tocsr()
        self.tangents = tangent_basis(normals)  # (n, 3, 2)
        self.T = _block_diagonal(self.tangents)  # (3n, 2n)
        self.sq_norm = (normals ** 2).sum(1)  # (n,)
        S = (self.T.T @ self.L_eta @ self.T).tocsr()
        self.system = 0.5 * (S + S.T)
        self.factor = _Factor(self.system, backend)

    @property
    def L(self) -> sp.csr_matrix:
        return self.matrices.L

    @property
    def B(self) -> sp.csr_matrix:
        return self.matrices.B

    @property
    def neighborhoods(self) -> Neighborhoods:
        return self.matrices.neighborhoods

    def solve(self, c: np.ndarray) -> np.ndarray:
        """Least-energy fields with n_i^T d_i = -c_i.

        Parameters
        ----------
        c : (n,) or (n, r) float array (c = F v for r directions v).

        Returns
        -------
        (n, 3) or (n, 3, r) float64 displacements.
        """
        c = np.asarray(c, dtype=np.float64)
        vector = c.ndim == 1
        c2 = c.reshape(len(self.points), -1)
        d0 = -(self.normals / self.sq_norm[:, None])[:, :, None] * c2[:, None, :]  # (n, 3, r)
        d0 = d0.reshape(-1, c2.shape[1])
        t = self.factor.solve(-(self.T.T @ (self.L_eta @ d0)))
        d = (d0 + self.T @ t).reshape(len(self.points), 3, -1)
        return d[:, :, 0] if vector else d

    def adjoint(self, d: np.ndarray, grad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradients of a loss l(d) w.r.t. c and the normals, given g = dl/dd (DESIGN §5.4).

        Parameters
        ----------
        d : (n, 3, r) the fields returned by :meth:`solve`.
        grad : (n, 3, r) dl/dd.

        Returns
        -------
        grad_c : (n, r); grad_normals : (n, 3).
        """
        n = len(self.points)
        r = d.shape[-1]
        nrm = self.normals[:, :, None]
        Ld = (self.L_eta @ d.reshape(3 * n, r)).reshape(n, 3, r)
        lam = -(nrm * Ld).sum(1) / self.sq_norm[:, None]  # (n, r)
        g = grad.reshape(3 * n, r)
        a = self.T @ self.factor.solve(self.T.T @ g)  # (3n, r), C a = 0
        La = (self.L_eta @ a).reshape(n, 3, r)
        b = (nrm * (grad - La)).sum(1) / self.sq_norm[:, None]  # (n, r)
        a = a.reshape(n, 3, r)
        grad_normals = -(lam[:, None, :] * a + b[:, None, :] * d).sum(-1)
        return -b, grad_normals


def _check_normals(normals, points: np.ndarray) -> np.ndarray:
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape != points.shape:
        raise InputError(f"normals must have shape {points.shape}, got {normals.shape}", "normals")
    sq = (normals ** 2).sum(1)
    if not np.isfinite(normals).all() or (sq <= 1e-24).any():
        bad = int(np.flatnonzero(~np.isfinite(sq) | (sq <= 1e-24))[0])
        raise InputError(f"SDF gradient is zero or not finite at sample {bad}", "normals")
    return normals


class DisplacementOperator(NamedTuple):
    """M with the pieces Stage II and the regulariser reuse."""

    M: np.ndarray
    """(n, 3, q) float64: d = M @ v."""
    solver: AAAPSolver
    """Holds L, B, the neighbourhoods and the factorisation."""
    normals: np.ndarray
    """(n, 3) n_i = dg/dx at the samples."""
    grad_z: np.ndarray
    """(n, q) f_i = dg/dz at the samples."""

    @property
    def L(self) -> sp.csr_matrix:
        """(3n, 3n) AAAP energy matrix at the samples."""
        return self.solver.L

    @property
    def B(self) -> sp.csr_matrix:
        """(9n, 3n) map from displacements to the optimal local coefficients y*."""
        return self.solver.B

    @property
    def neighborhoods(self) -> Neighborhoods:
        return self.solver.neighborhoods


def aaap_operator(sdf: SDF, z: torch.Tensor, points, k: int = 10, mu_r: float = 1.0, mu_s: float = 1.0,
                  model: Model = "aaap", penalty: Penalty = "relative", max_angle: float = 60.0,
                  backend: Backend = "cholespy") -> DisplacementOperator:
    """M and its solver for samples ``points`` (n, 3) on g(., z) = 0; see :func:`displacement_operator`."""
    z = torch.as_tensor(z)
    if z.ndim != 1:
        raise InputError(f"z must have shape (q,), got {tuple(z.shape)}", "z")
    x = torch.as_tensor(points, dtype=z.dtype, device=z.device)
    if x.ndim != 2 or x.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {tuple(x.shape)}", "points")
    grads = sdf_gradients(sdf, x, z)
    normals = grads.grad_x.cpu().double().numpy()
    F = grads.grad_z.cpu().double().numpy()
    solver = AAAPSolver(x.detach().cpu().double().numpy(), normals, k, mu_r, mu_s, model, penalty,
                        max_angle, backend=backend)
    return DisplacementOperator(solver.solve(F), solver, normals, F)


def displacement_operator(sdf: SDF, z: torch.Tensor, points, k: int = 10, mu_r: float = 1.0,
                          mu_s: float = 1.0, model: Model = "aaap", penalty: Penalty = "relative",
                          max_angle: float = 60.0, backend: Backend = "cholespy") -> np.ndarray:
    """Displacement operator M (n, 3, q) float64: d = M @ v when z moves by v.

    Parameters
    ----------
    sdf : callable (x (n, 3), z (n, q) or (q,)) -> (n,) torch SDF family.
    z : (q,) latent code.
    points : (n, 3) samples on g(., z) = 0 (array or tensor).
    k : neighbours per sample; mu_r, mu_s : scale / shear penalties;
    model : "aaap" or "acap"; penalty : "relative" or "absolute";
    max_angle : normal filter of the neighbourhoods (degrees);
    backend : sparse factorisation ("cholespy" or "splu").
    """
    return aaap_operator(sdf, z, points, k, mu_r, mu_s, model, penalty, max_angle, backend).M
