"""Block affinity between the over-segments of a collection (DESIGN §8.2, Algorithm 1).

Rows and columns are the segments of all shapes, shape after shape.  Diagonal
block of shape i:   W_ii(s, s') = exp(−(D_O(s, s') / σ̄)^(2p) / 2),  s != s',
D_O(s, s') = mean of D over the samples of s × s', σ̄ = median of D_O over the
pairs of adjacent segments, p = 1 the paper's Gaussian (``within_exponent`` p > 1, a
departure: a sharper kernel that keeps the affinity of segments at the typical distance σ̄ and
lowers that of farther ones, raising the contrast between adjacent segments of one part and of
two).  Off-diagonal block of shapes i, j (j among the most
similar shapes of i, or i among those of j):
    W_ij(s_i, s_j) = λ |o(s_i, s_j)| / max(|s_i|, |s_j|) · mean_o (w(p_i) + w(p_j)) / 2,
o = the corresponding sample pairs (p_i ∈ s_i, p_j ∈ s_j).
Optionally (a departure, ``mirror_weight`` > 0) the diagonal block of a mirror-symmetric shape
also links each segment to its mirror image's segments (``symmetry.mirror_block``).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple, Sequence

import numpy as np
import scipy.sparse

from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.graph import segment_adjacency
from genanalysis.segmentation.symmetry import mirror_block


class Correspondence(NamedTuple):
    """Match of the samples of a source shape onto a target shape (Stage III output)."""

    index: np.ndarray
    """(n_source,) int, the corresponding target sample of each source sample."""
    weight: np.ndarray
    """(n_source,) float in [0, 1], its confidence w(p)."""


class BlockAffinity(NamedTuple):
    """The collection's segment affinity."""

    W: scipy.sparse.csr_matrix
    """(T, T) symmetric, T = Σ_s m_s, no self-loops."""
    offsets: np.ndarray
    """(S + 1,) int64: the segments of shape s are rows offsets[s]:offsets[s+1]."""
    neighbours: list[list[int]]
    """Per shape, the similar shapes it was linked to (most similar first)."""


def segment_mean_distance(D: np.ndarray, labels: np.ndarray, num_segments: int) -> np.ndarray:
    """D_O(s, s') = mean of D over the samples of s × s'.

    Parameters
    ----------
    D : (n, n) float array;  labels : (n,) int in [0, m);  num_segments : m.

    Returns
    -------
    (m, m) float64.
    """
    S = scipy.sparse.coo_matrix(
        (np.ones(labels.size), (np.arange(labels.size), labels)), shape=(labels.size, num_segments)
    ).tocsr()
    total = np.asarray(S.T @ (S.T @ np.asarray(D, dtype=np.float64)).T).T  # Sᵀ D S
    size = np.bincount(labels, minlength=num_segments).astype(np.float64)
    return total / np.outer(size, size)


def pair_similarity(correspondences: Mapping[tuple[int, int], Correspondence], a: int, b: int) -> float | None:
    """Mean correspondence weight of the pair, over the directions given (None if neither)."""
    vals = [float(np.mean(correspondences[key].weight)) for key in ((a, b), (b, a)) if key in correspondences]
    return float(np.mean(vals)) if vals else None


def _cross_block(
    corr: Correspondence,
    back: Correspondence | None,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    m_a: int,
    m_b: int,
    cross_weight: float,
) -> np.ndarray:
    j = corr.index
    w_i = corr.weight
    w_j = back.weight[j] if back is not None else w_i
    total = np.zeros((m_a, m_b))
    np.add.at(total, (seg_a, seg_b[j]), 0.5 * (w_i + w_j))
    size_a = np.bincount(seg_a, minlength=m_a)
    size_b = np.bincount(seg_b, minlength=m_b)
    # |o| · mean_o (...) = Σ_o (...)
    return cross_weight * total / np.maximum.outer(size_a, size_b)


def block_affinity(
    distances: Sequence[np.ndarray],
    segments: Sequence[np.ndarray],
    graphs: Sequence[scipy.sparse.spmatrix],
    correspondences: Mapping[tuple[int, int], Correspondence],
    num_similar: int = 10,
    cross_weight: float = 2.0,
    mirrors: Sequence[list[np.ndarray]] | None = None,
    mirror_weight: float = 0.0,
    within_exponent: float = 1.0,
) -> BlockAffinity:
    """Assemble W for a collection of S shapes.

    Parameters
    ----------
    distances : S arrays (n_s, n_s), the Stage II distance of each shape.
    segments : S int arrays (n_s,), over-segment id per sample, ids 0..m_s−1 all used.
    graphs : S sparse (n_s, n_s) sample adjacencies (``knn_graph``), for segment adjacency.
    correspondences : {(a, b): Correspondence} for ordered shape pairs; index into b's samples.
    num_similar : int, the most similar shapes linked per shape.
    cross_weight : float, λ.
    mirrors : per shape, its ``mirror_partners`` (None: no mirror links).
    mirror_weight : float >= 0, weight of the mirror links in the diagonal blocks.
    within_exponent : float > 0, p of the diagonal blocks' kernel (1: Gaussian).

    Returns
    -------
    BlockAffinity
    """
    S = len(distances)
    if not (len(segments) == len(graphs) == S) or S == 0:
        raise InputError("distances, segments and graphs must list the same (non-zero) number of shapes")
    if num_similar < 0 or cross_weight < 0 or mirror_weight < 0:
        raise ConfigError("num_similar, cross_weight and mirror_weight must be >= 0")
    if not within_exponent > 0:
        raise ConfigError(f"within_exponent must be > 0, got {within_exponent}")
    if mirrors is not None and len(mirrors) != S:
        raise InputError(f"mirrors must list one entry per shape ({S}), got {len(mirrors)}")
    sizes = []
    for s in range(S):
        seg = np.asarray(segments[s])
        n = seg.shape[0]
        if np.asarray(distances[s]).shape != (n, n) or graphs[s].shape != (n, n):
            raise InputError(f"shape {s}: D, graph and segments disagree on the number of samples ({n})")
        if seg.ndim != 1 or n == 0 or not np.issubdtype(seg.dtype, np.integer) or seg.min() < 0:
            raise InputError(f"shape {s}: segments must be non-negative integers, one per sample")
        m = int(seg.max()) + 1
        if np.unique(seg).size != m:
            raise InputError(f"shape {s}: segment ids must be 0..{m - 1} with none empty")
        sizes.append(m)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    correspondences = {
        (int(a), int(b)): Correspondence(np.asarray(c[0]), np.asarray(c[1], dtype=np.float64))
        for (a, b), c in correspondences.items()
    }
    for (a, b), corr in correspondences.items():
        if not (0 <= a < S and 0 <= b < S) or a == b:
            raise InputError(f"correspondence key {(a, b)} is not a pair of distinct shapes in [0, {S})")
        na, nb = len(segments[a]), len(segments[b])
        if corr.index.shape != (na,) or corr.weight.shape != (na,):
            raise InputError(f"correspondence {(a, b)}: index and weight must have shape ({na},)")
        if not np.issubdtype(corr.index.dtype, np.integer) or not np.all(np.isfinite(corr.weight)):
            raise InputError(f"correspondence {(a, b)}: index must be integer and weights finite")
        if na and (corr.index.min() < 0 or corr.index.max() >= nb):
            raise InputError(f"correspondence {(a, b)}: index out of range [0, {nb})")

    rows, cols, vals = [], [], []
    for s in range(S):
        seg = np.asarray(segments[s])
        m = sizes[s]
        if m < 2:
            continue
        DO = segment_mean_distance(distances[s], seg, m)
        adj = segment_adjacency(seg, graphs[s], m)
        ref = DO[adj] if adj.any() else DO[~np.eye(m, dtype=bool)]
        sigma = float(np.median(ref))
        if not sigma > 0:
            sigma = float(DO.max()) if DO.max() > 0 else 1.0
        block = np.exp(-((DO / sigma) ** (2.0 * within_exponent)) / 2.0)
        if mirrors is not None and mirror_weight > 0 and mirrors[s]:
            block += mirror_weight * mirror_block(mirrors[s], seg, m)
        np.fill_diagonal(block, 0.0)
        r, c = np.nonzero(block)
        rows.append(r + offsets[s]); cols.append(c + offsets[s]); vals.append(block[r, c])

    neighbours = []
    for a in range(S):
        sims = [(pair_similarity(correspondences, a, b), b) for b in range(S) if b != a]
        sims = sorted(((v, b) for v, b in sims if v is not None), key=lambda t: (-t[0], t[1]))
        neighbours.append([b for _, b in sims[:num_similar]])
    pairs = {(min(a, b), max(a, b)) for a in range(S) for b in neighbours[a]}
    for a, b in sorted(pairs):
        seg_a, seg_b = np.asarray(segments[a]), np.asarray(segments[b])
        blocks = []
        if (a, b) in correspondences:
            blocks.append(_cross_block(correspondences[(a, b)], correspondences.get((b, a)),
                                       seg_a, seg_b, sizes[a], sizes[b], cross_weight))
        if (b, a) in correspondences:
            blocks.append(_cross_block(correspondences[(b, a)], correspondences.get((a, b)),
                                       seg_b, seg_a, sizes[b], sizes[a], cross_weight).T)
        block = np.mean(blocks, axis=0)
        r, c = np.nonzero(block)
        for rr, cc in ((r + offsets[a], c + offsets[b]), (c + offsets[b], r + offsets[a])):
            rows.append(rr); cols.append(cc); vals.append(block[r, c])
    T = int(offsets[-1])
    if rows:
        W = scipy.sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(T, T))
    else:
        W = scipy.sparse.coo_matrix((T, T))
    return BlockAffinity(W=W.tocsr(), offsets=offsets, neighbours=neighbours)
