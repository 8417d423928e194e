"""Normal-angle distance between samples: the No-TanAnal cue (DESIGN §8, last line).

The ablation replaces the tangent-space analysis by a purely geometric cue, in
the spirit of dihedral-angle segmentation (Katz & Tal 2003): on the kNN graph of
the samples each edge costs

    c_ij = (1 − δ) · ‖p_i − p_j‖ / mean edge length
           + δ · η_ij (1 − n_i·n_j) / mean angular term,

with η_ij = 1 across concave creases ((n_i − n_j)·(p_i − p_j) < 0) and
``convex_factor`` < 1 across convex ones, and D(i, j) is the shortest-path
length.  Parts of man-made shapes meet at creases, so D grows across them.
Same interface as ``affine_fit_distance``: an (n, n) float32 symmetric matrix.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from genanalysis.errors import ConfigError, InputError


def normal_angle_distance(
    points: np.ndarray,
    normals: np.ndarray,
    neighbors: np.ndarray,
    angle_weight: float = 0.5,
    convex_factor: float = 0.2,
) -> np.ndarray:
    """Shortest-path distance on the kNN graph with dihedral-angle edge costs.

    Parameters
    ----------
    points : (n, 3) float array
    normals : (n, 3) float array, outward (normalised here; zero rows rejected).
    neighbors : (n, k) int array; entries < 0 and self-loops are ignored.
    angle_weight : float in [0, 1]
        δ: 0 is pure graph geodesic, 1 pure angular cost.
    convex_factor : float >= 0
        η for convex edges (concave edges have η = 1).

    Returns
    -------
    D : (n, n) float32, symmetric, zero diagonal.  Pairs in different graph
    components get twice the largest finite distance.
    """
    P = np.asarray(points, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    nb = np.asarray(neighbors)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise InputError(f"points must have shape (n, 3), got {P.shape}")
    n = P.shape[0]
    if N.shape != (n, 3):
        raise InputError(f"normals must have shape ({n}, 3), got {N.shape}")
    if nb.ndim != 2 or nb.shape[0] != n or not np.issubdtype(nb.dtype, np.integer):
        raise InputError(f"neighbors must be an integer array of shape ({n}, k), got {nb.dtype} {nb.shape}")
    if nb.size and nb.max() >= n:
        raise InputError(f"neighbors holds index {int(nb.max())} >= n = {n}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(N))):
        raise InputError("points or normals hold non-finite values")
    norm = np.linalg.norm(N, axis=1)
    if np.any(norm == 0):
        raise InputError(f"normal of sample {int(np.flatnonzero(norm == 0)[0])} is zero")
    if not 0.0 <= angle_weight <= 1.0 or convex_factor < 0:
        raise ConfigError("angle_weight must lie in [0, 1] and convex_factor be >= 0")
    N = N / norm[:, None]

    rows = np.repeat(np.arange(n), nb.shape[1])
    cols = nb.ravel()
    keep = (cols >= 0) & (cols != rows)
    rows, cols = np.unique(np.stack([rows[keep], cols[keep]]), axis=1)
    if rows.size == 0:
        raise InputError("neighbors defines no edges")
    dp = P[rows] - P[cols]
    length = np.linalg.norm(dp, axis=1)
    dn = N[rows] - N[cols]
    concave = np.einsum("ec,ec->e", dn, dp) < 0
    eta = np.where(concave, 1.0, convex_factor)
    angular = eta * (1.0 - np.einsum("ec,ec->e", N[rows], N[cols]))
    mean_len = length.mean() if length.mean() > 0 else 1.0
    mean_ang = angular.mean() if angular.mean() > 0 else 1.0
    cost = (1.0 - angle_weight) * length / mean_len + angle_weight * angular / mean_ang
    # csgraph treats explicit zeros as missing edges: keep coincident points connected.
    cost = np.maximum(cost, 1e-12 * max(cost.max(), 1.0))
    # the edge cost is symmetric in (i, j); directed=False walks edges both ways.
    G = scipy.sparse.coo_matrix((cost, (rows, cols)), shape=(n, n)).tocsr()
    D = scipy.sparse.csgraph.shortest_path(G, method="D", directed=False)
    finite = np.isfinite(D)
    if not finite.all():
        D[~finite] = 2.0 * D[finite].max() if D[finite].max() > 0 else 1.0
    np.fill_diagonal(D, 0.0)
    return D.astype(np.float32)
