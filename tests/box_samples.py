"""Synthetic surface samples of boxes, shared by the Stage II and Stage IV tests."""

import numpy as np


def box_surface(lo, hi, n, rng):
    """n points uniform on the surface of the box [lo, hi] (n, 3) and their outward normals (n, 3)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi - lo
    areas = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]]).repeat(2)
    face = rng.choice(6, n, p=areas / areas.sum())
    p = lo + rng.random((n, 3)) * ext
    axis, side = face // 2, face % 2
    p[np.arange(n), axis] = np.where(side == 1, hi[axis], lo[axis])
    N = np.zeros((n, 3))
    N[np.arange(n), axis] = np.where(side == 1, 1.0, -1.0)
    return p, N


def slab_and_plate(n, rng):
    """A slab and an upright plate overlapping it: n samples (n, 3) and part labels (0 / 1)."""
    boxes = [([-0.6, -0.15, -0.5], [0.6, 0.15, 0.5]), ([-0.6, 0.05, 0.2], [0.6, 1.0, 0.5])]
    pts, lab = [], []
    for k, (lo, hi) in enumerate(boxes):
        p = box_surface(lo, hi, 2 * n, rng)[0]
        olo, ohi = (np.asarray(b, float) for b in boxes[1 - k])
        keep = ~np.all((p > olo) & (p < ohi), axis=1)
        pts.append(p[keep])
        lab.append(np.full(keep.sum(), k))
    P, L = np.concatenate(pts), np.concatenate(lab)
    sel = rng.choice(len(P), n, replace=False)
    return P[sel], L[sel]
