"""Tangent-space variation fields of a shape generator (DESIGN §6, paper §4.2).

At a latent code z the displacement operator M maps a latent direction v to the
surface displacement d = M v; the AAAP energy of that displacement is
dᵀ L d = vᵀ H v with H = Mᵀ L M.  The directions of smallest energy move the
shape most "as-affine-as-possible"; their fields u_l = M v_l are what Stage II
analyses.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.sparse

from genanalysis.errors import ConfigError, InputError


class VariationFields(NamedTuple):
    """Smallest eigenpairs of H = Mᵀ L M and their displacement fields."""

    eigenvalues: np.ndarray
    """(l,) float64, ascending."""
    fields: np.ndarray
    """(l, n, 3) float64, u_l = M v_l."""
    coefficients: np.ndarray
    """(q, l) float64, the eigenvectors v_l as columns."""


def variation_fields(
    M: np.ndarray,
    L: scipy.sparse.spmatrix | np.ndarray,
    num_fields: int = 20,
    generalized: bool = False,
    ridge: float = 1e-8,
) -> VariationFields:
    """Smallest-energy latent directions and the surface fields they induce.

    Parameters
    ----------
    M : (n, 3, q) float array
        Displacement operator: moving z by v moves sample i by ``M[i] @ v``.
        Flattened as ``M.reshape(3n, q)``, i.e. row ``3 i + c`` is coordinate c of
        sample i, the ordering of L.
    L : (3n, 3n) scipy.sparse matrix or dense array
        Symmetric positive semi-definite AAAP energy matrix, e(d) = dᵀ L d.
    num_fields : int
        Number l of eigenpairs kept, 1 <= l <= q.
    generalized : bool
        Solve H v = λ (Mᵀ M + ridge·tr(MᵀM)/q·I) v, which normalises the energy by
        the displacement magnitude (fields then have unit norm), instead of
        H v = λ v (unit-norm coefficients).
    ridge : float
        Relative ridge on Mᵀ M for the generalised problem (rank-deficient M).

    Returns
    -------
    VariationFields
        eigenvalues (l,), fields (l, n, 3), coefficients (q, l), float64.
    """
    M = np.asarray(M)
    if M.ndim != 3 or M.shape[1] != 3 or M.shape[0] == 0 or M.shape[2] == 0:
        raise InputError(f"M must have shape (n, 3, q), got {M.shape}")
    n, _, q = M.shape
    if not np.all(np.isfinite(M)):
        raise InputError("M holds non-finite values")
    if L.shape != (3 * n, 3 * n):
        raise InputError(f"L must have shape ({3 * n}, {3 * n}) for n = {n} samples, got {L.shape}")
    num_fields = int(num_fields)
    if not 1 <= num_fields <= q:
        raise ConfigError(f"num_fields = {num_fields} must lie in [1, q = {q}]")
    if ridge < 0:
        raise ConfigError(f"ridge = {ridge} must be >= 0")

    Mf = M.reshape(3 * n, q).astype(np.float64, copy=False)
    LM = L @ Mf
    LM = np.asarray(LM.todense() if scipy.sparse.issparse(LM) else LM, dtype=np.float64)
    H = Mf.T @ LM
    H = 0.5 * (H + H.T)
    subset = (0, num_fields - 1)
    if generalized:
        B = Mf.T @ Mf
        B = 0.5 * (B + B.T)
        B[np.diag_indices(q)] += max(ridge * np.trace(B) / q, np.finfo(np.float64).tiny)
        lam, V = scipy.linalg.eigh(H, B, subset_by_index=subset)
    else:
        lam, V = scipy.linalg.eigh(H, subset_by_index=subset)
    fields = np.einsum("icq,ql->lic", M.astype(np.float64, copy=False), V)
    return VariationFields(eigenvalues=lam, fields=fields, coefficients=V)
