"""Spectral clustering of the segment affinity (DESIGN §8.3, Algorithm 1).

Embedding: eigenvectors u_2..u_e of the smallest eigenvalues of the normalised
Laplacian L̄ = I − D^{-1/2} W D^{-1/2}, each scaled by sqrt(λ̄_2 / λ̄_l).  Parts:
soft (probabilistic, isotropic) k-means, i.e. a spherical Gaussian mixture, from
farthest-point initial centres; the number of parts K maximises r_{K−1}/r_K, r_k
the covering radius of the first k farthest-point centres.

Default clustering (``clustering="njw"`` in ``cosegment``, a departure from DESIGN
§8.3): the embedding is taken orthogonal to the per-shape constant functions
(``spectral_embedding(groups=...)``), its rows are scaled to unit length (Ng, Jordan &
Weiss 2002) and clustered by k-means with k-means++ restarts; K is where the spectrum
jumps most (eigengap), lowered with ``num_parts_rule="typical-shape"`` to the largest K at
which the median shape holds all K clusters (``typical_shape_num_parts``). On COSEG chairs
§8.3 as written returned groups of similar shapes as parts (1.0-1.25 parts per 3-part chair
at K = 3, README).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from sklearn.cluster import AgglomerativeClustering, KMeans
from sklearn.mixture import GaussianMixture

from genanalysis.errors import ConfigError, InputError


class SoftClusters(NamedTuple):
    """Result of ``soft_kmeans``."""

    labels: np.ndarray
    """(T,) int64 in [0, K), most probable cluster, ids renumbered 0.. in order of use."""
    probabilities: np.ndarray
    """(T, K) float64, rows sum to 1 (columns in the renumbered order, unused ones last)."""


def spectral_embedding(W: scipy.sparse.spmatrix | np.ndarray, num_eigenvectors: int = 10, floor: float = 1e-9,
                       groups: np.ndarray | None = None, dense_limit: int = 3000,
                       return_eigenvalues: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Scaled eigenvectors u_2..u_e of the normalised Laplacian of W.

    With ``groups`` (row offsets of the shapes' segments), the eigenvectors are taken
    orthogonal to every function constant on one shape (the vectors D^{1/2} 1_s, which
    hold the trivial u_1): what is left varies inside shapes, i.e. between their parts.
    Without it, a collection whose shapes are linked to few others (a chain or tree of
    near shapes) has its smallest eigenvectors nearly constant per shape, and the parts
    found are groups of shapes.

    Parameters
    ----------
    W : (T, T) symmetric non-negative affinity (sparse or dense).
    num_eigenvectors : e; rows get e − 1 coordinates (fewer when T < e).
    floor : eigenvalues are clipped below at ``floor`` for the scaling (disconnected
        graphs have several zero eigenvalues).
    groups : (S + 1,) int offsets, optional; shape s owns rows groups[s]:groups[s+1].
    dense_limit : up to this many rows a dense eigensolver, above it Lanczos (``eigsh``).
    return_eigenvalues : also return the Laplacian eigenvalues, ascending, starting with the
        trivial 0 of u_1 (with groups: 0 followed by those of the returned columns).

    Returns
    -------
    (T, min(e, T) − 1) float64 embedding (with groups: min(e − 1, T − S) columns)
    [, eigenvalues (columns + 1,) float64].
    """
    T = W.shape[0]
    if W.shape != (T, T) or T < 2:
        raise InputError(f"affinity must be square with at least 2 rows, got {W.shape}")
    W = scipy.sparse.csr_matrix(W, dtype=np.float64)
    deg = np.asarray(W.sum(axis=1)).ravel()
    inv_sqrt = 1.0 / np.sqrt(np.maximum(deg, 1e-12 * max(deg.max(), 1e-300)))
    A = scipy.sparse.diags(inv_sqrt) @ W @ scipy.sparse.diags(inv_sqrt)
    A = 0.5 * (A + A.T)
    e = min(int(num_eigenvectors), T)
    if e < 2:
        raise ConfigError(f"num_eigenvectors = {num_eigenvectors} must be >= 2")
    if groups is None:
        lam, U = _top_eigenvectors(A, e, T <= dense_limit or e >= T - 1)
        lam = 1.0 - lam
        scaled = np.maximum(lam, floor)
        X = U[:, 1:] * np.sqrt(scaled[1] / scaled[1:])[None, :]
        return (X, np.concatenate([[0.0], np.maximum(lam[1:], 0.0)])) if return_eigenvalues else X
    offsets = np.asarray(groups, dtype=np.int64)
    if offsets.ndim != 1 or offsets[0] != 0 or offsets[-1] != T or np.any(np.diff(offsets) < 1):
        raise InputError(f"groups must be increasing offsets from 0 to {T} with no empty group")
    S = len(offsets) - 1
    e = min(e - 1, T - S)
    if e < 1:
        raise InputError(f"{S} groups leave no direction to embed {T} rows in")
    # Q: orthonormal columns D^{1/2} 1_s (disjoint supports); B = P A P − 2 Q Qᵀ, P = I − Q Qᵀ,
    # has A's spectrum on the complement of span Q and −2 on span Q, so its top e are the wanted ones
    q = np.sqrt(np.maximum(deg, 0.0))
    owner = np.repeat(np.arange(S), np.diff(offsets))
    norms = np.sqrt(np.bincount(owner, weights=q**2, minlength=S))
    Q = scipy.sparse.csr_matrix((q / np.where(norms > 0, norms, 1.0)[owner], (np.arange(T), owner)), shape=(T, S))

    def apply_B(x):
        x = np.asarray(x).reshape(T, -1)
        ax = A @ (x - Q @ (Q.T @ x))
        return (ax - Q @ (Q.T @ ax) - 2.0 * (Q @ (Q.T @ x))).reshape(T, -1)

    if T <= dense_limit or e >= T - S - 1:
        B = apply_B(np.eye(T))
        lam, U = _top_eigenvectors(0.5 * (B + B.T), e, True)
    else:
        op = scipy.sparse.linalg.LinearOperator((T, T), matvec=lambda x: apply_B(x).ravel(), matmat=apply_B,
                                                dtype=np.float64)
        lam, U = _top_eigenvectors(op, e, False)
    lam = 1.0 - lam
    scaled = np.maximum(lam, floor)
    X = U * np.sqrt(scaled[0] / scaled)[None, :]
    return (X, np.concatenate([[0.0], np.maximum(lam, 0.0)])) if return_eigenvalues else X


def _top_eigenvectors(A, e: int, dense: bool) -> tuple[np.ndarray, np.ndarray]:
    """The e largest eigenpairs of symmetric A, largest first: (e,), (T, e)."""
    T = A.shape[0]
    if dense:
        M = A.toarray() if scipy.sparse.issparse(A) else np.asarray(A)
        mu, U = scipy.linalg.eigh(M, subset_by_index=(T - e, T - 1))
    else:
        v0 = np.random.default_rng(0).random(T)  # deterministic start vector
        mu, U = scipy.sparse.linalg.eigsh(A, k=e, which="LA", tol=1e-8, v0=v0)
    order = np.argsort(-mu)
    return mu[order], U[:, order]


def fps_radii(X: np.ndarray, max_centres: int) -> tuple[np.ndarray, np.ndarray]:
    """Farthest-point centres and covering radii.

    The first centre is the row farthest from the mean; centre k+1 is the row
    farthest from the first k, and r_k is that distance (the covering radius of
    k centres).

    Parameters
    ----------
    X : (T, e) float array;  max_centres : int, 1 <= max_centres <= T.

    Returns
    -------
    centres : (max_centres,) int64 row indices;  radii : (max_centres,) float64, r_1..r_max.
    """
    X = np.asarray(X, dtype=np.float64)
    first = int(np.argmax(np.linalg.norm(X - X.mean(axis=0), axis=1)))
    centres = [first]
    dist = np.linalg.norm(X - X[first], axis=1)
    radii = []
    for _ in range(max_centres):
        nxt = int(np.argmax(dist))
        radii.append(float(dist[nxt]))
        if len(centres) == max_centres:
            break
        centres.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(X - X[nxt], axis=1))
    return np.asarray(centres, dtype=np.int64), np.asarray(radii)


def choose_num_parts(radii: np.ndarray, min_parts: int = 2) -> int:
    """K in [min_parts, len(radii)] maximising r_{K−1}/r_K (first K with r_K = 0 wins); 1 if len < 2."""
    r = np.asarray(radii, dtype=np.float64)
    if r.size < 2:
        return 1
    zero = np.flatnonzero(r[1:] <= 1e-12 * max(r[0], 1e-300))
    if zero.size:
        return int(zero[0]) + 2
    low = min(max(int(min_parts), 2), r.size)
    return int(np.argmax(r[low - 2:-1] / r[low - 1:])) + low


def farthest_point_centres(X: np.ndarray, num_parts: int) -> tuple[np.ndarray, np.ndarray]:
    """K farthest-point centres for a user-given K, refusing a K the rows cannot give.

    Parameters
    ----------
    X : (T, e) float array;  num_parts : K >= 1.

    Returns
    -------
    centres : (K,) int64 row indices;  radii : (K,) float64 covering radii.

    Raises
    ------
    ConfigError
        K > T, or the rows take fewer than K distinct positions.
    """
    T = np.asarray(X).shape[0]
    K = int(num_parts)
    if K < 1 or K > T:
        raise ConfigError(f"num_parts = {num_parts} must lie in [1, {T}] (the number of segments)")
    centres, radii = fps_radii(X, K)
    tiny = 1e-12 * max(radii[0], 1e-300)
    if K >= 2 and radii[K - 2] <= tiny:
        distinct = int(np.flatnonzero(radii <= tiny)[0]) + 1
        raise ConfigError(
            f"num_parts = {K} is more than the embedding can separate: its segments take only {distinct} distinct positions"
        )
    return centres, radii


def soft_kmeans(X: np.ndarray, initial_centres: np.ndarray, seed: int = 0) -> SoftClusters:
    """Spherical Gaussian-mixture (soft, isotropic k-means) clustering from given centres.

    Parameters
    ----------
    X : (T, e) float array;  initial_centres : (K, e) float array;  seed : int.

    Returns
    -------
    SoftClusters
    """
    X = np.asarray(X, dtype=np.float64)
    C = np.asarray(initial_centres, dtype=np.float64)
    K = C.shape[0]
    if K == 1:
        return SoftClusters(np.zeros(X.shape[0], dtype=np.int64), np.ones((X.shape[0], 1)))
    scale = np.sqrt(np.mean(np.sum((X - X.mean(axis=0)) ** 2, axis=1)))
    scale = scale if scale > 0 else 1.0
    gmm = GaussianMixture(
        n_components=K, covariance_type="spherical", means_init=C / scale, reg_covar=1e-6, random_state=seed
    )
    gmm.fit(X / scale)
    prob = gmm.predict_proba(X / scale)
    raw = np.argmax(prob, axis=1)
    used = np.unique(raw)
    order = np.concatenate([used, np.setdiff1d(np.arange(K), used)])
    labels = np.searchsorted(used, raw).astype(np.int64)
    return SoftClusters(labels=labels, probabilities=prob[:, order])


def normalize_rows(X: np.ndarray) -> np.ndarray:
    """(T, e) rows scaled to unit length (zero rows stay zero)."""
    X = np.asarray(X, dtype=np.float64)
    norm = np.linalg.norm(X, axis=1, keepdims=True)
    return X / np.where(norm > 0, norm, 1.0)


def kmeans_parts(X: np.ndarray, num_parts: int, seed: int = 0, restarts: int = 10) -> SoftClusters:
    """k-means (k-means++ starts, best of ``restarts``) with soft memberships (:func:`memberships`).

    Parameters
    ----------
    X : (T, e) float array;  num_parts : K in [1, T];  seed, restarts : int.

    Returns
    -------
    SoftClusters
    """
    X, K = _check_parts(X, num_parts)
    return memberships(X, KMeans(n_clusters=K, n_init=restarts, random_state=seed).fit(X).labels_, K)


def ward_parts(X: np.ndarray, num_parts: int) -> SoftClusters:
    """Ward's agglomerative clustering (deterministic) with soft memberships (:func:`memberships`).

    Ward merges, from single rows up, the two clusters whose union raises the within-cluster sum of
    squares (k-means' objective) least, and never revisits a merge (README: Stage IV with it).

    Parameters
    ----------
    X : (T, e) float array;  num_parts : K in [1, T].

    Returns
    -------
    SoftClusters
    """
    X, K = _check_parts(X, num_parts)
    return memberships(X, AgglomerativeClustering(n_clusters=K, linkage="ward").fit_predict(X), K)


def memberships(X: np.ndarray, labels: np.ndarray, num_parts: int) -> SoftClusters:
    """Soft memberships of a hard clustering: the responsibilities of an isotropic Gaussian mixture
    with equal weights at the cluster means and the mean within-cluster variance per coordinate.

    Parameters
    ----------
    X : (T, e) float array;  labels : (T,) int in [0, K);  num_parts : K.

    Returns
    -------
    SoftClusters, labels renumbered 0.. in order of use (columns of unused ids last).
    """
    X = np.asarray(X, dtype=np.float64)
    labels = np.asarray(labels, np.int64)
    T, K = X.shape[0], int(num_parts)
    count = np.bincount(labels, minlength=K).astype(np.float64)
    centres = np.zeros((K, X.shape[1]))
    np.add.at(centres, labels, X)
    centres /= np.maximum(count, 1.0)[:, None]
    d2 = ((X[:, None, :] - centres[None]) ** 2).sum(axis=2)
    var = max(float(d2[np.arange(T), labels].sum()) / max(T * X.shape[1], 1), 1e-12)
    logit = -(d2 - d2.min(axis=1, keepdims=True)) / (2.0 * var)
    logit[:, count == 0] = -np.inf
    prob = np.exp(logit)
    prob /= prob.sum(axis=1, keepdims=True)
    used = np.unique(labels)
    order = np.concatenate([used, np.setdiff1d(np.arange(K), used)])
    return SoftClusters(np.searchsorted(used, labels).astype(np.int64), prob[:, order])


def _check_parts(X: np.ndarray, num_parts: int) -> tuple[np.ndarray, int]:
    X = np.asarray(X, dtype=np.float64)
    K = int(num_parts)
    if K < 1 or K > X.shape[0]:
        raise ConfigError(f"num_parts = {num_parts} must lie in [1, {X.shape[0]}] (the number of segments)")
    return X, K


def merge_clusters(W: scipy.sparse.spmatrix | np.ndarray, clusters: SoftClusters, num_parts: int) -> SoftClusters:
    """Merge clusters pairwise, most associated first, until ``num_parts`` are left.

    The association of clusters A and B is W(A, B) / sqrt(vol A · vol B), W(A, B) the sum of
    the affinities between their rows and vol the sum of a cluster's degrees: k-means in a
    spectral embedding cuts a large part before it isolates a small one (the normalised cut
    balances volumes); clustering into more clusters than parts and merging the pieces that
    hold together most gives the small part its own cluster and the large part back.

    Parameters
    ----------
    W : (T, T) symmetric non-negative affinity; clusters : a clustering of its rows.
    num_parts : K >= 1 (no merge when the clustering has at most K clusters).

    Returns
    -------
    SoftClusters with labels renumbered 0.. in order of use and the merged clusters'
    probabilities summed.
    """
    W = scipy.sparse.csr_matrix(W, dtype=np.float64)
    labels = np.asarray(clusters.labels, np.int64)
    K0 = clusters.probabilities.shape[1]
    owner = np.arange(K0)                      # the cluster each original cluster now belongs to
    Z = scipy.sparse.csr_matrix((np.ones(labels.size), (np.arange(labels.size), labels)), shape=(labels.size, K0))
    S = (Z.T @ W @ Z).toarray()
    vol = np.asarray(Z.T @ np.asarray(W.sum(axis=1)).ravel()).ravel()
    alive = np.zeros(K0, bool)
    alive[np.unique(labels)] = True
    while alive.sum() > max(int(num_parts), 1):
        ids = np.flatnonzero(alive)
        link = S[np.ix_(ids, ids)] / np.sqrt(np.maximum(np.outer(vol[ids], vol[ids]), 1e-300))
        np.fill_diagonal(link, -np.inf)
        i, j = np.unravel_index(int(np.argmax(link)), link.shape)
        a, b = ids[i], ids[j]
        S[a] += S[b]
        S[:, a] += S[:, b]
        vol[a] += vol[b]
        alive[b] = False
        owner[owner == b] = a
    merged = owner[labels]
    used, new = np.unique(merged, return_inverse=True)
    prob = np.zeros((labels.size, used.size))
    for k, u in enumerate(used):
        prob[:, k] = clusters.probabilities[:, owner == u].sum(axis=1)
    return SoftClusters(new.astype(np.int64), prob)


def eigengap_num_parts(eigenvalues: np.ndarray, max_parts: int, min_parts: int = 2) -> int:
    """K in [min_parts, max_parts] after which the Laplacian spectrum jumps most: argmax_K λ_{K+1} − λ_K.

    Parameters
    ----------
    eigenvalues : ascending Laplacian eigenvalues λ_1 = 0, λ_2, ... (``spectral_embedding``).
    max_parts : largest K (clipped to len − 1).
    min_parts : smallest K (>= 2; clipped to the largest K).

    Returns
    -------
    int K (1 when fewer than 3 eigenvalues are given).
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    top = min(int(max_parts), lam.size - 1)
    if top < 2:
        return 1
    low = min(max(int(min_parts), 2), top)
    gaps = lam[low:top + 1] - lam[low - 1:top]  # gaps[K - low] = λ_{K+1} − λ_K, K = low..top
    return int(np.argmax(gaps)) + low


def typical_shape_num_parts(cluster, offsets: np.ndarray, max_parts: int, min_parts: int = 2) -> tuple[int, object]:
    """The largest K in [min_parts, max_parts] whose clustering leaves the median shape with all K clusters.

    A part of a consistent segmentation is something a typical shape has: past the part count,
    the extra clusters split one part, or hold what only a few shapes have, and the median shape
    shows fewer than K of them.

    Parameters
    ----------
    cluster : K -> a clustering of the collection's rows (anything with ``.labels``, (T,) int).
    offsets : (S + 1,) int row offsets of the shapes.
    max_parts, min_parts : the range of K (min_parts clipped to [1, max_parts]).

    Returns
    -------
    (K, cluster(K)); min_parts and its clustering when no K qualifies.
    """
    offsets = np.asarray(offsets, np.int64)
    top = int(max_parts)
    low = min(max(int(min_parts), 1), top)
    for K in range(top, low, -1):
        result = cluster(K)
        labels = np.asarray(result.labels)
        per_shape = [np.unique(labels[offsets[s]:offsets[s + 1]]).size for s in range(offsets.size - 1)]
        if np.median(per_shape) >= K:
            return K, result
    return low, cluster(low)
