"""Stage IV figures on a synthetic two-box collection with exact part labels.

    python bench/segmentation.py

Each shape: a slab and an upright plate of varying size (n samples on the surface,
exact normals), Stage II distances from per-part near-rigid affine fields
(neighbourhoods normal-filtered as in DESIGN §5.1), perfect correspondences
between shapes (same part, nearest part-local coordinates; weight 1).
Prints, for the tangent-space cue and the No-TanAnal cue (normal_angle_distance):
over-segment purity, the chosen K, per-shape accuracy of the co-segmentation under
the best global part mapping, and the time of each step; then the time of the
spectral embedding of a collection-sized (700 shapes x 60 segments) sparse affinity.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree

from genanalysis import testing
from genanalysis.analysis import affine_fit_distance, normal_angle_distance
from genanalysis.segmentation import cosegment, oversegment, spectral_embedding


def collection(S, n, seed=0):
    rng = np.random.default_rng(seed)
    shapes = []
    for s in range(S):
        P, N, L, C = testing.two_box_shape(n, 0.5 + 0.3 * rng.random(), 0.8 + 0.6 * rng.random(), rng)
        U = testing.part_affine_fields(P, L, 10, rng)
        shapes.append((P, N, L, C, U, testing.filtered_neighbours(P, N)))
    return shapes, testing.part_correspondences([sh[2] for sh in shapes], [sh[3] for sh in shapes])


def accuracy(res, shapes):
    """Per-shape accuracy under the best single global mapping part -> box (majority vote)."""
    K = res.num_parts
    counts = np.zeros((K, 2))
    for sl, sh in zip(res.sample_labels, shapes):
        np.add.at(counts, (sl, sh[2]), 1)
    box_of_part = counts.argmax(axis=1)
    return [float(np.mean(box_of_part[sl] == sh[2])) for sl, sh in zip(res.sample_labels, shapes)]


def run(S=8, n=800, m=60):
    shapes, corr = collection(S, n)
    pts = [s[0] for s in shapes]
    for cue in ("tangent", "no-tananal"):
        t = time.perf_counter()
        if cue == "tangent":
            Ds = [affine_fit_distance(P, U, np.linspace(1, 3, U.shape[0]), nb) for P, _, _, _, U, nb in shapes]
        else:
            Ds = [normal_angle_distance(P, N, cKDTree(P).query(P, 11)[1][:, 1:]) for P, N, *_ in shapes]
        t_d = (time.perf_counter() - t) / S
        t = time.perf_counter()
        segs = [oversegment(D, P, m) for D, P in zip(Ds, pts)]
        t_o = (time.perf_counter() - t) / S
        purity = np.mean([sum(np.bincount(sh[2][sg == q]).max() for q in range(m)) / n for sg, sh in zip(segs, shapes)])
        t = time.perf_counter()
        res = cosegment(Ds, segs, pts, corr, num_similar=10)
        t_c = time.perf_counter() - t
        res2 = cosegment(Ds, segs, pts, corr, num_similar=10, num_parts=2)
        acc, acc2 = accuracy(res, shapes), accuracy(res2, shapes)
        print(f"{cue:>10}: D {t_d:.2f} s/shape, oversegment {t_o:.2f} s/shape (purity {purity:.3f}), "
              f"cosegment {t_c:.2f} s; auto K = {res.num_parts} (K scores {np.round(res.k_scores[:4], 3)}), "
              f"accuracy min/mean {min(acc):.3f}/{np.mean(acc):.3f}; K = 2: {min(acc2):.3f}/{np.mean(acc2):.3f}")


def embedding_timing(S=700, m=60, links=10, seed=0):
    """Affinity shaped like Algorithm 1's: dense m x m blocks per shape, each shape
    linked to `links` others, each segment to ~2 segments of a linked shape."""
    rng = np.random.default_rng(seed)
    T = S * m
    r, c, v = [], [], []
    part = rng.integers(0, 4, T)  # hidden part of each segment
    for s in range(S):
        idx = np.arange(s * m, (s + 1) * m)
        same = part[idx][:, None] == part[idx][None, :]
        blk = np.where(same, 0.8, 0.05) * rng.random((m, m))
        ii, jj = np.meshgrid(idx, idx, indexing="ij")
        r.append(ii.ravel()); c.append(jj.ravel()); v.append(blk.ravel())
        for t in rng.choice(S, links, replace=False):
            if t == s:
                continue
            tgt = np.arange(t * m, (t + 1) * m)
            for seg in idx:
                cand = tgt[part[tgt] == part[seg]]
                if cand.size:
                    pick = rng.choice(cand, min(2, cand.size), replace=False)
                    r.append(np.full(pick.size, seg)); c.append(pick); v.append(2 * rng.random(pick.size))
    W = scipy.sparse.coo_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(T, T)).tocsr()
    W = W + W.T
    W.setdiag(0)
    W.eliminate_zeros()
    t = time.perf_counter()
    X = spectral_embedding(W, 10)
    print(f"spectral_embedding of a {T} x {T} block affinity ({W.nnz} nonzeros, {S} shapes x {m} segments): "
          f"{time.perf_counter() - t:.1f} s, embedding {X.shape}")


if __name__ == "__main__":
    print(f"S = 8 shapes, n = 800 samples, m = 60 over-segments, num_similar = 10")
    run()
    embedding_timing()
