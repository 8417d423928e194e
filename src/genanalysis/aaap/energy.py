"""AAAP / ACAP deformation energy as sparse matrices (DESIGN §5.2).

For samples p_i with neighbourhoods N_i and a displacement field d (n, 3),

    e(p, d) = min_y sum_i [ sum_{j in N_i} |A_i (p_i - p_j) - (d_i - d_j)|^2
                            + rho_i (mu_r s_i^2 + mu_s |a_i|^2) ]

with A_i = s_i I + [c_i]_x + sum_k a_ik S_k (S_k an orthonormal basis of the
symmetric traceless matrices) and y_i = (s_i, c_i, a_i) in R^9. The minimiser is
y* = B d and the minimum is e = d^T L d, with L (3n, 3n) and B (9n, 3n) sparse and
d flattened sample-major (d[3i + c]). Everything is assembled with batched 9x9
solves and one COO assembly; there is no loop over samples.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import scipy.sparse as sp

from genanalysis.aaap.neighbors import Neighborhoods
from genanalysis.errors import InputError

Model = Literal["aaap", "acap"]
Penalty = Literal["relative", "absolute"]

RIDGE = 1e-10
"""Relative ridge added to every local normal matrix G_i (keeps degenerate ones finite)."""


def affine_basis() -> np.ndarray:
    """(9, 3, 3) float64 basis of 3x3 matrices: I, the cross-product generators, S_1..S_5.

    ``sum_b y_b basis[b]`` with y = (s, c, a) is s I + [c]_x + sum_k a_k S_k, where
    [c]_x e = c x e and the S_k are Frobenius-orthonormal, symmetric and traceless.
    """
    basis = np.zeros((9, 3, 3))
    basis[0] = np.eye(3)
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = 1.0
        basis[1 + axis] = np.cross(e, np.eye(3)).T  # column m is e x e_m
    basis[4] = np.diag([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    basis[5] = np.diag([-1.0, 2.0, -1.0]) / np.sqrt(6.0)
    for b, (r, c) in enumerate([(0, 1), (0, 2), (1, 2)], start=6):
        basis[b, r, c] = basis[b, c, r] = 1.0 / np.sqrt(2.0)
    return basis


def num_coefficients(model: Model) -> int:
    """9 for AAAP (scale, rotation, 5 shears); 4 for ACAP (scale, rotation)."""
    return 9 if model == "aaap" else 4


def penalty_diagonal(mu_r: float, mu_s: float, model: Model = "aaap") -> np.ndarray:
    """Diagonal of R: (mu_r, 0, 0, 0, mu_s x 5), truncated to the model's coefficients."""
    return np.array([mu_r, 0.0, 0.0, 0.0] + [mu_s] * 5)[: num_coefficients(model)]


class AAAPMatrices(NamedTuple):
    """Sparse energy matrices of one point set."""

    L: sp.csr_matrix
    """(3n, 3n) symmetric PSD: e(p, d) = d^T L d."""
    B: sp.csr_matrix
    """(9n, 3n): y* = B d (rows 9i..9i+8 are (s_i, c_i, a_i); a_i = 0 for ACAP)."""
    neighborhoods: Neighborhoods
    rho: np.ndarray
    """(n,) penalty scale rho_i."""


def _local_systems(points: np.ndarray, nbhd: Neighborhoods, mu_r: float, mu_s: float,
                  model: Model = "aaap", penalty: Penalty = "relative"):
    """Per-sample pieces: E (n, m, 3, p), edge weights w (n, m), G (n, p, p), rho (n,).

    E[i, s] is the 3 x p matrix with E y = A(y) (p_i - p_j), j = index[i, s]; slot 0
    (the sample itself) has zero weight.
    """
    basis = affine_basis()[: num_coefficients(model)]
    edges = points[:, None, :] - points[nbhd.index]  # (n, m, 3)
    w = nbhd.mask.astype(np.float64)
    w[:, 0] = 0.0
    E = np.einsum("bcd,isd->iscb", basis, edges)
    sq = (edges ** 2).sum(-1)
    if penalty == "relative":
        rho = (w * sq).sum(1)
    elif penalty == "absolute":
        rho = np.ones(len(points))
    else:
        raise InputError(f"penalty must be 'relative' or 'absolute', got {penalty!r}", "penalty")
    Ew = (E * np.sqrt(w)[:, :, None, None]).reshape(len(points), -1, E.shape[-1])  # (n, 3m, p)
    G = np.swapaxes(Ew, 1, 2) @ Ew
    G = G + rho[:, None, None] * np.diag(penalty_diagonal(mu_r, mu_s, model))[None]
    h2 = (w * sq).sum() / max(w.sum(), 1.0)
    scale = np.trace(G, axis1=1, axis2=2) / G.shape[1] + h2 + 1e-300
    G = G + (RIDGE * scale)[:, None, None] * np.eye(G.shape[1])[None]
    return E, w, G, rho


def aaap_matrices(points: np.ndarray, nbhd: Neighborhoods, mu_r: float = 1.0, mu_s: float = 1.0,
                  model: Model = "aaap", penalty: Penalty = "relative") -> AAAPMatrices:
    """Assemble L (3n, 3n) and B (9n, 3n) of the AAAP (or ACAP) energy.

    Parameters
    ----------
    points : (n, 3) float array of surface samples.
    nbhd : their neighbourhoods (self in column 0).
    mu_r, mu_s : penalties on the scale s_i and the shears a_i.
    model : "aaap" (9 coefficients) or "acap" (no a_i).
    penalty : "relative" (rho_i = sum_j |p_i - p_j|^2) or "absolute" (rho_i = 1).
    """
    points = np.asarray(points, dtype=np.float64)
    if model not in ("aaap", "acap"):
        raise InputError(f"model must be 'aaap' or 'acap', got {model!r}", "model")
    if points.ndim != 2 or points.shape[1] != 3 or len(points) != len(nbhd.index):
        raise InputError(f"points must have shape ({len(nbhd.index)}, 3), got {points.shape}", "points")
    if mu_r < 0 or mu_s < 0:
        raise InputError(f"mu_r and mu_s must be >= 0, got {mu_r}, {mu_s}", "mu")
    n = len(points)
    index = nbhd.index
    m = index.shape[1]
    E, w, G, rho = _local_systems(points, nbhd, mu_r, mu_s, model, penalty)
    p = G.shape[1]
    # W_i (p, m, 3): b_i = W_i d_local; slot 0 gets sum_j w E^T, slot s gets -w E^T.
    Et = np.swapaxes(E, -1, -2) * w[:, :, None, None]  # (n, m, p, 3)
    W = -Et
    W[:, 0] = Et.sum(1)
    W = np.transpose(W, (0, 2, 1, 3)).reshape(n, p, 3 * m)
    GinvW = np.linalg.solve(G, W)  # (n, p, 3m)
    # K_i: star Laplacian of the edges (i, j) in slot space, kron I3.
    Ks = np.zeros((n, m, m))
    Ks[:, 0, 0] = w.sum(1)
    Ks[:, 0, 1:] = -w[:, 1:]
    Ks[:, 1:, 0] = -w[:, 1:]
    Ks[:, np.arange(1, m), np.arange(1, m)] = w[:, 1:]
    K = (Ks[:, :, None, :, None] * np.eye(3)[None, None, :, None, :]).reshape(n, 3 * m, 3 * m)
    Li = K - np.swapaxes(W, 1, 2) @ GinvW
    Li = 0.5 * (Li + np.swapaxes(Li, 1, 2))
    # int32 indices: SciPy's COO -> CSR conversion (duplicate summation) is ~3x faster than with int64
    dof = (3 * index[:, :, None] + np.arange(3)).reshape(n, 3 * m).astype(np.int32)  # (n, 3m)
    rows = np.broadcast_to(dof[:, :, None], Li.shape).ravel()
    cols = np.broadcast_to(dof[:, None, :], Li.shape).ravel()
    L = sp.coo_matrix((Li.ravel(), (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
    # B row 9i + b (b < p) holds G_i^{-1} W_i over the dofs of N_i; rows b >= p (ACAP) are empty
    counts = np.zeros((n, 9), dtype=np.int64)
    counts[:, :p] = 3 * m
    indptr = np.concatenate([[0], np.cumsum(counts.ravel())])
    bcol = np.broadcast_to(dof[:, None, :], GinvW.shape).ravel()
    B = sp.csr_matrix((GinvW.ravel(), bcol, indptr), shape=(9 * n, 3 * n))
    return AAAPMatrices(L, B, nbhd, rho)


def aaap_energy(L: sp.spmatrix, d: np.ndarray) -> float:
    """e(p, d) = d^T L d for a displacement field d (n, 3)."""
    flat = np.asarray(d, dtype=np.float64).reshape(-1)
    return float(flat @ (L @ flat))


def affine_from_coefficients(y: np.ndarray) -> np.ndarray:
    """(..., 9) coefficients (s, c, a) -> (..., 3, 3) matrices A = s I + [c]_x + sum a_k S_k."""
    return np.einsum("...b,bcd->...cd", y, affine_basis())
