"""Fixtures with a known answer, shared by the test suite and bench/ (public, so neither
imports the other's private names).

- Boxes: ``box_surface``, ``slab_and_plate`` and ``two_box_shape`` sample box surfaces with
  normals and a true part per sample; ``part_affine_fields`` gives per-part affine motions
  (the tangent space a perfect Stage II would find), ``filtered_neighbours`` the AAAP
  neighbourhoods and ``part_correspondences`` the true matches between such shapes.
- Procedural shapes with exact labels, keypoints and correspondence: ``procedural_folder``
  (a ``make-shapes`` folder) and ``procedural_shape`` (a shapes.json record's ground truth).
- ``make_synthetic_workspace``: every stage output the report and the viz tests read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.evaluation.procedural import procedural_shape
from genanalysis.procedural.make import make_shapes
from genanalysis.viz.synthetic import make_synthetic_workspace

__all__ = ["box_surface", "filtered_neighbours", "make_synthetic_workspace", "part_affine_fields",
           "part_correspondences", "procedural_folder", "procedural_shape", "skew", "slab_and_plate",
           "two_box_shape"]


def procedural_folder(family: str, count: int, out: str | Path, seed: int = 0) -> Path:
    """A ``make-shapes`` folder of ``count`` shapes of ``family`` (written quietly), its path."""
    make_shapes(family, count, seed, out, progress=False)
    return Path(out)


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


def two_box_shape(n, width, height, rng):
    """Slab + upright plate set into it: samples, normals, part label, part-local coordinates."""
    boxes = [([-width, -0.15, -0.5], [width, 0.15, 0.5]), ([-0.8 * width, 0.05, 0.1], [0.8 * width, height, 0.4])]
    pts, nor, lab, loc = [], [], [], []
    for k, (lo, hi) in enumerate(boxes):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        p, N = box_surface(lo, hi, 2 * n, rng)
        olo, ohi = (np.asarray(b, float) for b in boxes[1 - k])
        keep = ~np.all((p > olo) & (p < ohi), axis=1)
        pts.append(p[keep]); nor.append(N[keep]); lab.append(np.full(keep.sum(), k))
        loc.append((p[keep] - lo) / (hi - lo))
    P, N, L, C = (np.concatenate(a) for a in (pts, nor, lab, loc))
    sel = rng.choice(len(P), n, replace=False)
    return P[sel], N[sel], L[sel], C[sel]


def skew(c):
    return np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])


def part_affine_fields(P, L, num_fields, rng):
    """(num_fields, n, 3) fields, each a random near-rigid affine map per part (labels 0 / 1)."""
    U = np.zeros((num_fields, len(P), 3))
    for li in range(num_fields):
        for k in range(2):
            A = 0.3 * rng.normal() * np.eye(3) + skew(rng.normal(size=3)) + 0.1 * rng.normal(size=(3, 3))
            U[li, L == k] = P[L == k] @ A.T + rng.normal(size=3)
    return U


def filtered_neighbours(P, N, k=10):
    """k nearest neighbours of each sample, -1 where the normals differ by more than 60° (DESIGN §5.1)."""
    nb = cKDTree(P).query(P, k + 1)[1][:, 1:]
    return np.where(np.einsum("nkc,nc->nk", N[nb], N) > 0.5, nb, -1)


def part_correspondences(labels, local):
    """Perfect matches between every ordered pair of two-box shapes: same part, nearest part-local coordinates.

    labels, local : per shape, (n,) part labels and (n, 3) part-local coordinates.
    Returns {(a, b): (index into b's samples (n_a,), weights (n_a,) = 1)}.
    """
    corr = {}
    for a, (La, Ca) in enumerate(zip(labels, local)):
        for b, (Lb, Cb) in enumerate(zip(labels, local)):
            if a != b:
                idx = np.zeros(len(La), dtype=np.int64)
                for k in range(2):
                    tb = np.flatnonzero(Lb == k)
                    idx[La == k] = tb[cKDTree(Cb[tb]).query(Ca[La == k])[1]]
                corr[(a, b)] = (idx, np.ones(len(La)))
    return corr
