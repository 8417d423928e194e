"""Affine-fit distance between samples from variation fields (DESIGN §6, paper §4.2).

For every sample i and field l an affine map is fitted to the field on the
neighbourhood of i; how badly that map explains the field at another sample j
measures whether i and j move as one part:

    (A_li, b_li) = argmin_{A, b} Σ_{j∈N_i} ‖A p_j + b − u_lj‖² + ρ_i μ ‖sym₀(A)‖²_F
    ε_lij = ‖A_li p_j + b_li − u_lj‖,     D(i, j) = (Σ_l w_l ε_lij²)^{1/2},
    w_l = λ_1 / λ_l.

Surface neighbourhoods are (nearly) planar, so a plain least-squares fit leaves
the image of the normal direction, A n_i, undetermined, and the fit then says
nothing about samples off the tangent plane (e.g. the other faces of a box).
The small penalty μ on the symmetric traceless part sym₀(A) (ρ_i = Σ_j ‖p_j − c_i‖²
makes it scale-invariant) completes A in the most rigid way: the missing column
is filled with the rotation and isotropic scale seen in the tangent plane, and
has no effect where the neighbourhood spans 3D and μ is small.  A tiny ridge
keeps collinear and single-point neighbourhoods finite.

Default μ = 1e-3 (``bench/analysis.py``): on flat box faces a similarity field
then gives D ≈ 1e-6 (μ = 0: ≈ 0.1 of the field), and on the AAAP two-box family
(rounded boxes, stretch and shear fields, AAAP μ = 0.01) it keeps the across/within
ratio of D near that of the plain fit, where μ = 1e-2 lowers it.
"""

from __future__ import annotations

import numpy as np

from genanalysis.errors import ConfigError, InputError
from genanalysis.progress import tqdm


def symmetric_traceless_projector(dtype=np.float64) -> np.ndarray:
    """Projector onto the symmetric traceless 3×3 matrices, acting on row-major vec(A).

    Returns
    -------
    (9, 9) array P with vec(A)ᵀ P vec(A) = ‖sym(A) − tr(A)/3·I‖²_F.
    """
    basis = np.zeros((5, 3, 3), dtype=np.float64)
    basis[0] = np.diag([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    basis[1] = np.diag([-1.0, 2.0, -1.0]) / np.sqrt(6.0)
    for k, (a, b) in enumerate([(0, 1), (0, 2), (1, 2)], start=2):
        basis[k, a, b] = basis[k, b, a] = 1.0 / np.sqrt(2.0)
    S = basis.reshape(5, 9)
    return (S.T @ S).astype(dtype)


def field_weights(eigenvalues: np.ndarray, rel_floor: float = 1e-6) -> np.ndarray:
    """Weights w_l = λ_1/λ_l with eigenvalues clipped below at rel_floor·max|λ|.

    Parameters
    ----------
    eigenvalues : (l,) float array, ascending (as from ``variation_fields``).
    rel_floor : float
        Eigenvalues (≈ 0 for rigid motions, or slightly negative by round-off)
        are clipped to at least ``rel_floor · max|λ|`` so weights stay finite.

    Returns
    -------
    (l,) float64 weights in (0, 1]; all ones when every eigenvalue is 0.
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    top = np.max(np.abs(lam)) if lam.size else 0.0
    if top == 0.0:
        return np.ones_like(lam)
    clipped = np.maximum(lam, rel_floor * top)
    return clipped.min() / clipped


def _neighbourhood_mask(neighbors: np.ndarray, n: int, include_self: bool) -> tuple[np.ndarray, np.ndarray]:
    rows = np.arange(n)[:, None]
    valid = neighbors >= 0
    if include_self:
        valid &= neighbors != rows
        neighbors = np.concatenate([rows, neighbors], axis=1)
        valid = np.concatenate([np.ones((n, 1), dtype=bool), valid], axis=1)
    return np.where(valid, neighbors, 0), valid


def local_affine_fits(
    points: np.ndarray,
    fields: np.ndarray,
    neighbors: np.ndarray,
    sym_penalty: float = 1e-3,
    ridge: float = 1e-8,
    include_self: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Fit one affine map per sample and field on the sample's neighbourhood.

    Parameters
    ----------
    points : (n, 3) float array
    fields : (l, n, 3) float array
    neighbors : (n, k) int array; entries < 0 are ignored (ragged neighbourhoods).
    sym_penalty, ridge : float
        μ and the relative ridge of the module docstring.
    include_self : bool
        Add i to its own neighbourhood N_i when the row lacks it.

    Returns
    -------
    A : (l, n, 3, 3) float64 and b : (l, n, 3) float64 with the fitted map
    x ↦ A[l, i] @ x + b[l, i] in the frame of ``points``.
    """
    P = np.asarray(points, dtype=np.float64)
    U = np.asarray(fields, dtype=np.float64)
    n = P.shape[0]
    idx, valid = _neighbourhood_mask(np.asarray(neighbors), n, include_self)
    w = valid.astype(np.float64)
    count = w.sum(axis=1)
    if np.any(count == 0):
        bad = int(np.flatnonzero(count == 0)[0])
        raise InputError(f"neighbourhood of sample {bad} is empty")
    Pn = P[idx]  # (n, k, 3)
    centre = np.einsum("nk,nkc->nc", w, Pn) / count[:, None]
    Q = (Pn - centre[:, None, :]) * w[..., None]  # (n, k, 3), masked, sums to 0
    C = np.einsum("nkb,nkd->nbd", Q, Q)  # (n, 3, 3)
    rho = np.trace(C, axis1=1, axis2=2)  # (n,)
    floor = 1e-12 * rho.max() if rho.max() > 0 else 1.0
    rho_safe = np.maximum(rho, floor)
    G = np.einsum("ac,nbd->nabcd", np.eye(3), C).reshape(n, 9, 9)
    G = G + (sym_penalty * rho)[:, None, None] * symmetric_traceless_projector()
    G = G + (ridge * rho_safe)[:, None, None] * np.eye(9)
    Un = U[:, idx]  # (l, n, k, 3)
    mean_u = np.einsum("nk,lnkc->lnc", w, Un) / count[None, :, None]
    R = np.einsum("lnka,nkb->nabl", Un, Q).reshape(n, 9, -1)  # (n, 9, l)
    X = np.linalg.solve(G, R)  # (n, 9, l)
    A = np.moveaxis(X.reshape(n, 3, 3, -1), 3, 0)  # (l, n, 3, 3)
    b = mean_u - np.einsum("lnab,nb->lna", A, centre)
    return A, b


def affine_fit_distance(
    points: np.ndarray,
    fields: np.ndarray,
    eigenvalues: np.ndarray,
    neighbors: np.ndarray,
    sym_penalty: float = 1e-3,
    ridge: float = 1e-8,
    rel_floor: float = 1e-6,
    include_self: bool = True,
    symmetrize: str = "mean",
    max_bytes: int = 2**26,
    progress: bool = False,
) -> np.ndarray:
    """Stage II distance matrix D between the samples of one shape.

    Parameters
    ----------
    points : (n, 3) float array
        Surface samples (normalised frame).
    fields : (l, n, 3) float array
        Variation fields u_l (``variation_fields(...).fields``).
    eigenvalues : (l,) float array
        Their energies λ_l, ascending; weights w_l = λ_1/λ_l (``field_weights``).
    neighbors : (n, k) int array
        Neighbourhood of each sample for the fit; entries < 0 are ignored.
    sym_penalty : float
        μ ≥ 0, penalty on the symmetric traceless part of A (0: plain least squares).
    ridge : float
        Relative ridge on A for degenerate neighbourhoods.
    rel_floor : float
        Eigenvalue floor relative to max|λ| (see ``field_weights``).
    include_self : bool
        Add i to N_i when the row lacks it.
    symmetrize : {"mean", "max"}
        D ← (D + Dᵀ)/2 or max(D, Dᵀ).
    max_bytes : int
        Budget of the residual block (l × chunk × 3 × n float64): rows i are
        processed in chunks that fit it; the n × n outputs come on top.
    progress : bool
        Show a tqdm bar over the chunks.

    Returns
    -------
    D : (n, n) float32, symmetric, non-negative, zero diagonal.
    """
    P = np.asarray(points)
    U = np.asarray(fields)
    lam = np.asarray(eigenvalues)
    nb = np.asarray(neighbors)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise InputError(f"points must have shape (n, 3), got {P.shape}")
    n = P.shape[0]
    if U.ndim != 3 or U.shape[1:] != (n, 3) or U.shape[0] == 0:
        raise InputError(f"fields must have shape (l, {n}, 3), got {U.shape}")
    if lam.shape != (U.shape[0],):
        raise InputError(f"eigenvalues must have shape ({U.shape[0]},), got {lam.shape}")
    if nb.ndim != 2 or nb.shape[0] != n or not np.issubdtype(nb.dtype, np.integer):
        raise InputError(f"neighbors must be an integer array of shape ({n}, k), got {nb.dtype} {nb.shape}")
    if nb.size and nb.max() >= n:
        raise InputError(f"neighbors holds index {int(nb.max())} >= n = {n}")
    for name, arr in (("points", P), ("fields", U), ("eigenvalues", lam)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name} holds non-finite values")
    if symmetrize not in ("mean", "max"):
        raise ConfigError(f"symmetrize must be 'mean' or 'max', got {symmetrize!r}")
    if sym_penalty < 0 or ridge < 0 or rel_floor <= 0:
        raise ConfigError("sym_penalty and ridge must be >= 0 and rel_floor > 0")

    A, b = local_affine_fits(P, U, nb, sym_penalty=sym_penalty, ridge=ridge, include_self=include_self)
    w = field_weights(lam, rel_floor)
    # fold sqrt(w_l) into maps and fields: D² = Σ_l,c (√w A p_j + √w b − √w u_j)_c²
    sw = np.sqrt(w)
    A = A * sw[:, None, None, None]
    b = b * sw[:, None, None]
    Ut = np.ascontiguousarray((U.astype(np.float64) * sw[:, None, None]).transpose(0, 2, 1))  # (l, 3, n)
    Pt = np.ascontiguousarray(P.astype(np.float64).T)  # (3, n)
    num_fields = U.shape[0]
    chunk = int(max(1, max_bytes // (num_fields * n * 3 * 8)))
    D2 = np.empty((n, n), dtype=np.float64)
    starts = range(0, n, chunk)
    for s in tqdm(starts, desc="affine-fit distance", disable=not progress, leave=False):
        e = min(n, s + chunk)
        res = np.matmul(A[:, s:e], Pt)  # (l, c, 3, n)
        res += b[:, s:e, :, None]
        res -= Ut[:, None]
        D2[s:e] = np.einsum("lcdn,lcdn->cn", res, res)
    D = np.sqrt(np.maximum(D2, 0.0))
    D = 0.5 * (D + D.T) if symmetrize == "mean" else np.maximum(D, D.T)
    np.fill_diagonal(D, 0.0)
    return D.astype(np.float32)
