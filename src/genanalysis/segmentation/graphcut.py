"""Multi-label graph cut with a Potts smoothness term (alpha-expansion, Boykov, Veksler & Zabih 2001).

Minimises  E(l) = Σ_i U[i, l_i] + Σ_(i,j) w_ij [l_i != l_j]  over labellings l of a graph's
nodes; each expansion move (may any node switch to label α?) is one s-t minimum cut
(PyMaxflow), and sweeps over the labels repeat until no move lowers E. The result is
within a factor 2 of the global minimum for Potts terms.
"""

from __future__ import annotations

import maxflow
import numpy as np

from genanalysis.errors import InputError


def potts_energy(unary: np.ndarray, edges: np.ndarray, weights: np.ndarray, labels: np.ndarray) -> float:
    """E(l) of the module docstring. unary (n, L), edges (E, 2) int, weights (E,), labels (n,) int."""
    lab = np.asarray(labels, np.int64)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    data = float(np.asarray(unary, np.float64)[np.arange(lab.size), lab].sum())
    return data + float(np.asarray(weights, np.float64)[lab[e[:, 0]] != lab[e[:, 1]]].sum())


def potts_alpha_expansion(unary: np.ndarray, edges: np.ndarray, weights: np.ndarray,
                          init: np.ndarray | None = None, max_sweeps: int = 10) -> np.ndarray:
    """Labels (n,) int64 that (locally, within expansion moves) minimise :func:`potts_energy`.

    Parameters
    ----------
    unary : (n, L) float, cost of each label at each node (finite).
    edges : (E, 2) int, undirected node pairs (each once).
    weights : (E,) float >= 0, cost of a label change across each edge.
    init : (n,) int start labelling (default: the cheapest label of each node).
    max_sweeps : most passes over all labels.
    """
    U = np.asarray(unary, np.float64)
    if U.ndim != 2 or U.shape[1] == 0 or not np.all(np.isfinite(U)):
        raise InputError(f"unary must be a finite (n, L) array, got shape {U.shape}")
    n, L = U.shape
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    w = np.asarray(weights, np.float64)
    if w.shape != (len(e),) or (w.size and (w.min() < 0 or not np.all(np.isfinite(w)))):
        raise InputError(f"weights must be {len(e)} finite values >= 0")
    if e.size and (e.min() < 0 or e.max() >= n):
        raise InputError(f"edges index nodes outside [0, {n})")
    lab = U.argmin(axis=1) if init is None else np.asarray(init, np.int64).copy()
    if lab.shape != (n,) or (n and (lab.min() < 0 or lab.max() >= L)):
        raise InputError(f"init must be {n} labels in [0, {L})")
    p, q = e[:, 0], e[:, 1]
    best = potts_energy(U, e, w, lab)
    for _ in range(max_sweeps):
        improved = False
        for alpha in range(L):
            move = _expansion(U, p, q, w, lab, alpha)
            candidate = np.where(move, alpha, lab)
            energy = potts_energy(U, e, w, candidate)
            if energy < best - 1e-9 * max(1.0, abs(best)):
                lab, best, improved = candidate, energy, True
        if not improved:
            break
    return lab


def _expansion(U, p, q, w, lab, alpha) -> np.ndarray:
    """Which nodes switch to alpha in the best expansion move (x = 1: switch; sink side)."""
    n = U.shape[0]
    cost0 = U[np.arange(n), lab]  # keep the current label (x = 0)
    cost1 = U[:, alpha].copy()  # switch to alpha (x = 1)
    fixed = lab == alpha
    cost1[fixed] = cost0[fixed]  # already alpha: both choices mean the same label
    # pairwise terms E(x_p, x_q) = w [label_p != label_q] with A = E00, B = E01, C = E10, D = E11 = 0
    A = w * (lab[p] != lab[q])
    B = w * (lab[p] != alpha)
    C = w * (lab[q] != alpha)
    # E = A + (C - A) x_p + (D - C) x_q + (B + C - A - D)(1 - x_p) x_q: unary parts and a p -> q edge,
    # B + C - A >= 0 for Potts (at most one of label_p, label_q is alpha when they differ)
    np.add.at(cost1, p, C - A)
    np.add.at(cost1, q, -C)
    pair = B + C - A
    shift = np.minimum(cost0, cost1)
    cost0, cost1 = cost0 - shift, cost1 - shift  # non-negative t-links
    g = maxflow.Graph[float](n, len(p))
    nodes = g.add_nodes(n)
    g.add_grid_tedges(nodes, cost1, cost0)  # source cap = cost of x = 1 (sink side), sink cap = cost of x = 0
    if len(p):
        g.add_edges(p, q, np.maximum(pair, 0.0), np.zeros(len(p)))
    g.maxflow()
    return np.asarray(g.get_grid_segments(nodes), bool) & ~fixed
